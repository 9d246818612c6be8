"""sim_node over DDS: lockstep speed with a trivial controller, realtime period jitter.

  * lockstep: sim_node in another process, this process answers every /hopper/state with a zero
    TorqueCommand stamped like the state; steps/s and the real-time factor (target >= 5x).
  * realtime: inter-arrival times of /hopper/state at a subscriber in this process over
    --duration seconds; p50/p99 of |dt - 10 ms| (target p99 < 1 ms) and the mean rate.

    source scripts/env.sh && python benchmarks/bench_sim_node.py [--duration 60] [--steps 2000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("hopper_common", "hopper_sim"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))
from hopper_common.testing.domains import claim_domain_id, isolate  # noqa: E402

_DOMAIN = claim_domain_id()  # a ROS domain id of the tests' range, held for this process's life
isolate(os.environ, _DOMAIN)  # DDS on 127.0.0.1 only (the profile scripts/env.sh sets)


import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from tqdm import tqdm  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_msgs.msg import HopperState, TorqueCommand  # noqa: E402

PRIORITY = 0


def raise_priority() -> None:
    if PRIORITY > 0:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(PRIORITY))


def start_node(mode: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), OMP_NUM_THREADS="1")
    return subprocess.Popen(
        (["chrt", "-f", str(PRIORITY)] if PRIORITY > 0 else [])
        + [sys.executable, "-m", "hopper_sim.sim_node", "--ros-args", "-p", f"clock_mode:={mode}",
         "-p", "lockstep_timeout_s:=2.0", "-p", f"realtime_priority:={PRIORITY}", "--log-level", "error"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )


def stop(process: subprocess.Popen) -> None:
    process.send_signal(2)
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()


def wait_for_peer(node: Node) -> None:
    end = time.monotonic() + 30
    while time.monotonic() < end:
        if node.count_publishers(topics.STATE) and node.count_subscribers(topics.COMMAND):
            return
        rclpy.spin_once(node, timeout_sec=0.05)
    raise RuntimeError("sim_node not discovered within 30 s")


def bench_lockstep(steps: int) -> None:
    node = Node("bench_controller")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(TorqueCommand, topics.COMMAND, qos)
    received: list[float] = []

    def answer(msg: HopperState) -> None:
        cmd = TorqueCommand()
        cmd.header.stamp = msg.header.stamp
        pub.publish(cmd)
        received.append(time.perf_counter())

    node.create_subscription(HopperState, topics.STATE, answer, qos)
    process = start_node("lockstep")
    try:
        wait_for_peer(node)
        with tqdm(total=steps + 100, desc="lockstep", file=sys.stderr) as bar:
            while len(received) < steps + 100:
                n = len(received)
                rclpy.spin_once(node, timeout_sec=1.0)
                bar.update(len(received) - n)
    finally:
        stop(process)
        node.destroy_node()
    t = np.array(received[100:])  # after warm-up
    per_step = np.diff(t)
    rate = (len(t) - 1) / (t[-1] - t[0])
    print(f"lockstep over DDS: {rate:.0f} steps/s = real-time x{rate * 0.01:.2f} "
          f"(round trip median {np.median(per_step) * 1e3:.3f} ms, p99 {np.percentile(per_step, 99) * 1e3:.3f} ms, {len(t)} steps)")


def bench_realtime(duration_s: float) -> None:
    node = Node("bench_listener")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    arrivals: list[int] = []
    node.create_subscription(HopperState, topics.STATE, lambda m: arrivals.append(time.monotonic_ns()), qos)
    process = start_node("realtime")
    try:
        wait_for_peer(node)
        end_warmup = time.monotonic() + 1.0
        while time.monotonic() < end_warmup:
            rclpy.spin_once(node, timeout_sec=0.05)
        arrivals.clear()
        end = time.monotonic() + duration_s
        with tqdm(total=int(duration_s), desc="realtime [s]", file=sys.stderr) as bar:
            last = time.monotonic()
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
                if time.monotonic() - last >= 1.0:
                    bar.update(1)
                    last += 1.0
    finally:
        stop(process)
        node.destroy_node()
    t = np.array(arrivals, dtype=np.int64)
    dt = np.diff(t) * 1e-9
    jitter = np.abs(dt - 0.01)
    rate = (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)
    print(f"realtime over DDS ({duration_s:g} s, {len(t)} states): rate {rate:.3f} Hz, period |dt - 10 ms| "
          f"p50 {np.percentile(jitter, 50) * 1e3:.3f} ms, p99 {np.percentile(jitter, 99) * 1e3:.3f} ms, "
          f"max {jitter.max() * 1e3:.3f} ms")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="realtime jitter measurement [s]")
    parser.add_argument("--steps", type=int, default=2000, help="lockstep steps to time")
    parser.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority of node and benchmark (root)")
    args = parser.parse_args()
    global PRIORITY
    PRIORITY = args.priority
    raise_priority()
    rclpy.init()
    try:
        bench_lockstep(args.steps)
        bench_realtime(args.duration)
    finally:
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
