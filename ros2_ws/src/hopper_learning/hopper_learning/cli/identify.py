"""Identify the robot's joint damping (and torque scale) from test-stand bags; write a parameter file.

``identify --bags BAG... --out robot.yaml [--base real]``: each bag is an excitation recorded with the
base clamped on the rail (``excite``, or any recording of /hopper/state and /hopper/command on the
stand). Prints each estimate with its bootstrap uncertainty and writes a parameter file (the ``base``
set with the identified damping) that ``pipeline --robot``, ``sim_node robot:=`` and
``policy_node robot:=`` accept. A bag that is not a stand recording, too short or without motion is
named with the reason; exit code 1 when nothing could be identified, 2 for bad arguments.
See :mod:`hopper_learning.identify` for the model and the fit.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="identify", description=__doc__.split("\n\n")[0])
    parser.add_argument("--bags", nargs="+", required=True, help="test-stand bags (excite --bag)")
    parser.add_argument("--out", required=True, help="parameter file to write (YAML; must not exist)")
    parser.add_argument("--base", default="real", choices=("real", "sim"), help="the set whose other values the robot keeps")
    parser.add_argument("--no-torque-scale", action="store_true", help="fix the torque scale at 1 instead of fitting it")
    parser.add_argument("--seed", type=int, default=0, help="of the bootstrap")
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.exists():
        print(f"identify: {out} exists (parameter files are never overwritten)", file=sys.stderr)
        return 2
    from hopper_common.bag.read import BagError
    from hopper_common.bag.rollout import read_rollout_episodes
    from hopper_common.robot import robot_file_text, robot_parameters
    from hopper_learning.identify import NotIdentifiable, concatenate, identified_robot, identify_stand, stand_intervals
    from hopper_sim import stand
    from hopper_sim.simulator import HopperSimulator, SimConfig

    parts, problems = [], []
    for i, bag in enumerate(args.bags):
        try:
            recording = read_rollout_episodes(bag)
        except (BagError, OSError) as err:
            problems.append(f"{bag}: cannot read it: {err}")
            continue
        for episode in recording.episodes:
            name = f"{bag} (episode {episode.episode})"
            try:
                data, notes = stand_intervals(episode.states, episode.commands, episode.stamps_ns, name, segment=i)
            except NotIdentifiable as err:
                problems.append(str(err))
                continue
            parts.append(data)
            problems.extend(notes)
    for line in problems:
        print(f"identify: {line}", file=sys.stderr)
    if not parts:
        print("identify: no test-stand data in these bags: nothing identified", file=sys.stderr)
        return 1
    data = concatenate(parts)
    base = robot_parameters(args.base)
    with HopperSimulator(SimConfig(robot=base)) as sim:
        height = 0.5
        sim.reset([height, 0.0, 1.0, 0.0, 1.5, 0.0])
        stand.hold_rail(sim, height)
        try:
            result = identify_stand(data, lambda q, qd, qdd: stand.inverse_dynamics(sim, q, qd, qdd),
                                    rng=np.random.default_rng(args.seed), fit_scale=not args.no_torque_scale)
        except NotIdentifiable as err:
            print(f"identify: {err}", file=sys.stderr)
            return 1
    for line in result.lines():
        print(line)
    if not any(e.identified for e in result.damping):
        print("identify: no joint's damping identified: no parameter file written", file=sys.stderr)
        return 1
    source = "identify --bags " + " ".join(str(Path(b)) for b in args.bags)
    robot = identified_robot(base, result, source)
    comment = "\n".join(["Written by hopper_learning identify (test-stand excitation, least squares).", *result.lines(),
                         "The torque scale is reported, not applied: the simulator's torques are the commanded ones."])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(robot_file_text(robot, args.base, comment))
    print(f"identify: wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
