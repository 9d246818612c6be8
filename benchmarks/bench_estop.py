"""E-stop latency with the stack hopping: key press (or Foxglove request) -> first zero-torque command.

sim_node (realtime clock) and policy_node run as processes and hop; the operator console
(``ros2 run hopper_controller operator``) runs in a pseudo-terminal this script types into. Per press
the time runs from just before the key is written to the pty until this process receives the first
/hopper/command with zero torque (an upper bound: it includes the command's own DDS hop to this
process). Then reset / arm / start through the console, wait until the policy runs again, and repeat.
Two conditions: idle, and with one core kept busy by a spinning process this script starts.

    source scripts/env.sh && python benchmarks/bench_estop.py [--presses 20] [--foxglove]

``--foxglove`` also measures the e-stop from a Foxglove client (hopper_viz foxglove_view's
client-publish channel on 127.0.0.1) the same way.
"""

from __future__ import annotations

import argparse
import os
import pty
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

from hopper_common.testing.domains import claim_domain_id, isolate  # noqa: E402

_DOMAIN = claim_domain_id()  # a ROS domain id of the tests' range, held for this process's life
isolate(os.environ, _DOMAIN)  # DDS on 127.0.0.1 only (the profile scripts/env.sh sets)


import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_msgs.msg import TorqueCommand  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONTROLLER = "hopper_controller: policy_node"


class Probe(Node):
    """Receives every /hopper/command and policy_node's mode, stamped with this process's monotonic clock."""

    def __init__(self) -> None:
        super().__init__("bench_estop_probe")
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.commands: list[tuple[float, float, float]] = []
        self.mode = "?"
        self.repeats = 0  # re-pressed reset/arm/start keys (refused under load)
        self.create_subscription(TorqueCommand, topics.COMMAND, self._on_command, qos)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos)
        # When the e-stop request itself reached this process: splits the latency into the console's
        # part (key -> request on the graph) and the controller's (request -> zero torque).
        self.estops: list[float] = []
        self.create_subscription(Bool, topics.ESTOP, lambda _msg: self.estops.append(time.monotonic()), qos)

    def _on_command(self, msg: TorqueCommand) -> None:
        self.commands.append((time.monotonic(), msg.hip, msg.knee))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == CONTROLLER:
                self.mode = {kv.key: kv.value for kv in status.values}.get("mode", "?")

    def wait(self, condition: Callable[[], bool], what: str, timeout_s: float = 30.0) -> None:
        end = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > end:
                raise RuntimeError(f"timed out after {timeout_s} s waiting for {what}")
            rclpy.spin_once(self, timeout_sec=0.01)

    def first_zero_after(self, t0: float) -> float | None:
        for t, hip, knee in self.commands:
            if t >= t0 and hip == 0.0 and knee == 0.0:
                return t
        return None

    def running_with_torque(self) -> bool:
        recent = self.commands[-5:]
        return self.mode == "running" and len(recent) == 5 and all(h != 0.0 or k != 0.0 for _, h, k in recent)


class Console:
    """The operator console in a pty; its output is drained (and searched) by a thread."""

    def __init__(self, env: dict[str, str], ros_args: list[str]) -> None:
        self.master, slave = pty.openpty()
        os.set_blocking(self.master, True)
        self.process = subprocess.Popen([sys.executable, "-m", "hopper_controller.operator_node", *ros_args], stdin=slave,
                                        stdout=slave, stderr=slave, env=dict(env, TERM="xterm", LINES="40", COLUMNS="140"),
                                        start_new_session=True)
        os.close(slave)
        self.output = bytearray()
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:
                return
            if not chunk:
                return
            self.output += chunk

    def press(self, key: bytes) -> float:
        t0 = time.monotonic()
        os.write(self.master, key)
        return t0

    def stop(self, log: Path) -> None:
        log.write_bytes(bytes(self.output))  # the raw terminal output, for a post-mortem
        if self.process.poll() is not None:
            return
        os.write(self.master, b"q")
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.process.kill()


class FoxgloveEstop:
    """foxglove_view on 127.0.0.1:``port`` and one client connection to it kept open (as the app keeps
    its own); :meth:`trigger` sends the e-stop service call."""

    def __init__(self, port: int, niceness: int, env: dict[str, str], logs: Path) -> None:
        self.port = port
        self.viewer = start([sys.executable, "-m", "hopper_viz.foxglove_view", "--ros-args", "-p", f"port:={port}",
                             "-p", f"niceness:={niceness}"], env, logs / "foxglove_view.log")
        self.calls = 0

    def __enter__(self) -> "FoxgloveEstop":
        import json

        from websockets.sync.client import connect

        deadline = time.monotonic() + 60
        while True:
            try:
                self.ws = connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline or self.viewer.poll() is not None:
                    raise
                time.sleep(0.1)
        self.service_id = None
        while self.service_id is None:
            message = self.ws.recv(timeout=30)
            if isinstance(message, str) and json.loads(message)["op"] == "advertiseServices":
                self.service_id = json.loads(message)["services"][0]["id"]
        # The answers are drained by a thread so that the server never waits on this client.
        threading.Thread(target=self._drain, daemon=True).start()
        return self

    def _drain(self) -> None:
        try:
            while True:
                self.ws.recv()
        except Exception:  # closed at the end
            return

    def trigger(self) -> float:
        from hopper_viz.estop_service import service_call_request

        self.calls += 1
        frame = service_call_request(self.service_id, self.calls)
        t0 = time.monotonic()
        self.ws.send(frame)
        return t0

    def __exit__(self, *_exc: object) -> None:
        self.ws.close()
        stop(self.viewer)


def start(argv: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    with open(log, "w") as out:
        return subprocess.Popen(argv, env=env, stdout=out, stderr=subprocess.STDOUT)


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(2)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()


def rearm(probe: Probe, press: Callable[[bytes], float]) -> int:
    """reset -> idle, arm -> armed, start -> running, each confirmed by policy_node's report; a refused
    request (start needs a state within the watchdog timeout, which a loaded core misses) is pressed
    again, as an operator would. Returns the number of repeated presses."""
    repeats = 0
    for key, mode in ((b"r", "idle"), (b"a", "armed"), (b"s", "running")):
        for attempt in range(50):
            press(key)
            try:
                probe.wait(lambda m=mode: probe.mode == m, f"mode {mode} after key {key!r}", 2.0)
                break
            except RuntimeError:
                if attempt == 49:
                    raise
                repeats += 1
    probe.wait(probe.running_with_torque, "torque again after start", 15.0)
    return repeats


def warm_up(probe: Probe, trigger: Callable[[], float], press: Callable[[bytes], float]) -> None:
    """One unmeasured e-stop through a path just started: until policy_node has discovered the new
    publisher, DDS delivers it nowhere (a viewer running for a while has long been discovered)."""
    for _ in range(20):
        probe.wait(probe.running_with_torque, "the hopper running with torque", 30.0)
        trigger()
        try:
            probe.wait(lambda: probe.mode == "estop", "mode estop after the warm-up e-stop", 2.0)
            break
        except RuntimeError:
            continue
    probe.commands.clear()
    probe.estops.clear()
    rearm(probe, press)


def measure(probe: Probe, presses: int, trigger: Callable[[], float], press: Callable[[bytes], float]
            ) -> tuple[list[float], list[float]]:
    """Per press: key -> first zero torque [ms], and key -> the e-stop request seen on the graph [ms]."""
    latencies, requests = [], []
    for _ in range(presses):
        probe.wait(probe.running_with_torque, "the hopper running with torque", 30.0)
        t0 = trigger()
        probe.wait(lambda: probe.first_zero_after(t0) is not None, "a zero-torque command after the e-stop", 5.0)
        latencies.append(1e3 * (probe.first_zero_after(t0) - t0))
        seen = [t for t in probe.estops if t >= t0]
        requests.append(1e3 * (seen[0] - t0) if seen else float("nan"))
        probe.wait(lambda: probe.mode == "estop", "mode estop", 5.0)
        probe.commands.clear()
        probe.estops.clear()
        probe.repeats += rearm(probe, press)
    return latencies, requests


def report(name: str, values: list[float], bar_ms: float) -> None:
    a = np.array(values)
    print(f"{name}: n={len(a)} median {np.median(a):.1f} ms, p90 {np.percentile(a, 90):.1f} ms, max {a.max():.1f} ms "
          f"(bar {bar_ms:g} ms: {int((a <= bar_ms).sum())}/{len(a)} within); load average {os.getloadavg()[0]:.2f}")
    print("  " + " ".join(f"{v:.1f}" for v in a))


def run(args: argparse.Namespace, logs: Path) -> None:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    priority = ["--ros-args", "-p", f"realtime_priority:={args.realtime_priority}"]
    policy = start([sys.executable, "-m", "hopper_controller.policy_node", *priority], env, logs / "policy_node.log")
    sim = start([sys.executable, "-m", "hopper_sim.sim_node", *priority, "-p", "clock_mode:=realtime"], env,
                logs / "sim_node.log")
    console = Console(env, priority)
    busy = None
    rclpy.init()
    probe = Probe()
    if args.realtime_priority > 0:  # the probe too, or its own wake-ups would be measured as latency
        from hopper_controller.policy_node import raise_priority

        problem = raise_priority(args.realtime_priority)
        if problem:
            print(f"probe: {problem}")
    try:
        probe.wait(lambda: probe.mode == "running" and len(probe.commands) > 10, "the stack hopping", 60.0)
        probe.wait(lambda: b"ready" in console.output, "the console to discover policy_node", 60.0)
        for condition in ("idle", "one busy core"):
            if condition == "one busy core":
                busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
            latencies, requests = measure(probe, args.presses, lambda: console.press(b" "), console.press)
            report(f"console e-stop key -> first zero torque, {condition}", latencies, 50.0)
            print(f"  of which key -> /hopper/estop request at this process: median {np.nanmedian(requests):.1f} ms, "
                  f"max {np.nanmax(requests):.1f} ms")
            print(f"  (reset/arm/start presses repeated after a refusal so far: {probe.repeats})")
            if args.foxglove:
                with FoxgloveEstop(args.port, args.viewer_niceness, env, logs) as fox:
                    warm_up(probe, fox.trigger, console.press)
                    latencies, requests = measure(probe, args.presses, fox.trigger, console.press)
                report(f"Foxglove e-stop call -> first zero torque, {condition}", latencies, 100.0)
                print(f"  of which call -> /hopper/estop request at this process: median {np.nanmedian(requests):.1f} ms")
    finally:
        if busy is not None:
            busy.kill()
        console.stop(logs / "console.pty")
        for process in (sim, policy):
            stop(process)
        probe.destroy_node()
        rclpy.shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presses", type=int, default=20)
    parser.add_argument("--realtime-priority", type=int, default=0,
                        help="SCHED_FIFO priority of policy_node, sim_node and the console (their realtime_priority)")
    parser.add_argument("--foxglove", action="store_true", help="also the e-stop from a Foxglove client")
    parser.add_argument("--viewer-niceness", type=int, default=10, help="foxglove_view's niceness parameter (its default: 10)")
    parser.add_argument("--port", type=int, default=18765 + os.getpid() % 1000)
    parser.add_argument("--logs", type=Path, default=ROOT / "out" / "bench_estop")
    args = parser.parse_args()
    args.logs.mkdir(parents=True, exist_ok=True)
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()} at start; domain {os.environ['ROS_DOMAIN_ID']}; "
          f"realtime_priority {args.realtime_priority} (the probe's too); viewer niceness {args.viewer_niceness}")
    run(args, args.logs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
