"""``rclpy.init`` for a node's ``main``: a bad ROS argument is one line on stderr and exit 2.

:func:`init_or_exit` checks the command line with :mod:`hopper_common.ros_arguments` first (so rcl
never answers with a traceback), prints its warnings, and turns whatever rcl still refuses into the
same one line.
"""

from __future__ import annotations

import sys
from typing import Any, Sequence

import rclpy
from rclpy._rclpy_pybind11 import RCLError, UnknownROSArgsError  # rclpy has no public name for them (rclpy 7)
from rclpy.exceptions import InvalidNamespaceException, InvalidNodeNameException

from .node_parameters_ros import EXIT_CONFIG_ERROR
from .ros_arguments import RosArgumentError, check_ros_arguments


def exit_on_bad_ros_arguments(args: Sequence[str] | None, node_names: Sequence[str], warn: bool = True) -> None:
    """The check alone (a node's entry point runs it before its heavy imports, with ``warn=False``)."""
    argv = list(sys.argv if args is None else args)
    program = node_names[0] if node_names else "node"
    try:
        warnings = check_ros_arguments(argv, node_names)
    except RosArgumentError as error:
        _exit(program, error)
    for warning in warnings if warn else []:
        print(f"{program}: warning: {warning}", file=sys.stderr, flush=True)


def init_or_exit(args: Sequence[str] | None, node_names: Sequence[str], **init_options: Any) -> None:
    """``rclpy.init(args=args, **init_options)`` for a process whose nodes are ``node_names``."""
    argv = list(sys.argv if args is None else args)
    program = node_names[0] if node_names else "node"
    exit_on_bad_ros_arguments(argv, node_names)
    try:
        rclpy.init(args=argv, **init_options)
    except (RCLError, UnknownROSArgsError, InvalidNamespaceException, InvalidNodeNameException) as error:
        _exit(program, error)


def _exit(program: str, error: Exception) -> None:
    # rcl's messages carry a ", at ./src/...c:NNN" trail: the first line is the part that names the problem.
    text = " ".join(str(error).split(", at ")[0].split())
    print(f"{program}: cannot start: {text}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_CONFIG_ERROR)


__all__: Sequence[str] = ("exit_on_bad_ros_arguments", "init_or_exit")
