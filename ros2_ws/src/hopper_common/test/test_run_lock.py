"""An output folder claimed by one live run: a second one is refused naming it; a killed one leaves no claim."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hopper_common.run_lock import LOCK_NAME, RunLock, RunLockError, live_holder

HOLD = """
import sys, time
from hopper_common.run_lock import RunLock
lock = RunLock(sys.argv[1], "holder").acquire()
print("held", flush=True)
time.sleep(600)
"""


@pytest.fixture
def holder(tmp_path: Path):
    """Another process holding ``tmp_path / 'run'``; yields (folder, process)."""
    folder = tmp_path / "run"
    process = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), "--out", str(folder)], stdout=subprocess.PIPE,
                               text=True, env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    try:
        assert process.stdout.readline().strip() == "held"
        yield folder, process
    finally:
        process.kill()
        process.wait()


def test_a_second_run_is_refused_naming_the_first(holder) -> None:
    folder, process = holder
    with pytest.raises(RunLockError) as error:
        RunLock(folder, "second").acquire()
    message = str(error.value)
    assert message.startswith(f"{folder} is in use by another live run (pid {process.pid}, started ")
    assert f": holder {folder} --out {folder})" in message and "\n" not in message
    assert live_holder(folder) is not None and live_holder(folder).startswith(f"run (pid {process.pid}")


def test_a_killed_run_leaves_no_claim(holder) -> None:
    folder, process = holder
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert (folder / LOCK_NAME).exists()  # the record stays behind, the lock does not
    assert live_holder(folder) is None
    with RunLock(folder, "resumed") as lock:
        assert lock.held and f"pid {os.getpid()}" in (folder / LOCK_NAME).read_text()
    assert not (folder / LOCK_NAME).exists()


def test_the_folder_is_created_and_an_unwritable_one_is_an_os_error(tmp_path: Path) -> None:
    with RunLock(tmp_path / "a" / "b", "x"):
        assert (tmp_path / "a" / "b" / LOCK_NAME).is_file()
    with pytest.raises(OSError):
        RunLock("/proc/nope", "x").acquire()
