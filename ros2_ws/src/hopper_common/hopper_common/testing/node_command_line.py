"""A node's command line as a user types it, for every node's tests: each bad ROS argument is one line
on stderr and exit 2, never rcl's traceback; a parameter file keyed for no node of the process warns.

``NodeCommandLine(module, node)`` runs ``python -m module --ros-args …`` on the domain the harness
claimed; :data:`BAD_ROS_ARGUMENTS` are the cases every node must refuse (pytest parameters).
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from hopper_common.dds import loopback_only


def _garbage_file(tmp_path: Path, node: str) -> Path:
    path = tmp_path / "garbage.yaml"
    path.write_bytes(bytes(range(256)) * 4)
    return path


def _yaml_garbage_file(tmp_path: Path, node: str) -> Path:
    path = tmp_path / "broken.yaml"
    path.write_text(f"{node}:\n  ros__parameters: {{a: [1, 2\n")
    return path


# (the arguments, made in a test's tmp_path for its node; words its one line must hold), with ids
BAD_ROS_ARGUMENTS: list[tuple[Callable[[Path, str], list[str]], str]] = [
    (lambda tmp, node: ["--params-file", str(tmp / "missing.yaml")], "missing.yaml: no such file"),
    (lambda tmp, node: ["--params-file", str(_garbage_file(tmp, node))], "garbage.yaml: not a text (UTF-8) file"),
    (lambda tmp, node: ["--params-file", str(_yaml_garbage_file(tmp, node))], "broken.yaml: not YAML"),
    (lambda tmp, node: ["-p", "noequals"], "ROS argument -p 'noequals': expected NAME:=VALUE"),
    (lambda tmp, node: ["--params-file"], "ROS argument --params-file needs a value"),
]
BAD_ROS_ARGUMENT_IDS = ["missing file", "binary file", "broken YAML", "-p without :=", "option without value"]


@dataclass(frozen=True)
class NodeCommandLine:
    module: str  # run as python -m MODULE
    node: str  # the node's name, as its messages name it

    def run(self, *ros_args: str) -> subprocess.CompletedProcess:
        env = loopback_only(dict(os.environ))  # on the id the test harness claimed
        # A node that accepts the arguments runs on: the timeout is that failure.
        return subprocess.run([sys.executable, "-m", self.module, "--ros-args", *ros_args], env=env,
                              capture_output=True, text=True, timeout=90)

    @staticmethod
    def stderr_lines(result: subprocess.CompletedProcess) -> list[str]:
        # PyBullet's C library prints its build time on import (the emulated robot's physics).
        return [line for line in result.stderr.splitlines()
                if line.strip() and not line.startswith("pybullet build time")]

    def refused(self, *ros_args: str) -> list[str]:
        """The stderr lines of a start that must end with exit 2 and no traceback."""
        result = self.run(*ros_args)
        assert result.returncode == 2, result.stderr[-2000:]
        assert "Traceback" not in result.stderr, result.stderr[-2000:]
        return self.stderr_lines(result)

    def assert_bad_argument_refused(self, tmp_path: Path, make_args: Callable[[Path, str], list[str]], words: str) -> None:
        lines = self.refused(*make_args(tmp_path, self.node))
        assert len(lines) == 1 and lines[0].startswith(f"{self.node}: cannot start: ") and words in lines[0], lines

    def assert_misnamed_params_file_warns(self, tmp_path: Path) -> None:
        path = tmp_path / "misnamed.yaml"
        path.write_text(f"not_{self.node}:\n  ros__parameters: {{}}\n")
        # The unknown parameter stops the node right after the warning (the warning is what is tested).
        lines = self.refused("--params-file", str(path), "-p", "no_such_parameter:=1")
        assert lines[0] == (f"{self.node}: warning: --params-file {path}: its node keys (not_{self.node}) match no "
                            f"node of this process (/{self.node}): its parameters are ignored"), lines
