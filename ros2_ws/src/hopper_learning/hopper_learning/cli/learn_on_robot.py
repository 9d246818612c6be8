"""The paper's iteration against the robot over ROS, learning from the bags of its rollouts only.

``learn_on_robot --out DIR --x0 1 [--iterations 50] [--samples 5]``: every iteration serves the
current TVLG policy to ``policy_node``, runs each sample from x0 on ``driver_node`` with the
CAN-level emulated robot (the ``real`` set), records it as a bag, fits the dynamics and updates the
policy from those bags (:mod:`hopper_learning.loop.on_robot`). The run folder is the optimiser's
(:mod:`hopper_learning.loop.optimize`: metrics.csv, policies/, run.png, tvlg.policy.safetensors) with
the bags under ``bags/`` and ``robot_learning.json`` (robot time, runs, wall time).

``--robot-driver``: the robot itself. driver_node runs on its bus already (started by the operator
with ``-p hold_angles:=[phi_h, phi_k]`` of x0); before each run the driver holds the leg at x0's
joint angles and the command asks the operator to bring the base to x0's height and press Enter
(``q`` stops the loop, keeping every bag so far); the run starts at the first state after the
hold's release (:class:`hopper_learning.loop.on_robot.RobotRolloutSource`).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from typing import Any

from hopper_learning.loop.optimize import load_config, optimize
from hopper_learning.pipeline.config import robot_optimize_config


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="learn_on_robot", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="run folder (created)")
    parser.add_argument("--x0", type=int, choices=(1, 2), default=1, help="paper initial state x0^1 or x0^2")
    parser.add_argument("--iterations", type=int)
    parser.add_argument("--samples", type=int, help="rollouts per iteration")
    parser.add_argument("--eval-every", type=int, default=5,
                        help="a noise-free run on the robot every this many iterations (and the last)")
    parser.add_argument("--config", help="YAML merged over the packaged optimize.yaml (default: optimize_real.yaml)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--start-timeout", type=float, default=90.0, help="s for the nodes of a run to start")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--robot-driver", action="store_true",
                        help="the robot's own running driver_node; the operator resets the robot before each run")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    run: dict[str, Any] = {"x0": args.x0, "eval_every": args.eval_every, "eval_samples": 0}
    for key, value in (("iterations", args.iterations), ("samples", args.samples), ("seed", args.seed)):
        if value is not None:
            run[key] = value
    try:
        config = load_config(args.config or robot_optimize_config("real"), {"run": run})
    except (ValueError, FileNotFoundError) as err:
        print(f"learn_on_robot: {err}", file=sys.stderr)
        return 2
    if config.simulator.robot != "real":
        print(f"learn_on_robot: the emulated robot runs the real parameter set; the config says "
              f"simulator.robot {config.simulator.robot!r}", file=sys.stderr)
        return 2
    import rclpy

    from hopper_common.state import initial_state
    from hopper_learning.graph_run import ros_session
    from hopper_learning.loop.on_robot import GraphRolloutSource, RobotRolloutSource

    node, probe, owns = ros_session("learn_on_robot")
    started = time.perf_counter()
    bags = os.path.join(args.out, "bags")
    try:
        try:
            if args.robot_driver:
                source: GraphRolloutSource = RobotRolloutSource(
                    node, probe, bags, initial_state(config.run.x0), _operator_confirms, robot="real",
                    min_valid=config.run.min_valid_rollouts, start_timeout_s=args.start_timeout)
            else:
                source = GraphRolloutSource(node, probe, bags, robot="real", min_valid=config.run.min_valid_rollouts,
                                            start_timeout_s=args.start_timeout)
            result = optimize(config, args.out, progress=not args.quiet, source=source)
        except FileExistsError as err:
            print(f"learn_on_robot: {err}", file=sys.stderr)
            return 2
        except RuntimeError as err:  # a run that did not start, too few usable bags, the operator's stop
            print(f"learn_on_robot: stopped: {err}", file=sys.stderr)
            return 1
    finally:
        node.destroy_node()
        if owns:
            rclpy.try_shutdown()
    wall = time.perf_counter() - started
    robot = "robot" if args.robot_driver else "emulated robot"
    record = {"robot": "real (its driver_node)" if args.robot_driver else "real (emulated, CAN)", "runs": source.runs,
              "robot_time_s": source.robot_time_s, "wall_time_s": wall, "summary": result.summary}
    (result.out_dir / "robot_learning.json").write_text(json.dumps(record, indent=2) + "\n")
    s = result.summary
    print(f"x0^{s['x0']} on the {robot}: {s['liftoffs']} lift-offs in 1 s, PHVS {s['phvs']:.4f}, final horizon "
          f"{s['final_horizon']}; {source.runs} runs, {source.robot_time_s:.0f} s of robot time, {wall:.0f} s wall; "
          f"run folder {result.out_dir}")
    return 0


def _operator_confirms(prompt: str) -> bool:
    """The operator at the terminal: Enter runs, q (or the end of input) stops."""
    try:
        answer = input(f"\n{prompt} [Enter: run, q: stop] ")
    except EOFError:
        return False
    return answer.strip().lower() not in ("q", "quit", "stop")


if __name__ == "__main__":
    sys.exit(main())
