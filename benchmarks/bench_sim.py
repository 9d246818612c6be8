"""Speed of the hopper simulator core against bare PyBullet stepping of the same model.

Measures, in one run and interleaved so machine load hits all alike:
  * control steps/s of HopperSimulator.step (scripted-hop actions: flight, landing, push-off);
  * the same 100 Hz steps as a bare loop on the same model and substep (per substep: read joint
    velocities, set torque - d * velocity, stepSimulation), i.e. the least any wrapper must do;
  * physics only (set torques + stepSimulation per substep);
  * one-second rollouts per second on 1 and 2 processes.
Prints medians, the real-time factor and the ratio to bare (target >= 90 %).

    OMP_NUM_THREADS=1 PYTHONPATH=ros2_ws/src/hopper_common:ros2_ws/src/hopper_sim \
        python benchmarks/bench_sim.py [--repeats 7] [--substep 0.0005]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("hopper_common", "hopper_sim"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

import numpy as np  # noqa: E402
import pybullet as pb  # noqa: E402
from tqdm import tqdm  # noqa: E402

from hopper_common.state import CONTROL_PERIOD_S, X0_1  # noqa: E402
from hopper_sim.model import ACTUATED_JOINTS, ALL_JOINTS  # noqa: E402
from hopper_sim.scripted import run_scripted_hop  # noqa: E402
from hopper_sim.simulator import HopperSimulator, SimConfig  # noqa: E402


def scripted_actions(config: SimConfig) -> np.ndarray:
    with HopperSimulator(config) as sim:
        _, actions = run_scripted_hop(sim, 1.0)
    return actions


def time_wrapper(sim: HopperSimulator, actions: np.ndarray) -> float:
    sim.reset(X0_1)
    start = time.perf_counter()
    for u in actions:
        sim.step(u)
    return (time.perf_counter() - start) / len(actions)


def time_bare(sim: HopperSimulator, actions: np.ndarray, with_damping: bool) -> float:
    sim.reset(X0_1)
    body, c, d, n = sim._body, sim._client, sim.robot.joint_damping, sim.config.substeps_per_control_step
    get, setj, step, mode = pb.getJointStates, pb.setJointMotorControlArray, pb.stepSimulation, pb.TORQUE_CONTROL
    start = time.perf_counter()
    for u_h, u_k in actions.tolist():
        for _ in range(n):
            if with_damping:
                _, (_, v1, _, _), (_, v2, _, _) = get(body, ALL_JOINTS, physicsClientId=c)
                setj(body, ACTUATED_JOINTS, mode, forces=(u_h - d * v1, u_k - d * v2), physicsClientId=c)
            else:
                setj(body, ACTUATED_JOINTS, mode, forces=(u_h, u_k), physicsClientId=c)
            step(physicsClientId=c)
        get(body, ALL_JOINTS, physicsClientId=c)
    return (time.perf_counter() - start) / len(actions)


def rollouts_worker(args: tuple[SimConfig, np.ndarray, int]) -> float:
    config, actions, count = args
    with HopperSimulator(config) as sim:
        start = time.perf_counter()
        for _ in range(count):
            sim.reset(X0_1)
            for u in actions:
                sim.step(u)
        return time.perf_counter() - start


def rollouts_per_second(config: SimConfig, actions: np.ndarray, processes: int, count: int) -> float:
    ctx = mp.get_context("spawn")
    with ctx.Pool(processes) as pool:
        pool.map(rollouts_worker, [(config, actions[:1], 1)] * processes)  # start-up outside timing
        start = time.perf_counter()
        pool.map(rollouts_worker, [(config, actions, count)] * processes)
        wall = time.perf_counter() - start
    return processes * count / wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--substep", type=float, default=SimConfig().substep_s)
    parser.add_argument("--rollouts", type=int, default=20, help="one-second rollouts per process")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    config = SimConfig(substep_s=args.substep)
    actions = scripted_actions(config)
    results: dict[str, list[float]] = {"wrapper": [], "bare": [], "physics": []}
    with HopperSimulator(config) as sim:
        time_wrapper(sim, actions)  # warm-up
        for _ in tqdm(range(args.repeats), desc="in-process", file=sys.stderr):
            results["wrapper"].append(time_wrapper(sim, actions))
            results["bare"].append(time_bare(sim, actions, with_damping=True))
            results["physics"].append(time_bare(sim, actions, with_damping=False))
    med = {k: statistics.median(v) for k, v in results.items()}
    print(f"substep {args.substep * 1e3:.3g} ms, {config.substeps_per_control_step} substeps per 10 ms step, "
          f"{len(actions)} steps x {args.repeats} repeats (medians)")
    for name, label in (("wrapper", "HopperSimulator.step"), ("bare", "bare loop with damping"), ("physics", "physics only")):
        t = med[name]
        print(f"  {label:24s} {t * 1e6:8.1f} us/step  {1 / t:8.0f} steps/s  real-time x{CONTROL_PERIOD_S / t:6.1f}")
    print(f"  ratio wrapper / bare (speed) = {med['bare'] / med['wrapper']:.3f}   "
          f"wrapper / physics only = {med['physics'] / med['wrapper']:.3f}")
    for processes in (1, 2):
        rates = [rollouts_per_second(config, actions, processes, args.rollouts) for _ in range(3)]
        print(f"  one-second rollouts/s on {processes} process(es): {statistics.median(rates):.1f} (median of 3)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
