"""The operator console driven as an operator drives it: keys typed into a tmux pane, the screen read
back, against a real policy_node fed with states by this process."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import node_command, requires_ros, wait_until

from hopper_common import topics
from hopper_common.state import X0_2

TMUX = shutil.which("tmux")
pytestmark = [requires_ros, pytest.mark.multiprocess, pytest.mark.skipif(TMUX is None, reason="needs tmux to drive the console")]


class Pane:
    """One tmux server of its own (socket named after this process) running the console."""

    def __init__(self, argv: list[str], log: Path) -> None:
        self.socket = f"hopper_console_test_{os.getpid()}"
        env = " ".join(f"{k}={v}" for k, v in os.environ.items() if k.startswith(("ROS_", "FASTRTPS_", "RMW_")))
        command = f"env {env} {' '.join(argv)} 2>{log}; echo console-exited-$?; sleep 60"
        subprocess.run([TMUX, "-L", self.socket, "new-session", "-d", "-x", "140", "-y", "40", command], check=True)

    def screen(self) -> str:
        return subprocess.run([TMUX, "-L", self.socket, "capture-pane", "-p"], capture_output=True, text=True).stdout

    def key(self, key: str) -> None:
        subprocess.run([TMUX, "-L", self.socket, "send-keys", key], check=True)

    def close(self) -> None:
        subprocess.run([TMUX, "-L", self.socket, "kill-server"], capture_output=True)


class StateSource:
    """Plays the robot: a valid state every call of :meth:`tick`, and records the answers."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.node import Node

        from hopper_msgs.msg import HopperState, TorqueCommand

        self.rclpy, self.HopperState = rclpy, HopperState
        self.node = Node(f"console_test_robot_{os.getpid()}")
        self.state_pub = self.node.create_publisher(HopperState, topics.STATE, 10)
        self.commands: list[tuple[int, float, float]] = []  # (stamp of the answered state, hip, knee)
        self.node.create_subscription(TorqueCommand, topics.COMMAND, lambda m: self.commands.append(
            (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.hip, m.knee)), 100)
        self.stamp = 1_000_000_000

    def tick(self, seconds: float = 0.01) -> None:
        self.stamp += 10_000_000
        msg = self.HopperState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(self.stamp, 1_000_000_000)
        msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot = (float(v) for v in X0_2[:6])
        self.state_pub.publish(msg)
        self.rclpy.spin_once(self.node, timeout_sec=seconds)


def test_console_keys_arm_start_estop_and_reset_policy_node(rclpy_context, processes, tmp_path):
    processes(node_command("policy_node", "-p", "watchdog_periods:=200.0", "-p", "autostart:=true"), "policy_node")
    robot = StateSource()
    pane = Pane([sys.executable, "-m", "hopper_controller.operator_node"], tmp_path / "console.err")
    try:
        def shows(*texts: str) -> bool:
            screen = pane.screen()
            return all(t in screen for t in texts)

        wait_until(lambda: shows("ready", "MODE: RUNNING"), 60.0, robot.tick, "the console connected, policy running")
        assert "torque limit 1.3 N m" in pane.screen()
        pane.key("Space")
        wait_until(lambda: shows("MODE: ESTOP", "estop: confirmed by policy_node: estop"), 20.0, robot.tick, "the e-stop on screen")
        latched_at = robot.stamp  # every state after this one was answered in e-stop
        wait_until(lambda: sum(s > latched_at for s, _, _ in robot.commands) >= 5, 10.0, robot.tick, "answers after it")
        assert all((hip, knee) == (0.0, 0.0) for s, hip, knee in robot.commands if s > latched_at)
        assert any((hip, knee) != (0.0, 0.0) for s, hip, knee in robot.commands if s <= latched_at)  # it was pushing
        pane.key("s")
        wait_until(lambda: shows("start: REFUSED: cannot start from estop"), 20.0, robot.tick, "the refusal on screen")
        for key, mode in (("r", "IDLE"), ("a", "ARMED"), ("s", "RUNNING")):
            pane.key(key)
            wait_until(lambda m=mode: shows(f"MODE: {m}"), 20.0, robot.tick, f"mode {mode} on screen")
        assert "faults 0" in pane.screen()
        pane.key("q")
        wait_until(lambda: shows("console-exited-0"), 20.0, robot.tick, "the console to quit with status 0")
    finally:
        pane.close()
        robot.node.destroy_node()
    assert "Traceback" not in (tmp_path / "console.err").read_text()


def test_console_without_a_terminal_says_so_and_exits_2():
    result = subprocess.run([sys.executable, "-m", "hopper_controller.operator_node"], stdin=subprocess.DEVNULL,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "needs a terminal" in result.stderr and "ros2 service call /hopper/estop/trigger" in result.stderr
    assert "Traceback" not in result.stderr


def test_packaged_yaml_equals_the_declared_defaults():
    import yaml

    from hopper_common.node_parameters import declared_defaults
    from hopper_controller.operator_node import NODE_NAME, OperatorSettings

    config = Path(__file__).resolve().parents[1] / "config" / "operator.yaml"
    assert yaml.safe_load(config.read_text())[NODE_NAME]["ros__parameters"] == declared_defaults(OperatorSettings)
