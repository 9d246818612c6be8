"""`ros2 param set` on a running policy_node, as an operator types it: beta, torque_limit and the
watchdog change the next commands; anything else, or a value start-up would refuse, is refused with
the reason. A peer in this process plays the robot and keeps states flowing meanwhile."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import node_command
from test_policy_node import RobotPeer, values

from hopper_common import topics
from hopper_common.policy.file import save_policy
from hopper_common.policy.networks import FeedbackNetPolicy
from hopper_common.robot import SIM
from hopper_common.state import X0_1, X0_2

ROS2 = shutil.which("ros2")
pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.skipif(ROS2 is None, reason="no ros2 on PATH: source scripts/env.sh")]


@pytest.fixture
def robot(rclpy_context):
    p = RobotPeer()
    yield p
    p.close()


def zero_policy(tmp_path: Path) -> Path:
    """A feedback network that answers every state with u = 0: the commands are the noise alone."""
    sizes = [7, 10, 10, 10, 23]
    policy = FeedbackNetPolicy([np.zeros((sizes[i + 1], sizes[i])) for i in range(4)],
                               [np.zeros(sizes[i + 1]) for i in range(4)], X0_1, np.ones(7))
    return save_policy(tmp_path / "zero.policy.safetensors", policy)


def ros2(peer: RobotPeer, *args: str) -> subprocess.CompletedProcess:
    """Run the CLI while the peer keeps the robot running (a state every round trip)."""
    proc = subprocess.Popen([ROS2, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    while proc.poll() is None:
        peer.send(X0_2)
    stdout, stderr = proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def commands(peer: RobotPeer, n: int) -> np.ndarray:
    return np.array([peer.send(X0_2)[0] for _ in range(n)])


def test_beta_set_while_running_changes_the_noise_of_the_next_commands(robot, processes, tmp_path: Path):
    processes(node_command("policy_node", "-p", f"policy_file:={zero_policy(tmp_path)}", "-p", "watchdog_periods:=200.0"))
    robot.wait_for_controller()
    assert np.all(commands(robot, 20) == 0.0)  # beta 0: no noise

    changed = ros2(robot, "param", "set", "/policy_node", "beta", "0.05")
    assert (changed.returncode, changed.stdout) == (0, "Set parameter successful\n"), changed.stderr
    noisy = commands(robot, 400)
    assert np.var(noisy) == pytest.approx(0.05, rel=0.25)  # Sigma = beta I; 800 samples: +-5 % (1 sigma)
    assert values(robot.last_status(lambda s: values(s)["beta"] == "0.05"))["mode"] == "running"

    refused = ros2(robot, "param", "set", "/policy_node", "beta", "-1.0")
    assert refused.returncode == 1
    assert refused.stderr == "Setting parameter failed: parameter beta is -1.0, expected float: in [0, 100]\n"
    assert ros2(robot, "param", "get", "/policy_node", "beta").stdout == "Double value is: 0.05\n"
    assert np.var(commands(robot, 400)) == pytest.approx(0.05, rel=0.25)  # unchanged by the refusal
    # As at start-up (beta:=1), an integer is a fine float.
    assert ros2(robot, "param", "set", "/policy_node", "beta", "1").returncode == 0
    assert ros2(robot, "param", "get", "/policy_node", "beta").stdout == "Double value is: 1.0\n"
    read_only = ros2(robot, "param", "set", "/policy_node", "robot", "real")
    assert read_only.returncode == 1 and "read-only parameter: robot" in read_only.stderr


def test_torque_limit_only_lowered_while_running_and_the_watchdog(robot, processes, tmp_path: Path):
    processes(node_command("policy_node", "-p", f"policy_file:={zero_policy(tmp_path)}", "-p", "beta:=1.0",
                           "-p", "watchdog_periods:=200.0"))
    robot.wait_for_controller()
    # 0 means the robot's maximum: the parameter says 0.0, the diagnostics the clamp in force.
    assert ros2(robot, "param", "get", "/policy_node", "torque_limit").stdout == "Double value is: 0.0\n"
    assert float(values(robot.last_status())["torque_limit"]) == SIM.max_torque
    described = ros2(robot, "param", "describe", "/policy_node", "torque_limit").stdout
    assert "0: the robot's max_torque" in described and "only lowered while running" in described
    assert np.max(np.abs(commands(robot, 100))) == SIM.max_torque  # noise of variance 1 saturates often

    assert ros2(robot, "param", "set", "/policy_node", "torque_limit", "0.5").returncode == 0
    assert np.max(np.abs(commands(robot, 100))) == 0.5
    assert values(robot.last_status(lambda s: values(s)["torque_limit"] == "0.5"))["mode"] == "running"
    raised = ros2(robot, "param", "set", "/policy_node", "torque_limit", "0")
    assert raised.returncode == 1 and "it can only be lowered while running" in raised.stderr, raised.stderr
    assert np.max(np.abs(commands(robot, 100))) == 0.5
    too_high = ros2(robot, "param", "set", "/policy_node", "torque_limit", "2.0")
    assert too_high.returncode == 1 and "torque_limit 2.0 must be in (0, 1.3]" in too_high.stderr, too_high.stderr

    assert robot.call(topics.DISARM_SERVICE).success  # stopped: raising is the operator's decision
    assert ros2(robot, "param", "set", "/policy_node", "torque_limit", "0").returncode == 0
    assert robot.call(topics.ARM_SERVICE).success and robot.call(topics.START_SERVICE).success
    assert np.max(np.abs(commands(robot, 100))) == SIM.max_torque

    refused = ros2(robot, "param", "set", "/policy_node", "watchdog_periods", "500.0")
    assert "parameter watchdog_periods is 500.0, expected float: in [1, 200]" in refused.stderr
    assert ros2(robot, "param", "set", "/policy_node", "watchdog_periods", "20.0").returncode == 0
    robot.send(X0_2)
    # No state for longer than 20 periods: the new watchdog fires (and names its limit).
    status = robot.last_status(lambda s: "watchdog" in s.message and "limit 20)" in s.message, timeout=10.0)
    assert values(status)["mode"] == "fault"
