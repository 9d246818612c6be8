#!/usr/bin/env python3
"""driver_node on the emulated robot beside policy_node and a recorder: states/s, commands applied, CPU.

The issue asks for /hopper/state at 100 Hz from the driver. On the 2-core machine the three
processes share the CPU with the emulated board (hopper_sim physics at 1 kHz), so the rate is
measured, not assumed: each run starts recorder_node, policy_node (``--policy``, ``robot:=real``) and
``driver_node emulate:=true``, waits until states flow, then counts the /hopper/state messages a
probe receives over ``--window`` seconds of wall time and the CPU seconds each process used, and
"commands applied / commands sent": the commands policy_node sent in the window whose torque the
driver's next ``/joint_states`` effort reports (:func:`hopper_driver.command_matching.count_applied`).
Prints every run and the median over ``--runs``, with the load average (the machine is shared).

    source scripts/env.sh
    python benchmarks/bench_driver_node.py [--runs 5] [--window 10] [--policy pd_hop|feedback_net]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from hopper_common.testing.domains import claim_domain_id, isolate  # noqa: E402

_DOMAIN = claim_domain_id()  # a ROS domain id of the tests' range, held for this process's life
isolate(os.environ, _DOMAIN)  # DDS on 127.0.0.1 only (the profile scripts/env.sh sets)


import rclpy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_driver.command_matching import count_applied  # noqa: E402
from hopper_driver.driver_core import DriverConfig  # noqa: E402
from hopper_msgs.msg import HopperState, TorqueCommand  # noqa: E402

START_TIMEOUT_S = 90.0


def cpu_seconds(pid: int) -> float:
    """User + system CPU of a process and its direct children (``ros2 run`` wraps the node)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    children = open(f"/proc/{pid}/task/{pid}/children").read().split()
    for p in [pid, *map(int, children)]:
        fields = open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


class Probe:
    """What the benchmark sees on the topics: state arrival times, commands and efforts by stamp."""

    def __init__(self, node) -> None:
        self.stamps: list[float] = []
        self.commands: dict[int, tuple[float, float]] = {}
        self.efforts: dict[int, tuple[float, float]] = {}
        node.create_subscription(HopperState, topics.STATE, lambda _msg: self.stamps.append(time.monotonic()), 100)
        node.create_subscription(TorqueCommand, topics.COMMAND,
                                 lambda m: self.commands.__setitem__(stamp_ns(m), (m.hip, m.knee)), 100)
        node.create_subscription(JointState, topics.JOINT_STATES,
                                 lambda m: self.efforts.__setitem__(stamp_ns(m), (m.effort[1], m.effort[2])), 100)

    def clear(self) -> None:
        self.stamps.clear()
        self.commands.clear()
        self.efforts.clear()


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def one_run(node, probe: Probe, window_s: float, policy: str, logs: Path) -> dict[str, float]:
    def start(argv: list[str], name: str) -> subprocess.Popen:
        return subprocess.Popen(["ros2", "run", *argv], stdout=open(logs / f"{name}.log", "w"),
                                stderr=subprocess.STDOUT)

    procs = {
        "recorder": start(["hopper_controller", "recorder_node", "--ros-args", "-p", f"output:={logs / 'bag'}",
                           "-p", f"topics:=[{topics.STATE},{topics.COMMAND},{topics.JOINT_STATES}]"], "recorder"),
        "policy": start(["hopper_controller", "policy_node", "--ros-args", "-p", f"policy_kind:={policy}",
                         "-p", "robot:=real"], "policy"),
    }
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while node.count_subscribers(topics.STATE) < 3 or node.count_publishers(topics.COMMAND) < 1:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise TimeoutError(f"recorder/policy_node not up after {START_TIMEOUT_S:.0f} s (logs in {logs})")
        procs["driver"] = start(["hopper_driver", "driver_node", "--ros-args", "-p", "emulate:=true",
                                 "-p", "wait_for_subscribers:=3"], "driver")
        probe.clear()
        stamps = probe.stamps
        while len(stamps) < 50:
            rclpy.spin_once(node, timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise TimeoutError(f"driver_node published {len(stamps)} states (logs in {logs})")
        cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
        n0, t0 = len(stamps), time.monotonic()
        first_command = max(probe.commands, default=0)
        while time.monotonic() - t0 < window_s:
            rclpy.spin_once(node, timeout_sec=0.05)
        n1, t1 = len(stamps), time.monotonic()
        last_state = max(probe.efforts)
        cpu1 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
    finally:
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
    elapsed = t1 - t0
    window = {s: c for s, c in probe.commands.items() if first_command < s < last_state}
    applied = count_applied(window, probe.efforts, DriverConfig().torque_limit)
    return {"states_per_s": (n1 - n0) / elapsed, "applied": applied,
            **{f"cpu_{k}": (cpu1[k] - cpu0[k]) / elapsed for k in procs}}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--window", type=float, default=10.0, help="seconds counted per run")
    parser.add_argument("--policy", default="feedback_net", help="policy_node's policy_kind")
    args = parser.parse_args()

    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    rclpy.init()
    node = rclpy.create_node("bench_driver_node_probe")
    probe = Probe(node)
    logs = Path(tempfile.mkdtemp(prefix="bench_driver_node_"))
    results = []
    try:
        for run in range(args.runs):
            folder = logs / f"run{run}"
            folder.mkdir()
            r = one_run(node, probe, args.window, args.policy, folder)
            results.append(r)
            print(f"run {run}: {r['states_per_s']:.1f} states/s, {r['applied']}; CPU s/s: driver {r['cpu_driver']:.2f}, "
                  f"policy {r['cpu_policy']:.2f}, recorder {r['cpu_recorder']:.2f}", flush=True)
    finally:
        node.destroy_node()
        rclpy.shutdown()
    rates = [r["states_per_s"] for r in results]
    sent = sum(r["applied"].sent for r in results)
    applied = sum(r["applied"].applied for r in results)
    zeroed = sum(r["applied"].zeroed for r in results)
    print(f"median {statistics.median(rates):.1f} states/s over {len(rates)} runs of {args.window:.0f} s "
          f"(min {min(rates):.1f}, target 100); runs >= 99 states/s: {sum(r >= 99 for r in rates)}/{len(rates)}; "
          f"driver CPU median {statistics.median(r['cpu_driver'] for r in results):.2f} s/s")
    print(f"commands applied / commands sent: {applied}/{sent} = {100 * applied / max(sent, 1):.2f} % "
          f"(target >= 99.5 %), {zeroed} applied as zero; worst run "
          f"{100 * min(r['applied'].fraction for r in results):.2f} %")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    shutil.rmtree(logs, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
