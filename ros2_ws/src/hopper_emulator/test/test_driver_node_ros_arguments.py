"""driver_node's command line as a user types it: every bad ROS argument is one line on stderr and exit 2,
never rcl's traceback; a parameter file keyed for no node of the process warns."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from hopper_common.dds import loopback_only

pytest.importorskip("rclpy")

MODULE, NODE = "hopper_driver.driver_node", "driver_node"


def run(*ros_args: str) -> subprocess.CompletedProcess:
    env = loopback_only(dict(os.environ))  # the id the test harness claimed
    # A node that accepts the arguments runs on: the timeout is that failure.
    return subprocess.run([sys.executable, "-m", MODULE, "--ros-args", *ros_args], env=env,
                          capture_output=True, text=True, timeout=90)


def stderr_lines(result: subprocess.CompletedProcess) -> list[str]:
    # PyBullet's C library prints its build time on import (the emulated robot's physics).
    return [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("pybullet build time")]


def garbage_file(tmp_path: Path) -> Path:
    path = tmp_path / "garbage.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    return path


def yaml_garbage_file(tmp_path: Path) -> Path:
    path = tmp_path / "broken.yaml"
    path.write_text(f"{NODE}:\n  ros__parameters: {{a: [1, 2\n")
    return path


@pytest.mark.parametrize(("make_args", "words"), [
    (lambda tmp: ["--params-file", str(tmp / "missing.yaml")], "missing.yaml: no such file"),
    (lambda tmp: ["--params-file", str(garbage_file(tmp))], "garbage.yaml: not a text (UTF-8) file"),
    (lambda tmp: ["--params-file", str(yaml_garbage_file(tmp))], "broken.yaml: not YAML"),
    (lambda tmp: ["-p", "noequals"], "ROS argument -p 'noequals': expected NAME:=VALUE"),
    (lambda tmp: ["--params-file"], "ROS argument --params-file needs a value"),
], ids=["missing file", "binary file", "broken YAML", "-p without :=", "option without value"])
def test_a_bad_ros_argument_is_one_line_and_exit_2(tmp_path: Path, make_args, words: str) -> None:
    result = run(*make_args(tmp_path))
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    lines = stderr_lines(result)
    assert len(lines) == 1 and lines[0].startswith(f"{NODE}: cannot start: ") and words in lines[0], lines


def test_a_params_file_for_another_node_name_warns(tmp_path: Path) -> None:
    path = tmp_path / "misnamed.yaml"
    path.write_text("not_driver_node:\n  ros__parameters: {}\n")
    # The unknown parameter stops the node right after the warning (the warning is what is tested).
    result = run("--params-file", str(path), "-p", "no_such_parameter:=1")
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    lines = stderr_lines(result)
    assert lines[0] == (f"{NODE}: warning: --params-file {path}: its node keys (not_driver_node) match no node of this "
                        f"process (/{NODE}): its parameters are ignored"), lines


def test_a_hold_posture_outside_the_joint_limits_is_refused_at_start_up() -> None:
    result = run("-p", "emulate:=true", "-p", "hold_angles:=[9.0, 9.0]")
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    lines = stderr_lines(result)
    assert lines == ["driver_node: driver_node parameter hold_angles: hip 9 rad is outside the hip limits [-0.8, 2.6] "
                     "(hip_limits/knee_limits)"], lines
