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
paper's iteration against the robot, :mod:`hopper_learning.robot_learning`). rclpy is imported by
the callers' nodes only; this module needs a node that spins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hopper_common import topics
from hopper_common.state import CONTROL_PERIOD_S

# Recorded per run: the robot's report, the policy's answer and terms, the ground, and (emulator
# only) the true state beside the estimated one.
RECORDED_TOPICS = (topics.STATE, topics.EMULATOR_TRUE_STATE, topics.COMMAND, topics.POLICY_OUTPUT, topics.TERRAIN,
                   topics.JOINT_STATES, topics.DIAGNOSTICS)
# Who listens to /hopper/state: the driver holds its first state until all of them are matched.
LISTENERS = ("recorder", "policy_node", "probe")


class StateProbe:
    """The caller's /hopper/state subscriber: the driver waits for it too, and it counts the run."""

    def __init__(self, node: Any) -> None:
        from hopper_msgs.msg import HopperState

        self.count = 0
        self.node = node
        node.create_subscription(HopperState, topics.STATE, self._on_state, 100)

    def _on_state(self, _msg: Any) -> None:
        self.count += 1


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
        graph.start("recorder", ros2 + ["hopper_controller", "recorder_node", "--ros-args", "-p", f"output:={run.bag}",
                                        "-p", f"topics:=[{','.join(RECORDED_TOPICS)}]"])
        graph.start("policy_node", ros2 + ["hopper_controller", "policy_node", "--ros-args", "-p", f"robot:={run.robot}",
                                           "-p", f"policy_kind:={run.policy_kind}",
                                           "-p", f"policy_file:={run.policy_file}",
                                           "-p", f"beta:={float(run.beta)!r}", "-p", f"seed:={int(run.policy_seed)}"])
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


def true_states(bag: Path, stamps_ns: np.ndarray) -> np.ndarray:
    """The emulated robot's true states at the episode's stamps (``/hopper/emulator/true_state``)."""
    from hopper_common.rosbag2_read import BagError, read_bag

    contents = read_bag(bag, [topics.EMULATOR_TRUE_STATE])
    by_stamp = {m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec: m.message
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
