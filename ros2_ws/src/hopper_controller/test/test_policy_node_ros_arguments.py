"""policy_node's command line as a user types it: every bad ROS argument is one line on stderr and exit 2,
never rcl's traceback; a parameter file keyed for no node of the process warns."""

from __future__ import annotations

from pathlib import Path

import pytest

from hopper_common.testing.node_command_line import BAD_ROS_ARGUMENT_IDS, BAD_ROS_ARGUMENTS, NodeCommandLine

pytest.importorskip("rclpy")

COMMAND_LINE = NodeCommandLine("hopper_controller.policy_node", "policy_node")


@pytest.mark.parametrize(("make_args", "words"), BAD_ROS_ARGUMENTS, ids=BAD_ROS_ARGUMENT_IDS)
def test_a_bad_ros_argument_is_one_line_and_exit_2(tmp_path: Path, make_args, words: str) -> None:
    COMMAND_LINE.assert_bad_argument_refused(tmp_path, make_args, words)


def test_a_params_file_for_another_node_name_warns(tmp_path: Path) -> None:
    COMMAND_LINE.assert_misnamed_params_file_warns(tmp_path)
