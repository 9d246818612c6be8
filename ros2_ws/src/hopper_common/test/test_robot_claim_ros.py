"""RobotClaimGuard.spin, the spin loop of every robot-side node: it ends when an older claimant of the
robot appears (two graphs joined one domain) with the line the node prints, or at a recorded stop signal."""

from __future__ import annotations

import time

import pytest

pytestmark = [pytest.mark.ros]
rclpy = pytest.importorskip("rclpy")
pytest.importorskip("hopper_msgs.msg")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_common.robot_claim import ROBOT  # noqa: E402
from hopper_common.robot_claim_ros import CLAIM_QOS, RobotClaimGuard, say_stopping  # noqa: E402
from hopper_msgs.msg import RobotClaim  # noqa: E402


@pytest.fixture(scope="module")
def ros() -> None:
    """rclpy's default context for this module only (spin asks rclpy.ok() of it); other modules init their own."""
    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.fixture
def executor(ros: None):
    executor = SingleThreadedExecutor()
    yield executor
    for node in executor.get_nodes():
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()


def test_a_recorded_stop_signal_ends_the_spin_without_a_refusal(executor) -> None:
    node = rclpy.create_node("claim_spin_stop")
    executor.add_node(node)
    guard = RobotClaimGuard(node, "claim_spin_stop_robot", ROBOT)
    stop: list[int] = []
    node.create_timer(0.3, lambda: stop.append(2))  # what the nodes' own SIGINT handlers do
    started = time.monotonic()
    assert guard.spin(executor, stop) is None
    assert stop and time.monotonic() - started < 10.0


def test_an_older_claimant_that_appears_later_ends_the_spin_with_its_refusal(executor, capsys) -> None:
    node = rclpy.create_node("claim_spin_newer")
    executor.add_node(node)
    guard = RobotClaimGuard(node, "claim_spin_robot", ROBOT)
    other_graph = node.create_publisher(RobotClaim, topics.CLAIMS, CLAIM_QOS)

    def older_claim_arrives() -> None:  # a second graph joined: its robot node started long before
        other_graph.publish(RobotClaim(robot_id="claim_spin_robot", role=ROBOT, node="/hopper_sim", pid=4321,
                                       host="other_host", start_ns=guard.claim.start_ns - 10**9, uuid="other"))

    stop: list[int] = []
    node.create_timer(30.0, lambda: stop.append(0))  # the bound of a spin that would never end
    node.create_timer(0.3, older_claim_arrives)
    why = guard.spin(executor, stop)
    assert why is not None and not stop, why
    assert "robot 'claim_spin_robot' already has a live robot" in why and "pid 4321 on other_host" in why, why
    say_stopping("hopper_sim", why)
    assert capsys.readouterr().err == f"hopper_sim: stopping: {why}\n"
