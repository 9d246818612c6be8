"""Shared set-up of the DDS tests: an isolated domain, a peer node, the node under test as a process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import pytest

# One DDS domain per test process, on this machine only: set before rclpy is initialised.
from hopper_common.dds import loopback_only  # noqa: E402

loopback_only(os.environ, domain_id=100 + os.getpid() % 100)
os.environ.setdefault("OMP_NUM_THREADS", "1")

SRC_MSG_DIR = Path(__file__).resolve().parents[2] / "hopper_msgs" / "msg"


def ros_available() -> bool:
    try:
        import rclpy  # noqa: F401

        from hopper_msgs.msg import HopperState  # noqa: F401
    except ImportError:
        return False
    return True


requires_ros = pytest.mark.skipif(not ros_available(), reason="needs the built workspace (source scripts/env.sh)")


@pytest.fixture(scope="session")
def rclpy_context() -> Iterator[None]:
    import rclpy

    rclpy.init()
    yield
    rclpy.shutdown()


def node_command(module: str, *ros_args: str) -> list[str]:
    """Run one of our executables from this interpreter (works installed and from the source tree)."""
    args = [sys.executable, "-m", f"hopper_controller.{module}"]
    if ros_args:
        args += ["--ros-args", *ros_args]
    return args


def cli_command(module: str, *args: str) -> list[str]:
    """A command-line tool of ours, run from this interpreter."""
    return [sys.executable, "-m", f"hopper_controller.{module}", *args]


class Process:
    """A node under test in its own process; stopped with SIGINT (then SIGKILL) at the end."""

    def __init__(self, argv: Sequence[str], log: Path, env: Mapping[str, str] | None = None) -> None:
        self.log_path = log
        self._log = log.open("wb")
        self.proc = subprocess.Popen(list(argv), stdout=self._log, stderr=subprocess.STDOUT,
                                     env=None if env is None else dict(env))

    @property
    def pid(self) -> int:
        return self.proc.pid

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Any]:
    started: list[Process] = []

    def start(argv: Sequence[str], name: str = "node", env: Mapping[str, str] | None = None) -> Process:
        p = Process(argv, tmp_path / f"{name}-{len(started)}.log", env)
        started.append(p)
        return p

    yield start
    for p in started:
        p.stop()


def wait_until(predicate: Any, timeout: float, spin: Any = None, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        if spin is not None:
            spin(0.05)
        else:
            time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
