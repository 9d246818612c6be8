"""What hopper_controller's tests share beyond the harness (hopper_common.testing, loaded as a
pytest plugin: domain id, markers, ``processes``, ``rclpy_context``): how to run our executables."""

from __future__ import annotations

import sys
from pathlib import Path

from hopper_common import topics
from hopper_common.testing import Launcher, Process, python_module

SRC_MSG_DIR = Path(__file__).resolve().parents[2] / "hopper_msgs" / "msg"


def node_command(module: str, *ros_args: str) -> list[str]:
    """One of our nodes run from this interpreter (works installed and from the source tree)."""
    return python_module(f"hopper_controller.{module}", *(("--ros-args", *ros_args) if ros_args else ()))


def cli_command(module: str, *args: str) -> list[str]:
    """A command-line tool of ours, run from this interpreter."""
    return python_module(f"hopper_controller.{module}", *args)


def lockstep_sim(processes: Launcher) -> Process:
    """sim_node on the lockstep clock: it steps only when the policy's command for a state arrived."""
    return processes([sys.executable, "-m", "hopper_sim.sim_node", "--ros-args", "-p", "clock_mode:=lockstep"],
                     "sim_node")


class StateProbe:
    """A node of the test's own: the stamps (ns) of /hopper/state as they arrive, and the reset client."""

    def __init__(self, name: str) -> None:
        import rclpy
        from rclpy.node import Node

        from hopper_msgs.msg import HopperState
        from hopper_msgs.srv import ResetState

        self._rclpy = rclpy
        self.node = Node(name)
        self.stamps: list[int] = []
        self.node.create_subscription(
            HopperState, topics.STATE, lambda m: self.stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec), 10)
        self.reset = self.node.create_client(ResetState, topics.RESET_SERVICE)

    def spin(self, timeout_s: float) -> None:
        self._rclpy.spin_once(self.node, timeout_sec=timeout_s)
