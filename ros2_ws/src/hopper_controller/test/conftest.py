"""What hopper_controller's tests share beyond the harness (hopper_common.testing, loaded as a
pytest plugin: domain id, markers, ``processes``, ``rclpy_context``): how to run our executables."""

from __future__ import annotations

from pathlib import Path

from hopper_common.testing import python_module

SRC_MSG_DIR = Path(__file__).resolve().parents[2] / "hopper_msgs" / "msg"


def node_command(module: str, *ros_args: str) -> list[str]:
    """One of our nodes run from this interpreter (works installed and from the source tree)."""
    return python_module(f"hopper_controller.{module}", *(("--ros-args", *ros_args) if ros_args else ()))


def cli_command(module: str, *args: str) -> list[str]:
    """A command-line tool of ours, run from this interpreter."""
    return python_module(f"hopper_controller.{module}", *args)
