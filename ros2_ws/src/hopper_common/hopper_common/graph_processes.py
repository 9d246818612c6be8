"""Starting and stopping the stack's nodes as separate processes, as a user would with ``ros2 run``.

One launcher for every tool that runs the stack from outside (``scripts/main_job.py``, the
``real_transfer`` experiment): each node is a child process whose output goes to ``<name>.log`` in
a folder, the caller waits for the graph on a node of its own (``count_subscribers`` and the like,
never a fixed sleep, failing at once when a child died), and every child is stopped with SIGINT
(killed after a timeout) in the order given.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Callable, Sequence

ROS2_RUN = ("ros2", "run")


class GraphProcesses:
    """The child processes of one run, their logs in ``logs``; ``log`` reports what happens."""

    def __init__(self, logs: Path, log: Callable[[str], None] = print) -> None:
        self.logs = Path(logs)
        self.logs.mkdir(parents=True, exist_ok=True)
        self.log = log
        self.processes: dict[str, subprocess.Popen] = {}

    def start(self, name: str, argv: Sequence[str]) -> subprocess.Popen:
        """Start ``argv`` (e.g. ``[*ROS2_RUN, package, executable, "--ros-args", ...]``) as ``name``."""
        logfile = open(self.logs / f"{name}.log", "w")
        self.log(f"starting {name}: {' '.join(argv)}")
        process = subprocess.Popen(list(argv), stdout=logfile, stderr=subprocess.STDOUT, env=os.environ.copy())
        logfile.close()  # the child holds its own copy
        self.processes[name] = process
        return process

    def wait_for(self, condition: Callable[[], bool], what: str, timeout_s: float, node: Any) -> None:
        """Spin ``node`` until ``condition()``; RuntimeError when a child exits first or after ``timeout_s``."""
        import rclpy

        deadline = time.monotonic() + timeout_s
        while not condition():
            for name, process in self.processes.items():
                if process.poll() is not None:
                    raise RuntimeError(f"{name} exited with {process.returncode} while waiting for {what}; "
                                       f"see {self.logs / (name + '.log')}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"timed out after {timeout_s} s waiting for {what} (logs in {self.logs})")
            rclpy.spin_once(node, timeout_sec=0.05)

    def stop(self, name: str, timeout_s: float = 15.0) -> int | None:
        """SIGINT to ``name``, then SIGKILL after ``timeout_s``; its exit code."""
        process = self.processes.get(name)
        if process is None:
            return None
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.log(f"{name} ignored SIGINT for {timeout_s} s; killing it")
                process.kill()
                process.wait()
        self.log(f"{name} exited with {process.returncode}")
        return process.returncode

    def stop_all(self, order: Sequence[str] = ()) -> dict[str, int | None]:
        """Stop the children named in ``order`` first (in that order), then the others."""
        names = [n for n in order if n in self.processes] + [n for n in self.processes if n not in order]
        return {name: self.stop(name) for name in names}
