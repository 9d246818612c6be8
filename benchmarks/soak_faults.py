"""The fault-injection stacks of bench_soak.py: the emulated robot guarded by the real robot's policy_node.

driver_node (``emulate:=true``, stepped) and policy_node (``--params-file policy_node_real.yaml``:
nothing moves until armed and started; a fault latches) with busy cores beside them (one Python
``while 1: pass`` loop each), armed and started by this probe as an operator would:

* ``load``: ``--busy`` cores (3 by default) for the whole run, nothing else;
* ``faults``: a recorder too; one busy core for the first half, two for the second; at seeded random
  times (``--event-every`` seconds apart on average) an e-stop on ``/hopper/estop`` (then the
  operator resets it: policy_node's reset service, the driver's re-arm, arm, start), a SIGKILL of
  policy_node (restarted, armed, started) or a SIGKILL of the recorder (restarted into a new bag).

Counted: commands applied (:func:`hopper_driver.command_matching.count_applied` over every command,
and the non-zero ones applied as zero), latched faults of policy_node (``latched_faults`` of its
/diagnostics, summed over its restarts) and of the driver (safe mode, with its reason; a rail-ADC-stuck
trip is counted as such), policy_node's log lines (a flood shows), and per recorder the states the
probe saw while it ran that its bag lacks (a killed recorder may lose its last unfinished chunk,
``chunk_duration_s`` = 1 s: the loss within the last 1.5 s before a kill is reported apart).
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from ament_index_python.packages import get_package_share_directory
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from hopper_common import topics
from hopper_common.rosbag2_read import BagError, read_bag
from hopper_common.topics import DRIVER_REARM_SERVICE
from hopper_driver.command_matching import AppliedCount, count_applied
from hopper_driver.driver_core import DriverConfig

START_TIMEOUT_S = 90.0
KILL_TAIL_S = 1.5  # a killed recorder's last unfinished chunk (1 s) and the messages in flight
RECORDED = (topics.STATE, topics.COMMAND, topics.JOINT_STATES)
EVENTS = ("estop", "kill_policy", "kill_recorder")


def real_params_file() -> str:
    return str(Path(get_package_share_directory("hopper_controller")) / "config" / "policy_node_real.yaml")


@dataclass
class FaultRun:
    stack: str
    duration_s: float
    applied: AppliedCount = AppliedCount(0, 0, 0, 0)
    commanding: float = 0.0  # of the states answered, the share answered with a non-zero torque
    states: int = 0
    events: dict[str, int] = field(default_factory=dict)
    policy_latched: int = 0
    policy_latched_reasons: list[str] = field(default_factory=list)
    policy_episodes: int = 0
    driver_trips: list[str] = field(default_factory=list)
    policy_log_lines: int = 0
    start_refusals: int = 0
    rearms_refused: int = 0
    bags: list[tuple[str, int, int, int]] = field(default_factory=list)  # how it ended, states seen, lost, lost in the tail

    def report(self) -> str:
        adc = sum("ADC stuck" in t for t in self.driver_trips)
        lost = sum(b[2] for b in self.bags)
        tail = sum(b[3] for b in self.bags)
        lines = [
            f"[{self.stack}] {self.duration_s:.0f} s: {self.states} states ({self.states / self.duration_s:.1f}/s of wall "
            f"time); events {self.events or 'none'}",
            f"[{self.stack}] {self.applied}; {100 * self.commanding:.2f} % of the answers a non-zero torque "
            f"(a latched fault answers zeros, applied as zeros)",
            f"[{self.stack}] policy_node: {self.policy_latched} latched fault(s) {self.policy_latched_reasons or ''}, "
            f"{self.policy_episodes} recoverable fault episode(s), {self.start_refusals} refused start(s), "
            f"{self.policy_log_lines} log lines in all",
            f"[{self.stack}] driver safe-mode trips: {len(self.driver_trips)} ({adc} rail-ADC-stuck) {self.driver_trips or ''}; "
            f"re-arms refused: {self.rearms_refused}",
        ]
        if self.bags:
            lines.append(f"[{self.stack}] bags: {len(self.bags)}; states lost {lost} of "
                         f"{sum(b[1] for b in self.bags)}, {tail} of them in a killed recorder's last "
                         f"{KILL_TAIL_S:g} s; {lost - tail} elsewhere: {self.bags}")
        return "\n".join(lines)


class Operator:
    """The probe's view of the two nodes and the operator's requests."""

    def __init__(self, node, executor, probe) -> None:
        self.node, self.executor, self.probe = node, executor, probe
        self.policy: dict[str, str] = {}
        self.driver: dict[str, str] = {}
        self.driver_trips: list[str] = []
        self._driver_mode = ""  # as the driver last reported it (``driver`` may be marked "?" meanwhile)
        self.estop = node.create_publisher(Bool, topics.ESTOP, 10)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 50)
        self._clients: dict[str, object] = {}

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values} | {"message": status.message}
            if status.name.endswith("policy_node"):
                self.policy = values
            elif status.name.startswith("driver_node"):
                if values.get("mode") == "safe" and self._driver_mode != "safe":
                    self.driver_trips.append(status.message)
                self._driver_mode = values.get("mode", "")
                self.driver = values

    def spin_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out waiting for {what}")
            self.executor.spin_once(timeout_sec=0.01)

    def pause(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def call(self, service: str, timeout_s: float = 10.0) -> tuple[bool, str]:
        """One request; a request that reached a killed server (the graph still lists it for a
        while) goes unanswered: then a new client asks again."""
        for _ in range(3):
            client = self._clients.get(service) or self.node.create_client(Trigger, service)
            self._clients[service] = client
            if not client.wait_for_service(timeout_sec=30.0):
                return False, f"{service} not offered"
            future = client.call_async(Trigger.Request())
            end = time.monotonic() + timeout_s
            while not future.done() and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.01)
            if future.done():
                result = future.result()
                return bool(result.success), str(result.message)
            self.node.destroy_client(self._clients.pop(service))
        return False, f"{service}: no answer"

    def arm_and_start(self) -> bool:
        """Until running (the start needs a fresh state; a slowed robot may not have one at once)."""
        for _ in range(20):
            self.call(topics.ARM_SERVICE)
            ok, _ = self.call(topics.START_SERVICE)
            if ok:
                return True
            self.pause(0.05)
        return False


def _busy(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(n)]


def _stop(process: subprocess.Popen, sig: int = signal.SIGINT) -> None:
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


class FaultSoak:
    """One run of a load/faults stack: its processes, the injected events, the counts."""

    def __init__(self, stack: str, executor, probe, args, logs: Path) -> None:
        self.stack, self.executor, self.probe, self.args, self.logs = stack, executor, probe, args, logs
        self.node = executor.get_nodes()[0]
        self.op = Operator(self.node, executor, probe)
        self.rng = np.random.default_rng(args.seed)
        self.counter: dict[str, int] = {}
        self.procs: dict[str, subprocess.Popen] = {}
        self.busy: list[subprocess.Popen] = []
        self.recorders: list[tuple[Path, Path, float | None, str]] = []  # bag, log, killed at, how it ended
        self.result = FaultRun(stack, args.duration)

    def _start(self, argv: list[str], name: str) -> subprocess.Popen:
        self.counter[name] = self.counter.get(name, 0) + 1
        return subprocess.Popen(["ros2", "run", *argv], stdout=open(self.logs / f"{name}{self.counter[name]}.log", "w"),
                                stderr=subprocess.STDOUT)

    def _start_policy(self) -> None:
        self.procs["policy"] = self._start(["hopper_controller", "policy_node", "--ros-args", "--params-file",
                                            self.args.policy_params or real_params_file(), "-p", "diagnostics_period_s:=0.2"],
                                           "policy")

    def _policy_up(self, what: str) -> None:
        # A policy_node that reports no safety clock (an older one) counts wall time: its first report will do.
        self.op.spin_until(lambda: self.op.policy.get("safety_clock", "/clock") == "/clock"
                           and int(self.op.policy.get("states_answered", "0")) > 0, START_TIMEOUT_S, what)

    def _start_recorder(self) -> None:
        bag = self.logs / f"bag{len(self.recorders)}"
        self.procs["recorder"] = self._start(["hopper_controller", "recorder_node", "--ros-args", "-p", f"output:={bag}",
                                              "-p", f"topics:=[{','.join(RECORDED)}]"], "recorder")
        self.recorders.append((bag, self.logs / f"recorder{self.counter['recorder']}.log", None, "running"))

    def _end_recorder(self, how: str) -> None:
        bag, log, _, _ = self.recorders[-1]
        self.recorders[-1] = (bag, log, time.monotonic(), how)

    def _inject(self, event: str) -> None:
        op, result = self.op, self.result
        result.events[event] = result.events.get(event, 0) + 1
        if event == "estop":
            op.estop.publish(Bool(data=True))
            op.spin_until(lambda: op.policy.get("mode") == "estop", 10.0, "the e-stop")
            op.call(topics.ESTOP_RESET_SERVICE)
            op.call(DRIVER_REARM_SERVICE)
        elif event == "kill_policy":
            result.policy_episodes += int(op.policy.get("fault_episodes", "0"))
            self.procs["policy"].kill()
            self.procs["policy"].wait()
            self._start_policy()
            op.policy = {}
            self._policy_up("the new policy_node")
        else:
            self.procs["recorder"].kill()
            self.procs["recorder"].wait()
            self._end_recorder("killed")
            self._start_recorder()

    def _operator_restarts(self) -> None:
        """After an event, or a latched fault or driver trip that was not injected (counted as such)."""
        op = self.op
        if op.driver.get("mode") == "safe":
            self.result.rearms_refused += 0 if op.call(DRIVER_REARM_SERVICE)[0] else 1
        op.policy["mode"] = op.driver["mode"] = "?"
        self.result.start_refusals += 0 if op.arm_and_start() else 1

    def _run(self) -> None:
        op, args = self.op, self.args
        subscribers = 2 if self.stack == "faults" else 1
        self._start_policy()
        if self.stack == "faults":
            self._start_recorder()
        op.spin_until(lambda: self.node.count_subscribers(topics.STATE) >= subscribers + 1, START_TIMEOUT_S, "policy/recorder")
        self.probe.clear()
        self.procs["driver"] = self._start(["hopper_driver", "driver_node", "--ros-args", "-p", "emulate:=true", "-p",
                                            f"wait_for_subscribers:={subscribers + 1}", "-p", "diagnostics_period_s:=0.2"],
                                           "driver")
        self._policy_up("policy_node on /clock")
        if not op.arm_and_start():
            raise RuntimeError(f"policy_node does not start: {op.policy} (logs in {self.logs})")
        self.busy = _busy(args.busy if self.stack == "load" else 1)
        t0 = time.monotonic()
        next_event = t0 + self.rng.exponential(args.event_every) if self.stack == "faults" else float("inf")
        second_core = self.stack == "faults"
        while (now := time.monotonic()) - t0 < args.duration:
            if second_core and now - t0 >= args.duration / 2:
                self.busy += _busy(1)
                second_core = False
            if op.policy.get("mode") == "fault" or op.driver.get("mode") == "safe":
                self._operator_restarts()
            if now >= next_event:
                self._inject(EVENTS[int(self.rng.integers(len(EVENTS)))])
                self._operator_restarts()
                next_event = time.monotonic() + self.rng.exponential(args.event_every)
            self.executor.spin_once(timeout_sec=0.01)
        self.result.duration_s = time.monotonic() - t0
        op.pause(0.5)  # the last reports
        self.result.policy_episodes += int(op.policy.get("fault_episodes", "0"))
        # Read before the shutdown, whose own stale stream is no finding.
        policy_logs = [p.read_text().splitlines() for p in sorted(self.logs.glob("policy*.log"))]
        self.result.policy_log_lines = sum(map(len, policy_logs))
        # With the real robot's file every fault latches: its one "running -> fault" line (an older
        # policy_node, without the latched_faults report, is counted the same way).
        self.result.policy_latched_reasons = [line.split("]: ", 1)[-1] for log in policy_logs for line in log
                                              if "running -> fault" in line]
        self.result.policy_latched = len(self.result.policy_latched_reasons)

    def _count_bags(self) -> None:
        probe = self.probe
        wall_minus_monotonic = time.time() - time.monotonic()
        for bag, log, down, how in self.recorders:
            # States the probe saw while this recorder was surely subscribed: from 0.5 s after its log
            # said it matched /hopper/state (ROS log stamps are wall-clock seconds).
            matched = re.search(r"\[(\d+\.\d+)\] \[recorder_node\]: matched /hopper/state", log.read_text())
            if matched is None:
                self.result.bags.append((f"{how} before it matched /hopper/state", 0, 0, 0))
                continue
            up = float(matched.group(1)) - wall_minus_monotonic + 0.5
            seen = {s for s, t in probe.arrivals.items() if up <= t <= down}
            tail = {s for s in seen if probe.arrivals[s] > down - KILL_TAIL_S} if how == "killed" else set()
            try:
                recorded = {m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec
                            for m in read_bag(bag, [topics.STATE]).by_topic(topics.STATE)}
            except BagError as error:
                print(f"[{self.stack}] {bag.name} unreadable: {error}")
                recorded = set()
            lost = seen - recorded
            self.result.bags.append((how, len(seen), len(lost), len(lost & tail)))

    def run(self) -> FaultRun:
        try:
            self._run()
        finally:
            for p in self.busy:
                p.kill()
            for name in ("policy", "driver", "recorder"):
                if name in self.procs:
                    _stop(self.procs[name])
            if self.recorders and self.recorders[-1][2] is None:
                self._end_recorder("stopped")
        for _ in range(200):
            self.executor.spin_once(timeout_sec=0.0)
        self.result.states = len(self.probe.arrivals)
        self.result.applied = count_applied(self.probe.commands, self.probe.efforts, DriverConfig().torque_limit)
        answers = list(self.probe.commands.values())
        self.result.commanding = sum(1 for hip, knee in answers if hip != 0.0 or knee != 0.0) / max(len(answers), 1)
        self.result.driver_trips = self.op.driver_trips
        self._count_bags()
        return self.result


def fault_soak(stack: str, executor, probe, args, logs: Path) -> FaultRun:
    return FaultSoak(stack, executor, probe, args, logs).run()
