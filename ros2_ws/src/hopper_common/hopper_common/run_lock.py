"""An output folder claimed by the one live run writing into it (pure Python, no rclpy).

:class:`RunLock` holds an exclusive ``fcntl.flock`` on ``<folder>/.run.lock`` for the life of the
run. The kernel drops the lock when the process ends however it ends, so a killed run leaves no
stale claim: the next run (a resumed ``pipeline --out``, a ``report --reuse``) takes the folder.
A second run while the first is live gets :class:`RunLockError`, one line naming the folder and
the holder (its pid, start time and command line, which the holder writes into the lock file).
The holder removes the file when it releases the lock.
"""

from __future__ import annotations

import datetime as _dt
import fcntl
import os
import sys
from pathlib import Path
from typing import Any, Sequence

LOCK_NAME = ".run.lock"


class RunLockError(RuntimeError):
    """The folder is claimed by another live run; the message is one line naming it."""


class RunLock:
    """``with RunLock(folder, "train_policies"):`` -- raises :class:`RunLockError` if the folder is taken.

    The folder is created if needed (an ``OSError`` from that is the caller's to report).
    """

    def __init__(self, folder: str | os.PathLike[str], program: str) -> None:
        self.folder = Path(folder)
        self.program = program
        self.path = self.folder / LOCK_NAME
        self._fd: int | None = None

    def acquire(self) -> "RunLock":
        self.folder.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                raise RunLockError(f"{self.folder} is in use by another live {holder}; wait for it to end "
                                   "or choose another folder") from None
            # The holder before us may have removed the file between our open and our lock.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, _holder_record(self.program).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass  # a read-only or vanished folder: the lock itself goes with the descriptor
        os.close(self._fd)
        self._fd = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> "RunLock":
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


def live_holder(folder: str | os.PathLike[str]) -> str | None:
    """Who holds ``folder`` now (its record), or None when no live run does."""
    try:
        fd = os.open(Path(folder) / LOCK_NAME, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _read_holder(fd)
    finally:
        os.close(fd)  # also drops a shared lock just taken
    return None


def _holder_record(program: str) -> str:
    started = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    command = " ".join([program, *sys.argv[1:]])
    return f"run (pid {os.getpid()}, started {started}: {command})\n"


def _read_holder(fd: int) -> str:
    try:
        text = os.pread(fd, 4096, 0).decode(errors="replace").strip()
    except OSError:
        text = ""
    # Empty: the holder took the lock this instant and is still writing its record.
    return " ".join(text.split()) if text else "run (it is just starting)"


__all__: Sequence[str] = ("LOCK_NAME", "RunLock", "RunLockError", "live_holder")
