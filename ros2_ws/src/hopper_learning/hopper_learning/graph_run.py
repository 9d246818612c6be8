"""One run of a policy on a live ROS graph, recorded as a bag: what the robot-side tools share.

A run is a fresh graph, started as a user would with ``ros2 run``: ``recorder_node`` (the bag),
``policy_node`` (the policy file, its action noise and seed), then ``driver_node`` on the CAN-level
emulated robot (``emulate:=true``, ``stamp_source:=steps``: the run's states are stamped 0, 10 ms,
...), which holds its first state until the recorder, policy_node and the caller's
:class:`StateProbe` have subscribed. The run ends after ``steps`` control steps of
robot time (counted by the probe, as states arrive), and every node is stopped with SIGINT, the
recorder last so it keeps the tail. A fresh emulator per run is the emulated robot's reset: it
starts at ``initial_state`` with its sensors zeroed, as the real robot starts a run held at x0.

Used by ``experiment real_transfer`` (the paper's hardware table) and by ``learn_on_robot`` (the
paper's iteration against the robot, :mod:`hopper_learning.loop.on_robot`).

On the robot itself (:func:`run_on_robot`) the driver is not ours to start: ``driver_node`` runs
on the robot's bus, and the reset is the operator's. Each run starts the recorder and policy_node
(``autostart:=false``: it answers with zero torque until started), asks the driver to hold the
start posture (``/hopper/driver/hold_posture``), waits until the operator confirms the base is at
x0, releases the hold and starts policy_node (``/hopper/arm``, ``/hopper/start``), whose
time-indexed policy then begins at its step 0; the run starts at that state
(:func:`first_driven_stamp`). The callers own rclpy's life cycle and the node, which must be
spun only by these functions while they run; rclpy is imported here lazily, for their service calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from hopper_common import topics
from hopper_common.state import CONTROL_PERIOD_S

# Recorded per run: the robot's report, the policy's answer and terms, the ground, and (emulator
# only) the true state beside the estimated one.
RECORDED_TOPICS = (topics.STATE, topics.EMULATOR_TRUE_STATE, topics.COMMAND, topics.POLICY_OUTPUT, topics.TERRAIN,
                   topics.JOINT_STATES, topics.DIAGNOSTICS)
# Who listens to /hopper/state: the driver holds its first state until all of them are matched.
LISTENERS = ("recorder", "policy_node", "probe")


def _stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class StateProbe:
    """The caller's /hopper/state subscriber: the driver waits for it too, and it counts the run."""

    def __init__(self, node: Any) -> None:
        from hopper_msgs.msg import HopperState

        self.count = 0
        self.first_stamp_ns: int | None = None  # of the first state since the last restart()
        self.last: Any = None  # the latest state message
        self.node = node
        node.create_subscription(HopperState, topics.STATE, self._on_state, 100)

    def restart(self) -> None:
        self.count, self.first_stamp_ns = 0, None

    def _on_state(self, msg: Any) -> None:
        self.count += 1
        self.last = msg
        if self.first_stamp_ns is None:
            self.first_stamp_ns = _stamp_ns(msg)


@dataclass(frozen=True)
class GraphRun:
    """What one run needs: the policy and its noise, the robot and the emulator's ground and start."""

    policy_file: Path
    policy_kind: str
    steps: int
    folder: Path  # the run's bag is folder/bag, the nodes' logs folder/logs
    robot: str = "real"
    emulator_seed: int = 0  # sensor noise of the emulated robot
    beta: float = 0.0  # policy_node's action noise Sigma = beta I [N^2 m^2]
    policy_seed: int = 0  # policy_node's noise draws
    initial_state: Sequence[float] | None = None  # (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot); None: x0^1
    driver_parameters: Sequence[str] = field(default_factory=tuple)  # more "-p name:=value" pairs (the ground)
    start_timeout_s: float = 90.0

    @property
    def bag(self) -> Path:
        return self.folder / "bag"


def _start_recorder_and_policy(graph: Any, run: GraphRun, autostart: bool = True) -> None:
    from hopper_common.graph_processes import ROS2_RUN

    graph.start("recorder", [*ROS2_RUN, "hopper_controller", "recorder_node", "--ros-args", "-p", f"output:={run.bag}",
                             "-p", f"topics:=[{','.join(RECORDED_TOPICS)}]"])
    graph.start("policy_node", [*ROS2_RUN, "hopper_controller", "policy_node", "--ros-args", "-p", f"robot:={run.robot}",
                                "-p", f"policy_kind:={run.policy_kind}", "-p", f"policy_file:={run.policy_file}",
                                "-p", f"autostart:={'true' if autostart else 'false'}",
                                "-p", f"beta:={float(run.beta)!r}", "-p", f"seed:={int(run.policy_seed)}"])


def run_on_graph(node: Any, probe: StateProbe, run: GraphRun) -> Path:
    """Run ``run`` on a fresh graph and return its bag; RuntimeError if a node exits or times out."""
    from hopper_common.graph_processes import ROS2_RUN, GraphProcesses

    if not (math.isfinite(run.beta) and run.beta >= 0.0):
        raise ValueError(f"action noise beta must be a non-negative variance, got {run.beta}")
    graph = GraphProcesses(run.folder / "logs", log=lambda _message: None)
    ros2 = list(ROS2_RUN)
    start = [] if run.initial_state is None else [
        "-p", f"emulator_initial_state:=[{','.join(repr(float(v)) for v in run.initial_state)}]"]
    try:
        _start_recorder_and_policy(graph, run)
        # The driver after them (not with them): it holds its first state until the state's listeners
        # are matched, but not until policy_node's commands reach it, and on a loaded machine its
        # first states then went unanswered (1 run in 5 at load 8 lost its first 5 commands).
        graph.wait_for(lambda: node.count_subscribers(topics.STATE) >= len(LISTENERS)
                       and node.count_publishers(topics.COMMAND) >= 1, "recorder and policy_node", run.start_timeout_s,
                       node)
        probe.count = 0
        graph.start("driver_node", ros2 + ["hopper_driver", "driver_node", "--ros-args", "-p", "emulate:=true",
                                           "-p", f"emulator_robot:={run.robot}",
                                           "-p", f"emulator_seed:={int(run.emulator_seed)}",
                                           "-p", "stamp_source:=steps", "-p", f"wait_for_subscribers:={len(LISTENERS)}",
                                           *start, *run.driver_parameters])
        # Two states beyond the run: the last state's command and the state it led to are recorded.
        duration_s = run.steps * CONTROL_PERIOD_S
        graph.wait_for(lambda: probe.count >= run.steps + 3, f"{duration_s:g} s of robot time",
                       run.start_timeout_s + 20 * duration_s, node)
    finally:
        graph.stop_all(("driver_node", "policy_node", "recorder"))  # the recorder last: it keeps the tail
    return run.bag


class OperatorStopped(RuntimeError):
    """The operator declined a run (the loop stops; the bags so far stay)."""


def _call(node: Any, srv_type: Any, name: str, request: Any, timeout_s: float) -> Any:
    """A service's answer; RuntimeError naming the service when it is absent or silent."""
    import time

    import rclpy

    client = node.create_client(srv_type, name)
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise RuntimeError(f"no {name} service within {timeout_s:g} s: is driver_node running on the robot?")
        future = client.call_async(request)
        deadline = time.monotonic() + timeout_s
        while not future.done():
            if time.monotonic() > deadline:
                raise RuntimeError(f"{name} did not answer within {timeout_s:g} s")
            rclpy.spin_once(node, timeout_sec=0.05)
        return future.result()
    finally:
        node.destroy_client(client)


def _trigger(node: Any, name: str, timeout_s: float) -> None:
    from std_srvs.srv import Trigger

    answer = _call(node, Trigger, name, Trigger.Request(), timeout_s)
    if not answer.success:
        raise RuntimeError(f"{name} refused: {answer.message}")


def _start_policy(node: Any, timeout_s: float, attempts: int = 10) -> None:
    """``/hopper/start``, again while policy_node refuses for a stale state stream (a host stall
    between two states: it starts only on a state of the last 30 ms, and the robot is released)."""
    import rclpy
    from std_srvs.srv import Trigger

    for attempt in range(attempts):
        answer = _call(node, Trigger, topics.START_SERVICE, Trigger.Request(), timeout_s)
        if answer.success:
            return
        if "valid state" not in answer.message or attempt == attempts - 1:
            raise RuntimeError(f"{topics.START_SERVICE} refused: {answer.message}")
        rclpy.spin_once(node, timeout_sec=0.01)


def first_driven_stamp(bag: Path, received_after_start_ns: int, lookahead: int = 20) -> int:
    """The stamp of the run's first state: the first one policy_node answered running.

    ``received_after_start_ns`` is the first state our probe took after policy_node's start answer.
    policy_node may have taken the state before it running (it was published as the start was
    answered), and on a loaded host the probe may still be working through states that arrived
    before the answer, so the run starts at the first state from the one before it, up to
    ``lookahead`` states on, whose command is not policy_node's exact zero of a stopped controller.
    """
    from hopper_common.bag.read import BagError, read_bag

    contents = read_bag(bag, [topics.STATE, topics.COMMAND])
    order = sorted(_stamp_ns(m.message) for m in contents.by_topic(topics.STATE))
    commands = {_stamp_ns(m.message): (m.message.hip, m.message.knee) for m in contents.by_topic(topics.COMMAND)}
    if received_after_start_ns not in order:
        raise BagError(f"{bag}: no {topics.STATE} with stamp {received_after_start_ns} ns")
    i = order.index(received_after_start_ns)
    for s in order[max(i - 1, 0):i + lookahead + 1]:
        if s in commands and commands[s] != (0.0, 0.0):
            return s
    raise BagError(f"{bag}: policy_node answered no state around the start ({received_after_start_ns} ns) with torque")


def _recorder_matched(log: Path, topic: str) -> bool:
    """Whether recorder_node's log says its last match count on ``topic`` is at least one publisher."""
    try:
        lines = [line for line in log.read_text().splitlines() if f"matched {topic}: " in line]
    except OSError:
        return False
    return bool(lines) and not lines[-1].rstrip().endswith(": 0 publisher(s)")


def driver_hold_angles(node: Any, timeout_s: float = 10.0) -> tuple[float, float]:
    """The running driver_node's ``hold_angles`` parameter (what its posture hold holds)."""
    from rcl_interfaces.srv import GetParameters

    answer = _call(node, GetParameters, "/driver_node/get_parameters", GetParameters.Request(names=["hold_angles"]),
                   timeout_s)
    values = list(answer.values[0].double_array_value) if answer.values else []
    if len(values) != 2:
        raise RuntimeError(f"driver_node has no hold_angles parameter of two angles (got {values})")
    return float(values[0]), float(values[1])


class _Counter:
    def __init__(self) -> None:
        self.count = 0

    def __call__(self, _msg: Any) -> None:
        self.count += 1


def _at_posture(msg: Any, angles: Sequence[float], tolerance_rad: float = 0.05, rest_rad_s: float = 0.5) -> bool:
    return msg is not None and abs(msg.phi_h - angles[0]) <= tolerance_rad and abs(msg.phi_k - angles[1]) <= tolerance_rad \
        and abs(msg.phi_h_dot) <= rest_rad_s and abs(msg.phi_k_dot) <= rest_rad_s


def run_on_robot(node: Any, probe: StateProbe, run: GraphRun, confirm: Callable[[str], bool],
                 start_height: float, hold_angles: Sequence[float]) -> tuple[Path, int]:
    """One run on a driver_node already running (the robot): its bag and the stamp of its first state.

    ``confirm(prompt)`` is the operator's answer (True: the base is at ``start_height``, go), asked
    once the leg rests at the driver's ``hold_angles``; False raises :class:`OperatorStopped`. The
    hold is released in every case, so the leg never stays driven by a run that ended.
    """
    from std_srvs.srv import SetBool

    from hopper_common.graph_processes import GraphProcesses
    from hopper_msgs.msg import TorqueCommand

    if not (math.isfinite(run.beta) and run.beta >= 0.0):
        raise ValueError(f"action noise beta must be a non-negative variance, got {run.beta}")
    graph = GraphProcesses(run.folder / "logs", log=lambda _message: None)
    held = False
    answers = _Counter()
    subscription = node.create_subscription(TorqueCommand, topics.COMMAND, answers, 100)
    try:
        _start_recorder_and_policy(graph, run, autostart=False)
        probe.restart()
        # The robot's driver was there first: its state writer must have matched the recorder's and
        # policy_node's readers, not only be known to us, or a run's first states go unrecorded or
        # unanswered. The recorder logs each match; policy_node answers every state (zero until started).
        graph.wait_for(lambda: node.count_subscribers(topics.STATE) >= len(LISTENERS) and probe.count >= 10
                       and answers.count >= 10 and _recorder_matched(graph.logs / "recorder.log", topics.STATE),
                       "recorder, policy_node and the robot's states", run.start_timeout_s, node)
        answer = _call(node, SetBool, topics.DRIVER_HOLD_SERVICE, SetBool.Request(data=True), run.start_timeout_s)
        if not answer.success and answer.message.startswith("cannot hold a posture while safe"):
            # A fault latched between runs (a fallen robot trips sensor checks): re-arming is the operator's call.
            if not confirm(f"driver_node is in safe mode ({answer.message.split(': ', 1)[-1]}); "
                           "check the robot, then confirm to re-arm the driver"):
                raise OperatorStopped("the operator did not re-arm the driver")
            _trigger(node, topics.DRIVER_REARM_SERVICE, run.start_timeout_s)
            answer = _call(node, SetBool, topics.DRIVER_HOLD_SERVICE, SetBool.Request(data=True), run.start_timeout_s)
        if not answer.success:
            raise RuntimeError(f"driver_node refused to hold the start posture: {answer.message}")
        held = True
        graph.wait_for(lambda: _at_posture(probe.last, hold_angles), "the leg at the start posture "
                       f"(hip {hold_angles[0]:g}, knee {hold_angles[1]:g} rad, at rest)", run.start_timeout_s, node)
        _trigger(node, topics.ARM_SERVICE, run.start_timeout_s)  # armed: still zero torque
        if not confirm(f"the leg is held at the start posture; bring the base to h = {start_height:.3f} m, "
                       "then confirm to release it and run"):
            raise OperatorStopped("the operator stopped the run")
        answer = _call(node, SetBool, topics.DRIVER_HOLD_SERVICE, SetBool.Request(data=False), run.start_timeout_s)
        held = not answer.success
        if held:
            raise RuntimeError(f"driver_node did not release the hold: {answer.message}")
        _start_policy(node, run.start_timeout_s)
        probe.restart()
        duration_s = run.steps * CONTROL_PERIOD_S
        graph.wait_for(lambda: probe.count >= run.steps + 3, f"{duration_s:g} s on the robot",
                       run.start_timeout_s + 20 * duration_s, node)
        first = probe.first_stamp_ns
        assert first is not None
    finally:
        if held:
            try:
                _call(node, SetBool, topics.DRIVER_HOLD_SERVICE, SetBool.Request(data=False), 5.0)
            except RuntimeError:
                pass  # the driver's watchdog zeroes the torque once policy_node is gone
        graph.stop_all(("policy_node", "recorder"))  # the recorder last: it keeps the tail
        node.destroy_subscription(subscription)
    return run.bag, first


def true_states(bag: Path, stamps_ns: np.ndarray) -> np.ndarray:
    """The emulated robot's true states at the episode's stamps (``/hopper/emulator/true_state``)."""
    from hopper_common.bag.read import BagError, read_bag

    contents = read_bag(bag, [topics.EMULATOR_TRUE_STATE])
    by_stamp = {_stamp_ns(m.message): m.message
                for m in contents.by_topic(topics.EMULATOR_TRUE_STATE)}
    missing = [int(s) for s in stamps_ns if int(s) not in by_stamp]
    if missing:
        raise BagError(f"{bag}: no {topics.EMULATOR_TRUE_STATE} for {len(missing)} of the episode's states "
                       f"(first stamp {missing[0]} ns)")
    return np.array([[m.h, m.h_dot, m.phi_h, m.phi_h_dot, m.phi_k, m.phi_k_dot, float(m.contact)]
                     for m in (by_stamp[int(s)] for s in stamps_ns)], dtype=float)


def ros_session(name: str) -> tuple[Any, StateProbe, bool]:
    """rclpy initialised (if it was not) with DDS on this machine, a node and its probe; the bool says
    whether this call initialised rclpy (and so must shut it down)."""
    import os

    import rclpy

    from hopper_common.dds import loopback_only

    loopback_only(os.environ)  # the children inherit it: DDS on this machine only
    owns = not rclpy.ok()
    if owns:
        rclpy.init()
    node = rclpy.create_node(name)
    return node, StateProbe(node), owns
