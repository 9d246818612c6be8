#!/usr/bin/env python3
"""Soak: each robot stack at 100 Hz for ``--duration`` seconds (10 minutes by default).

Stacks, one after the other (``--stacks``; ``sim driver`` by default). The two plain ones, each with
policy_node and recorder_node:
  * ``sim``: sim_node (real-time clock), policy_node (``robot:=sim``);
  * ``driver``: driver_node on the emulated robot (``emulate:=true``, stepped), policy_node
    (``robot:=real``).
The robot node starts last and holds its first state until the probe, the policy and the recorder
are matched. A probe in this process records every state, command and ``/joint_states`` effort and
samples each process's resident memory every ``--sample`` seconds. Figures per stack:
  * deadline drift: the k-th state arrives at t_0 + k x 10 ms + drift (final and largest |drift|);
    a stack that cannot keep 100 Hz drifts by the states it owes;
  * states answered (a command carries the state's stamp) and commands applied (the torque the next
    state's effort reports: :func:`hopper_driver.command_matching.count_applied`), zeroed commands;
  * RSS growth per process from the end of the first ``--warmup`` seconds to the end (target < 5 MB);
  * bag completeness: the states the probe saw that the recorder's bag lacks (target: none).
The fault-injection ones, ``load`` (the emulated robot and the real robot's policy_node beside
``--busy`` busy cores) and ``faults`` (one then two busy cores, random e-stops, controller and
recorder kills every ``--event-every`` s on average, seeded by ``--seed``): see ``soak_faults.py``.
Prints the load average before and after (the machine is shared).

    source scripts/env.sh
    nice -n 10 python benchmarks/bench_soak.py [--duration 600] [--stacks sim driver load faults] [--warmup 60]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from hopper_common.testing.domains import claim_domain_id, isolate  # noqa: E402

_DOMAIN = claim_domain_id()  # a ROS domain id of the tests' range, held for this process's life
isolate(os.environ, _DOMAIN)  # DDS on 127.0.0.1 only (the profile scripts/env.sh sets)

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from soak_faults import fault_soak  # noqa: E402  (beside this script)

from hopper_common import topics  # noqa: E402
from hopper_common.bag.read import BagError, read_bag  # noqa: E402
from hopper_common.robot import robot_parameters  # noqa: E402
from hopper_common.state import CONTROL_PERIOD_S  # noqa: E402
from hopper_driver.command_matching import AppliedCount, count_applied  # noqa: E402
from hopper_msgs.msg import HopperState, TorqueCommand  # noqa: E402

START_TIMEOUT_S = 90.0
MB = 1024 * 1024
RECORDED = (topics.STATE, topics.COMMAND, topics.JOINT_STATES)
STACKS = {
    # name: (robot parameter set of the policy, the robot node's `ros2 run` arguments)
    "sim": ("sim", ["hopper_sim", "sim_node", "--ros-args", "-p", "wait_for_subscribers:=3"]),
    "driver": ("real", ["hopper_driver", "driver_node", "--ros-args", "-p", "emulate:=true",
                        "-p", "wait_for_subscribers:=3"]),
}


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Probe:
    """Every state's arrival time, every command and effort, by stamp."""

    def __init__(self, node) -> None:
        self.arrivals: dict[int, float] = {}
        self.commands: dict[int, tuple[float, float]] = {}
        self.command_arrivals: dict[int, float] = {}
        self.efforts: dict[int, tuple[float, float]] = {}
        node.create_subscription(HopperState, topics.STATE,
                                 lambda m: self.arrivals.setdefault(stamp_ns(m), time.monotonic()), 100)
        node.create_subscription(TorqueCommand, topics.COMMAND, self._on_command, 100)
        node.create_subscription(JointState, topics.JOINT_STATES,
                                 lambda m: self.efforts.setdefault(stamp_ns(m), (m.effort[1], m.effort[2])), 100)

    def _on_command(self, msg: TorqueCommand) -> None:
        stamp = stamp_ns(msg)
        self.commands.setdefault(stamp, (msg.hip, msg.knee))
        self.command_arrivals.setdefault(stamp, time.monotonic())

    def latency_ms(self) -> np.ndarray:
        """Per answered state: its command's arrival after its own, here [ms]."""
        return np.array([1e3 * (t - self.arrivals[s]) for s, t in self.command_arrivals.items() if s in self.arrivals])

    def clear(self) -> None:
        self.arrivals.clear()
        self.commands.clear()
        self.command_arrivals.clear()
        self.efforts.clear()


def tree_rss_bytes(pid: int) -> int:
    """Resident memory of a process and its direct children (``ros2 run`` wraps the node)."""
    total = 0
    try:
        children = open(f"/proc/{pid}/task/{pid}/children").read().split()
    except OSError:
        return 0
    for p in [pid, *map(int, children)]:
        try:
            for line in open(f"/proc/{p}/status"):
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
        except OSError:
            pass
    return total


@dataclass
class SoakResult:
    stack: str
    duration_s: float
    states: int
    final_drift_ms: float
    max_drift_ms: float
    gaps: int  # consecutive arrivals more than 2 periods apart
    answered: float
    applied: AppliedCount
    latency_ms: tuple[float, float, float, float]  # p50, p99, max, fraction later than one period
    rss_mb: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # start, after warm-up, end
    bag_states: int = 0
    missing_from_bag: int = 0

    def report(self) -> str:
        lines = [
            f"[{self.stack}] {self.duration_s:.0f} s: {self.states} states ({self.states / self.duration_s:.2f}/s); "
            f"deadline drift final {self.final_drift_ms:+.1f} ms, largest |drift| {self.max_drift_ms:.1f} ms; "
            f"{self.gaps} gaps > 2 periods",
            f"[{self.stack}] states answered {100 * self.answered:.3f} %; {self.applied} (target >= 99.9 %)",
            f"[{self.stack}] state -> command at the probe: p50 {self.latency_ms[0]:.2f} ms, p99 {self.latency_ms[1]:.2f} ms, "
            f"max {self.latency_ms[2]:.1f} ms; {100 * self.latency_ms[3]:.2f} % later than one period",
            f"[{self.stack}] bag: {self.bag_states} states, {self.missing_from_bag} of the probe's states missing",
        ]
        for name, (start, warm, end) in self.rss_mb.items():
            lines.append(f"[{self.stack}] RSS {name}: {start:.1f} MB at start, {warm:.1f} MB after warm-up, "
                         f"{end:.1f} MB at the end: {end - warm:+.2f} MB after warm-up (target < 5 MB)")
        return "\n".join(lines)


def drift(arrivals: dict[int, float]) -> tuple[float, float, int]:
    times = np.array([arrivals[s] for s in sorted(arrivals)])
    ideal = times[0] + CONTROL_PERIOD_S * np.arange(len(times))
    late = (times - ideal) * 1e3
    gaps = int(np.sum(np.diff(times) > 2 * CONTROL_PERIOD_S))
    return float(late[-1]), float(np.max(np.abs(late))), gaps


def soak(stack: str, executor, probe: Probe, args: argparse.Namespace, logs: Path) -> SoakResult:
    robot, robot_argv = STACKS[stack]
    node = executor.get_nodes()[0]
    bag = logs / "bag"

    def start(argv: list[str], name: str) -> subprocess.Popen:
        return subprocess.Popen(["ros2", "run", *argv], stdout=open(logs / f"{name}.log", "w"), stderr=subprocess.STDOUT)

    procs = {
        "recorder": start(["hopper_controller", "recorder_node", "--ros-args", "-p", f"output:={bag}",
                           "-p", f"topics:=[{','.join(RECORDED)}]"], "recorder"),
        "policy": start(["hopper_controller", "policy_node", "--ros-args", "-p", f"policy_kind:={args.policy}",
                         "-p", f"robot:={robot}"], "policy"),
    }
    samples: dict[str, list[tuple[float, int]]] = {}
    try:
        _bring_up(executor, node, probe, procs, lambda: start(robot_argv, "robot"), robot_argv[1], logs)
        elapsed = _run_and_sample(stack, executor, probe, procs, args, samples)
    finally:
        _stop_all(procs)
    # Late messages still queued in the probe.
    for _ in range(200):
        executor.spin_once(timeout_sec=0.0)

    final, largest, gaps = drift(probe.arrivals)
    last = max(probe.arrivals)
    answered = np.mean([s in probe.commands for s in probe.arrivals if s != last])
    applied = count_applied(probe.commands, probe.efforts, robot_parameters(robot).max_torque)
    latency = probe.latency_ms()
    latency_figures = (float(np.median(latency)), float(np.percentile(latency, 99)), float(latency.max()),
                       float(np.mean(latency > 1e3 * CONTROL_PERIOD_S)))
    rss = _rss_figures(samples, args.warmup)
    try:
        recorded = {stamp_ns(m.message) for m in read_bag(bag, [topics.STATE]).by_topic(topics.STATE)}
    except BagError as error:
        print(f"[{stack}] the recorder's bag is unreadable: {error}")
        recorded = set()
    return SoakResult(stack, elapsed, len(probe.arrivals), final, largest, gaps, float(answered), applied,
                      latency_figures, rss,
                      len(recorded), len(set(probe.arrivals) - recorded))


def _bring_up(executor, node, probe: Probe, procs: dict[str, subprocess.Popen], start_robot, robot_name: str,
              logs: Path) -> None:
    """Wait for the recorder and policy_node, then start the robot and wait for its first state."""
    deadline = time.monotonic() + START_TIMEOUT_S
    while node.count_subscribers(topics.STATE) < 3 or node.count_publishers(topics.COMMAND) < 1:
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline:
            raise TimeoutError(f"recorder/policy_node not up after {START_TIMEOUT_S:.0f} s (logs in {logs})")
    probe.clear()
    procs["robot"] = start_robot()
    while not probe.arrivals:
        executor.spin_once(timeout_sec=0.05)
        for name, p in procs.items():
            if p.poll() is not None:
                raise RuntimeError(f"{name} exited with {p.returncode} (logs in {logs})")
        if time.monotonic() > deadline:
            raise TimeoutError(f"no state from {robot_name} (logs in {logs})")


def _run_and_sample(stack: str, executor, probe: Probe, procs: dict[str, subprocess.Popen], args: argparse.Namespace,
                    samples: dict[str, list[tuple[float, int]]]) -> float:
    """Spin for ``args.duration`` seconds, sampling every process's RSS; the seconds it ran."""
    t0 = time.monotonic()
    next_sample, next_progress = t0, t0 + 60.0
    while (now := time.monotonic()) - t0 < args.duration:
        if now >= next_sample:
            for name, p in procs.items():
                samples.setdefault(name, []).append((now - t0, tree_rss_bytes(p.pid)))
            next_sample += args.sample
        if now >= next_progress:
            print(f"[{stack}] {now - t0:.0f} s: {len(probe.arrivals)} states", flush=True)
            next_progress += 60.0
        executor.spin_once(timeout_sec=0.01)
    for name, p in procs.items():
        samples[name].append((time.monotonic() - t0, tree_rss_bytes(p.pid)))
    return time.monotonic() - t0


def _stop_all(procs: dict[str, subprocess.Popen]) -> None:
    # Robot first, recorder last: the recorder sees everything the others published.
    for name in ("robot", "policy", "recorder"):
        if name in procs:
            procs[name].send_signal(signal.SIGINT)
            try:
                procs[name].wait(timeout=20)
            except subprocess.TimeoutExpired:
                procs[name].kill()


def _rss_figures(samples: dict[str, list[tuple[float, int]]], warmup: float) -> dict[str, tuple[float, float, float]]:
    """Per process: RSS at the start, after the warm-up and at the end [MB]."""
    rss = {}
    for name, series in samples.items():
        after_warmup = next((b for t, b in series if t >= warmup), series[-1][1])
        rss[name] = (series[0][1] / MB, after_warmup / MB, series[-1][1] / MB)
    return rss


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=600.0, help="seconds per stack")
    parser.add_argument("--stacks", nargs="+", choices=sorted(STACKS) + ["faults", "load"], default=["sim", "driver"])
    parser.add_argument("--warmup", type=float, default=60.0, help="RSS growth counts from this many seconds on")
    parser.add_argument("--sample", type=float, default=5.0, help="seconds between RSS samples")
    parser.add_argument("--policy", default="feedback_net", help="policy_node's policy_kind")
    parser.add_argument("--keep", action="store_true", help="keep the logs and bags (printed path)")
    parser.add_argument("--busy", type=int, default=3, help="busy cores of the load stack")
    parser.add_argument("--event-every", type=float, default=20.0, help="faults stack: mean seconds between events")
    parser.add_argument("--seed", type=int, default=0, help="faults stack: of the event times and kinds")
    parser.add_argument("--policy-params", default="", help="load/faults stacks: policy_node's parameter file "
                        "(default: the installed policy_node_real.yaml)")
    args = parser.parse_args()
    if not (args.duration > 0 and 0 <= args.warmup < args.duration and args.sample > 0):
        parser.error("need --duration > 0, 0 <= --warmup < --duration and --sample > 0")

    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)
    rclpy.init()
    node = rclpy.create_node("bench_soak_probe")
    probe = Probe(node)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    logs = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    results = []
    try:
        for stack in args.stacks:
            folder = logs / stack
            folder.mkdir()
            if stack in STACKS:
                result = soak(stack, executor, probe, args, folder)
                results.append(result)
            else:
                result = fault_soak(stack, executor, probe, args, folder)
            print(result.report(), flush=True)
            print(f"load average: {' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown()
    ok = all(r.applied.fraction >= 0.999 and r.answered >= 0.999 and r.missing_from_bag == 0
             and all(end - warm < 5.0 for _, warm, end in r.rss_mb.values()) for r in results)
    if results:  # the plain stacks' targets (the fault stacks report their counts)
        print(f"targets (>= 99.9 % answered and applied, complete bag, < 5 MB RSS growth): {'met' if ok else 'MISSED'}")
    if args.keep:
        print(f"logs and bags: {logs}")
    else:
        shutil.rmtree(logs, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
