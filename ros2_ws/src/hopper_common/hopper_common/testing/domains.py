"""ROS_DOMAIN_IDs for tests: one allocator, a range of its own, held by a lock file per id.

Two ranges share this machine. A user's terminal derives its id from the checkout path
(``scripts/env.sh``: 10-99), so every terminal of one checkout meets the same graph. Tests, CI
and every process they start take theirs from :data:`TEST_DOMAIN_IDS` (100-232; Fast DDS's port
formula allows 0-232), so a test never joins a user's graph nor a user's terminal a test's.

An id is claimed by taking an exclusive ``flock`` on ``<lock dir>/<id>.lock``: two test processes
started at the same moment cannot both hold it, and the kernel releases it when the holder exits,
however it exits (a SIGKILLed run leaves no stale claim). Pure Python, no rclpy.
"""

from __future__ import annotations

import fcntl
import os
import sys
import tempfile
from pathlib import Path
from typing import IO, MutableMapping, Sequence

from hopper_common.dds import loopback_only

USER_DOMAIN_IDS = range(10, 100)
TEST_DOMAIN_IDS = range(100, 233)
LOCK_DIR_VARIABLE = "HOPPER_DOMAIN_LOCK_DIR"
# Every user of the machine claims ids in the same folder: world-writable, sticky as /tmp is.
DEFAULT_LOCK_DIR = Path(tempfile.gettempdir()) / "hopper-ros-domain-ids"


class NoDomainIdFree(RuntimeError):
    """Every id of the range is held by a live process."""


class DomainClaim:
    """An id held for as long as this object's lock file stays open (the process's life by default)."""

    def __init__(self, domain_id: int, handle: IO[bytes]) -> None:
        self.domain_id = domain_id
        self._handle = handle

    def fileno(self) -> int:
        return self._handle.fileno()

    def release(self) -> None:
        if not self._handle.closed:
            self._handle.close()  # closing the last descriptor drops the flock

    def __enter__(self) -> "DomainClaim":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def lock_dir() -> Path:
    folder = Path(os.environ.get(LOCK_DIR_VARIABLE, DEFAULT_LOCK_DIR))
    if not folder.is_dir():
        folder.mkdir(parents=True, exist_ok=True)
        try:
            folder.chmod(0o1777)
        except PermissionError:  # another user made it first
            pass
    return folder


def _try_lock(path: Path) -> IO[bytes] | None:
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    handle = os.fdopen(fd, "r+b")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # held by a live process (or, for another user's file, not ours to take)
        handle.close()
        return None
    handle.truncate(0)
    handle.write(f"{os.getpid()}\n".encode())
    handle.flush()
    return handle


def claim_domain_id(ids: range = TEST_DOMAIN_IDS) -> DomainClaim:
    """The first free id of ``ids``, searched from a place that depends on the process id so that
    processes started together try different ids first; :class:`NoDomainIdFree` when none is."""
    folder = lock_dir()
    start = os.getpid() % len(ids)
    for k in range(len(ids)):
        domain_id = ids[(start + k) % len(ids)]
        try:
            handle = _try_lock(folder / f"{domain_id}.lock")
        except PermissionError:
            continue
        if handle is not None:
            return DomainClaim(domain_id, handle)
    raise NoDomainIdFree(f"all ROS domain ids {ids.start}-{ids.stop - 1} are held by running tests "
                         f"(lock files in {folder})")


def isolate(env: MutableMapping[str, str], claim: DomainClaim) -> MutableMapping[str, str]:
    """``env`` loopback-only (:func:`hopper_common.dds.loopback_only`) on the claimed id."""
    return loopback_only(env, domain_id=claim.domain_id)


def exec_with_domain(argv: Sequence[str]) -> None:
    """Replace this process by ``argv`` on a freshly claimed id. The lock's descriptor is inherited
    across the exec, so the claim lasts until the command and every child that kept it have exited."""
    claim = claim_domain_id()
    os.set_inheritable(claim.fileno(), True)
    env = isolate(dict(os.environ), claim)
    os.execvpe(argv[0], list(argv), env)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["--"]:
        args = args[1:]
    if not args:
        print("usage: python -m hopper_common.testing [--] COMMAND [ARG...]\n"
              f"runs COMMAND loopback-only with ROS_DOMAIN_ID claimed from {TEST_DOMAIN_IDS.start}-"
              f"{TEST_DOMAIN_IDS.stop - 1} (terminals derive theirs from {USER_DOMAIN_IDS.start}-"
              f"{USER_DOMAIN_IDS.stop - 1})", file=sys.stderr)
        return 2
    exec_with_domain(args)
    return 0  # not reached
