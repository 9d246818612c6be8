"""One robot per graph, driven from outside: nodes as processes, one DDS domain for two stacks.

- A second live controller (policy_node) or robot (sim_node, driver_node) of the same robot id is
  refused at start-up with one line naming the holder, exit status 2; the holder keeps running.
- A second robot's states on the same topic reach policy_node but are neither answered nor seen by
  its safety rules (no out-of-order faults, no watchdog feed): counted as foreign in /diagnostics.
  The robots' services keep apart (/intruder/reset beside /hopper/reset), and an e-stop from any
  source still latches the controller.
- A SIGKILLed controller cannot renew its claim: its restart runs at once.

Both stacks share the test's own domain (the harness's, disjoint from the ids terminals derive).
"""

from __future__ import annotations

import os
import signal
import sys
from typing import Any, Iterator

import pytest
from conftest import node_command

from hopper_common import topics
from hopper_common.testing import wait_until

pytestmark = [pytest.mark.ros, pytest.mark.multiprocess]
pytest.importorskip("hopper_sim")

START_S = 90.0  # a node's start-up on the shared 2-core machine under load (PyBullet, rclpy imports)
# The nodes' start-up lines, logged once no older claimant answered within the claim's settling time
SETTLED = ("running ", "realtime clock")


class Observer:
    """A node of its own in the test's domain: the claims, the states by source, policy_node's report."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        from hopper_common.robot_claim_ros import CLAIM_READER_QOS
        from hopper_msgs.msg import HopperState, RobotClaim

        self.context = Context()
        rclpy.init(context=self.context, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("one_robot_observer", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.claims: list[Any] = []
        self.states: dict[str, int] = {}
        self.policy: dict[str, str] = {}
        self.node.create_subscription(RobotClaim, topics.CLAIMS, self.claims.append, CLAIM_READER_QOS)
        self.node.create_subscription(HopperState, topics.STATE, self._on_state, 100)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 100)

    def _on_state(self, msg: Any) -> None:
        self.states[msg.robot_id] = self.states.get(msg.robot_id, 0) + 1

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.endswith("policy_node"):
                self.policy = {kv.key: kv.value for kv in status.values}

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def claimed_by(self, pid: int) -> bool:
        return any(c.pid == pid for c in self.claims)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


@pytest.fixture
def observer() -> Iterator[Observer]:
    o = Observer()
    yield o
    o.close()


def sim_node(*params: str) -> list[str]:
    args = [sys.executable, "-m", "hopper_sim.sim_node_entry"]
    return args + (["--ros-args", *[a for p in params for a in ("-p", p)]] if params else [])


def started(process: Any, observer: Observer) -> None:
    """Up and past its claim: its claim is on the graph and it logged that it holds the robot."""
    def up() -> bool:
        return observer.claimed_by(process.pid) and any(line in process.output() for line in SETTLED)

    wait_until(lambda: process.proc.poll() is not None or up(), START_S, observer.spin, f"{process.log_path.name} to claim its robot")
    assert process.proc.poll() is None, process.output()


def refused(process: Any, observer: Observer, holder: Any, role: str) -> None:
    try:
        wait_until(lambda: process.proc.poll() is not None, START_S, observer.spin, f"{process.log_path.name} to exit")
    except AssertionError as error:
        raise AssertionError(f"{error}; its output:\n{process.output()[-3000:]}") from None
    out = process.output()
    assert process.proc.returncode == 2, out
    assert f"robot 'hopper' already has a live {role}" in out and f"pid {holder.pid}" in out, out
    assert holder.proc.poll() is None, holder.output()


def test_a_second_controller_or_robot_of_the_same_robot_is_refused(processes, observer):
    controller = processes(node_command("policy_node"), "policy_node")
    robot = processes(sim_node(), "sim_node")
    started(controller, observer)
    started(robot, observer)
    refused(processes(node_command("policy_node"), "second_policy_node"), observer, controller, "controller")
    refused(processes(sim_node(), "second_sim_node"), observer, robot, "robot")
    driver = [sys.executable, "-m", "hopper_driver.driver_node", "--ros-args", "-p", "emulate:=true"]
    refused(processes(driver, "driver_node"), observer, robot, "robot")


def test_a_foreign_robots_states_do_not_reach_the_controller(processes, observer):
    own = processes(sim_node(), "sim_node")
    foreign = processes(sim_node("robot_id:=intruder", "seed:=1"), "intruder_sim_node")
    controller = processes(node_command("policy_node", "-p", "watchdog_periods:=200.0"), "policy_node")
    for p in (own, foreign, controller):
        started(p, observer)
    wait_until(lambda: int(observer.policy.get("states_foreign", 0)) >= 100
               and int(observer.policy.get("states_answered", 0)) >= 100,
               START_S, observer.spin, "policy_node to report 100 answered and 100 foreign states")
    report = observer.policy
    assert observer.states.get("hopper", 0) > 0 and observer.states.get("intruder", 0) > 0
    # Every state policy_node judged was its own robot's: interleaved with the intruder's, whose
    # clock started at another time, they were out of order and faulted it before.
    assert report["states_rejected"] == "0", report
    assert report["fault_episodes"] == "0" and report["faults"] == "0", report
    assert report["robot_id"] == "hopper" and report["mode"] == "running", report
    # The intruder's services are its own; the default robot's keep their names.
    names = {name for name, _ in observer.node.get_service_names_and_types()}
    assert {"/intruder/reset", "/intruder/set_terrain", topics.RESET_SERVICE, topics.ARM_SERVICE} <= names, names
    # The e-stop is never refused: from a node of no stack at all, it latches the controller.
    from std_msgs.msg import Bool

    estop = observer.node.create_publisher(Bool, topics.ESTOP, 10)
    wait_until(lambda: estop.get_subscription_count() > 0, START_S, observer.spin, "policy_node to match the e-stop")

    def latched() -> bool:
        estop.publish(Bool(data=True))
        return observer.policy.get("mode") == "estop"

    wait_until(latched, START_S, observer.spin, "policy_node to report the e-stop latched")


def test_a_sigkilled_controllers_restart_is_not_blocked(processes, observer):
    first = processes(node_command("policy_node"), "policy_node")
    started(first, observer)
    first.proc.send_signal(signal.SIGKILL)
    first.proc.wait(10)
    # At once, inside the dead claim's lease: a dead process sends no claim to the new reader.
    second = processes(node_command("policy_node"), "restarted_policy_node")
    started(second, observer)
    assert "already has a live" not in second.output()
