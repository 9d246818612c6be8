"""Speed of the hopper simulator core against bare PyBullet stepping of the same model.

Measures, in one run and interleaved so machine load hits all alike (CPU time of this thread, so
other jobs on the shared cores count less than in wall time):
  * control steps/s of HopperSimulator.step (scripted-hop actions: flight, landing, push-off);
  * the two references of the targets, each its own trajectory:
      - "bare loop, explicit damping": per substep read joint velocities, set torque - d * velocity,
        stepSimulation (the least any wrapper of the naive scheme must do);
      - "physics only, no damping": set torques + stepSimulation per substep. Without damping the
        leg flies more and touches less, and a substep in flight costs PyBullet ~4x less than one
        in contact, so this loop's stepping is cheaper than the damped trajectory's: no wrapper of
        the damped model can reach it (the next line shows how close even a free wrapper gets);
  * the wrapper's own trajectory replayed (the torques of every substep recorded from the wrapper,
    bit-identical states checked), which isolates what the wrapper adds:
      - "same scheme, bare calls": per substep the PyBullet calls the mixed scheme needs (joint
        states, mass matrix in flight, torques, stepSimulation) with no Python arithmetic;
      - "physics, same trajectory": set the recorded torques + stepSimulation per substep;
  * one-second rollouts per second on 1 and 2 processes (wall time).
Prints medians, the real-time factor and the ratios (targets: >= 0.9 of bare, >= 0.7 of
physics only).

    OMP_NUM_THREADS=1 PYTHONPATH=ros2_ws/src/hopper_common:ros2_ws/src/hopper_sim \
        python benchmarks/bench_sim.py [--repeats 21] [--substep 0.0005]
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


clock = time.thread_time
# Every loop calls PyBullet positionally, as the simulator does (keyword parsing costs ~0.5 us a
# call): the target/gain slots of setJointMotorControlArray, which TORQUE_CONTROL ignores.
UNUSED = (0.0, 0.0)


def time_wrapper(sim: HopperSimulator, actions: np.ndarray) -> float:
    sim.reset(X0_1)
    start = clock()
    for u in actions:
        sim.step(u)
    return (clock() - start) / len(actions)


def record_substeps(sim: HopperSimulator, actions: np.ndarray) -> tuple[list[tuple[float, float]], list[bool], np.ndarray]:
    """The torques the wrapper sets in every substep, whether it asked for the mass matrix
    (flight) before them, and the final state, from one recorded run of ``actions`` from x0^1."""
    forces: list[tuple[float, float]] = []
    flight: list[bool] = []
    asked = [False]
    set_torques, mass_matrix = pb.setJointMotorControlArray, pb.calculateMassMatrix

    def record_set(*args: object, **kwargs: object) -> None:
        forces.append(tuple(args[5] if len(args) > 5 else kwargs["forces"]))  # type: ignore[arg-type]
        flight.append(asked[0])
        asked[0] = False
        set_torques(*args, **kwargs)

    def record_mass(*args: object, **kwargs: object) -> object:
        asked[0] = True
        return mass_matrix(*args, **kwargs)

    pb.setJointMotorControlArray, pb.calculateMassMatrix = record_set, record_mass
    try:
        sim.reset(X0_1)
        for u in actions:
            sim.step(u)
    finally:
        pb.setJointMotorControlArray, pb.calculateMassMatrix = set_torques, mass_matrix
    return forces, flight, sim.state


def time_replay(sim: HopperSimulator, forces: list[tuple[float, float]], flight: list[bool], with_calls: bool) -> tuple[float, np.ndarray]:
    """Replay recorded substep torques: set + stepSimulation, and with ``with_calls`` also the
    reads the mixed scheme needs (joint states every substep, the mass matrix in flight, the foot
    contacts every step). Returns the time per control step and the final joint states."""
    sim.reset(X0_1)
    body, c, ground, n = sim._body, sim._client, sim._ground, sim.config.substeps_per_control_step
    get, mass, setj, step = pb.getJointStates, pb.calculateMassMatrix, pb.setJointMotorControlArray, pb.stepSimulation
    mode, z = pb.TORQUE_CONTROL, UNUSED
    contacts, joints, actuated = pb.getContactPoints, ALL_JOINTS, ACTUATED_JOINTS
    start = clock()
    if with_calls:
        (q0, _, _, _), (q1, _, _, _), (q2, _, _, _) = get(body, joints, c)
        for i, (f, in_flight) in enumerate(zip(forces, flight)):
            if in_flight:
                mass(body, [q0, q1, q2], c)
            setj(body, actuated, mode, z, z, f, z, z, c)
            step(c)
            (q0, _, _, _), (q1, _, _, _), (q2, _, _, _) = get(body, joints, c)
            if i % n == n - 1:
                contacts(body, ground, physicsClientId=c)
    else:
        for f in forces:
            setj(body, actuated, mode, z, z, f, z, z, c)
            step(c)
    elapsed = (clock() - start) / (len(forces) / n)
    final = np.array([v for s in get(body, joints, c) for v in s[:2]])
    return elapsed, final


def time_bare(sim: HopperSimulator, actions: np.ndarray, with_damping: bool) -> float:
    sim.reset(X0_1)
    body, c, n = sim._body, sim._client, sim.config.substeps_per_control_step
    d_h, d_k = sim.robot.joint_damping
    get, setj, step, mode, z = pb.getJointStates, pb.setJointMotorControlArray, pb.stepSimulation, pb.TORQUE_CONTROL, UNUSED
    joints, actuated = ALL_JOINTS, ACTUATED_JOINTS
    start = clock()
    for u_h, u_k in actions.tolist():
        for _ in range(n):
            if with_damping:
                _, (_, v1, _, _), (_, v2, _, _) = get(body, joints, c)
                setj(body, actuated, mode, z, z, (u_h - d_h * v1, u_k - d_k * v2), z, z, c)
            else:
                setj(body, actuated, mode, z, z, (u_h, u_k), z, z, c)
            step(c)
        get(body, joints, c)
    return (clock() - start) / len(actions)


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
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--substep", type=float, default=SimConfig().substep_s)
    parser.add_argument("--rollouts", type=int, default=20, help="one-second rollouts per process")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    config = SimConfig(substep_s=args.substep)
    actions = scripted_actions(config)
    results: dict[str, list[float]] = {"wrapper": [], "bare": [], "physics": [], "scheme": [], "replay": []}
    with HopperSimulator(config) as sim:
        time_wrapper(sim, actions)  # warm-up
        forces, flight, final = record_substeps(sim, actions)
        for _ in tqdm(range(args.repeats), desc="in-process", file=sys.stderr):
            results["wrapper"].append(time_wrapper(sim, actions))
            results["bare"].append(time_bare(sim, actions, with_damping=True))
            results["physics"].append(time_bare(sim, actions, with_damping=False))
            for key, with_calls in (("scheme", True), ("replay", False)):
                elapsed, replayed = time_replay(sim, forces, flight, with_calls)
                if not np.array_equal(replayed, final[:6]):
                    raise SystemExit(f"replay diverged from the wrapper's trajectory: {replayed} vs {final[:6]}")
                results[key].append(elapsed)
    med = {k: statistics.median(v) for k, v in results.items()}
    print(f"substep {args.substep * 1e3:.3g} ms, {config.substeps_per_control_step} substeps per 10 ms step, "
          f"{len(actions)} steps x {args.repeats} repeats (medians of thread CPU time); "
          f"wrapper's trajectory: {sum(flight)} of {len(flight)} substeps in flight; {os.uname().nodename}, "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    rows = (("wrapper", "HopperSimulator.step"), ("bare", "bare loop, explicit damping"),
            ("physics", "physics only, no damping"), ("scheme", "same scheme, bare calls"),
            ("replay", "physics, same trajectory"))
    for name, label in rows:
        t = med[name]
        print(f"  {label:30s} {t * 1e6:8.1f} us/step  {1 / t:8.0f} steps/s  real-time x{CONTROL_PERIOD_S / t:6.1f}")
    print(f"  target ratios: wrapper / bare (speed) = {med['bare'] / med['wrapper']:.3f}   "
          f"wrapper / physics only = {med['physics'] / med['wrapper']:.3f}   "
          f"(a wrapper costing nothing would reach {med['physics'] / med['replay']:.3f} of physics only)")
    print(f"  on the wrapper's own trajectory: wrapper / same scheme's bare calls = {med['scheme'] / med['wrapper']:.3f}   "
          f"wrapper / physics = {med['replay'] / med['wrapper']:.3f}")
    for processes in (1, 2):
        rates = [rollouts_per_second(config, actions, processes, args.rollouts) for _ in range(3)]
        print(f"  one-second rollouts/s on {processes} process(es): {statistics.median(rates):.1f} (median of 3)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
