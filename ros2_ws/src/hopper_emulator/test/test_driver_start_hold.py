"""driver_node emulate:=true started alone holds the emulated robot still until a controller answers.

Before, the emulator began stepping with nobody commanding and the leg dropped uncontrolled before
policy_node matched. Driven from the outside: driver_node as a process, this test as the controller.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
hopper_msgs = pytest.importorskip("hopper_msgs.msg")

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_common.state import X0_1  # noqa: E402
from hopper_common.testing import Launcher, Process, ros2_run, wait_until  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.multiprocess]


def vector(msg) -> np.ndarray:
    return np.array([msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot])


def spin_until(node, condition, timeout_s: float, process: Process, what: str) -> None:
    wait_until(condition, timeout_s, lambda t: rclpy.spin_once(node, timeout_sec=t), what, alive={"driver_node": process})


@pytest.mark.parametrize("clock", ["stepped", "threaded"])
def test_the_emulated_robot_waits_in_its_initial_state_for_the_first_command(processes: Launcher, rclpy_context: None,
                                                                              clock: str) -> None:
    node = rclpy.create_node("driver_start_hold_test")
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    truth, states = [], []
    node.create_subscription(hopper_msgs.HopperState, topics.EMULATOR_TRUE_STATE, truth.append, reliable)
    node.create_subscription(hopper_msgs.HopperState, topics.STATE, states.append, reliable)
    driver = processes(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true", "-p", f"emulator_clock:={clock}",
                                "-p", "stamp_source:=steps"), "driver_node")
    try:
        spin_until(node, lambda: len(truth) >= 50, 120.0, driver, "50 true states")  # a loaded host starts it slowly
        held = np.array([vector(m) for m in truth])
        np.testing.assert_array_equal(held, np.tile(X0_1[:6], (len(held), 1)))  # not a millimetre of drop
        publisher = node.create_publisher(hopper_msgs.TorqueCommand, topics.COMMAND, reliable)
        spin_until(node, lambda: node.count_subscribers(topics.COMMAND) >= 1, 20.0, driver, "the command reader")
        count = len(truth)
        # A controller answers the newest states with zero torque: the robot is let go and falls.
        deadline = time.monotonic() + 30.0
        while len(truth) < count + 30 and time.monotonic() < deadline:
            publisher.publish(hopper_msgs.TorqueCommand(header=states[-1].header, hip=0.0, knee=0.0))
            rclpy.spin_once(node, timeout_sec=0.01)
        assert vector(truth[-1])[0] < X0_1[0] - 0.005
        assert "emulated robot released: a controller answered" in driver.output()
    finally:
        driver.stop(timeout=15)
        node.destroy_node()
