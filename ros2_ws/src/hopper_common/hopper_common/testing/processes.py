"""Processes under test and waiting on them: the launcher and ``wait_until`` every test shares.

A node under test runs as its own process, the way ``ros2 run`` starts it, with its output in a log
file the test can read; it is stopped with SIGINT (SIGKILL after a timeout), as a user stops it.
``wait_until`` waits for a condition of the graph (``count_subscribers``, a message arrived),
never for a fixed time, and fails at once when a process it depends on has died. Pure Python.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

ROS2_RUN = ("ros2", "run")


def ros2_run(package: str, executable: str, *ros_args: str) -> list[str]:
    """``ros2 run package executable [--ros-args ...]``: the installed executable, as a user runs it."""
    argv = [*ROS2_RUN, package, executable]
    return argv + ["--ros-args", *ros_args] if ros_args else argv


def python_module(module: str, *args: str) -> list[str]:
    """``module`` run from this interpreter (works installed and from the source tree)."""
    return [sys.executable, "-m", module, *args]


def run_node(module: str, *parameters: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``python -m module --ros-args -p P ...`` to its end, output captured. A node that refuses its
    configuration exits; one that accepts it runs on, and the timeout (TimeoutExpired) is that failure."""
    argv = python_module(module, "--ros-args", *(arg for p in parameters for arg in ("-p", p)))
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


class Process:
    """A command under test in its own process, stdout and stderr in ``log``."""

    def __init__(self, argv: Sequence[str], log: Path, env: Mapping[str, str] | None = None) -> None:
        self.argv = list(argv)
        self.log_path = Path(log)
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(self.argv, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=None if env is None else dict(env))

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(errors="replace")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int:
        """Send ``sig`` (SIGKILL after ``timeout`` s) and return the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)  # a paused (SIGSTOPped) process must run to handle ``sig``
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode


class Launcher:
    """The processes one test started, stopped in reverse order of their start by :meth:`stop_all`."""

    def __init__(self, logs: Path, env: Mapping[str, str] | None = None) -> None:
        self.logs = Path(logs)
        self.env = env
        self.started: list[Process] = []

    def __call__(self, argv: Sequence[str], name: str = "node", env: Mapping[str, str] | None = None) -> Process:
        """Start ``argv`` as ``name`` (log ``<name>-<n>.log``), in ``env`` or the launcher's."""
        process = Process(argv, self.logs / f"{name}-{len(self.started)}.log", self.env if env is None else env)
        self.started.append(process)
        return process

    def stop_all(self) -> None:
        for process in reversed(self.started):
            process.stop()


def _dead(alive: Iterable[Process] | Mapping[str, Process]) -> str | None:
    named = alive.items() if isinstance(alive, Mapping) else ((p.argv[-1], p) for p in alive)
    for name, process in named:
        if not process.running():
            return f"{name} exited with {process.proc.returncode}:\n{process.output()[-3000:]}"
    return None


def wait_until(predicate: Callable[[], object], timeout: float, spin: Callable[[float], object] | None = None,
               what: str = "condition", alive: Iterable[Process] | Mapping[str, Process] = ()) -> None:
    """Poll ``predicate`` every 50 ms (spinning with ``spin(0.05)`` when given, e.g. a node's
    ``spin_once``) until it holds; AssertionError after ``timeout`` s or as soon as one of ``alive``
    has exited."""
    deadline = time.monotonic() + timeout
    while not predicate():
        died = _dead(alive)
        if died is not None:
            raise AssertionError(f"while waiting for {what}: {died}")
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        if spin is not None:
            spin(0.05)
        else:
            time.sleep(0.05)
