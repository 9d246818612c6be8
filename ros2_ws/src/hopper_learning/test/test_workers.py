"""Worker pools: results in task order, and no worker outlives a run that was killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hopper_learning.workers import map_ordered

# A run that starts a pool of two workers busy for a minute, prints their pids and waits.
_RUN = textwrap.dedent("""
    import multiprocessing, os, sys, time
    from hopper_learning.workers import pool_executor, process_pool

    def pid_then_sleep(_):
        print(os.getpid(), flush=True)
        time.sleep(60)

    if __name__ == "__main__":
        kind = sys.argv[1]
        pool = process_pool(2) if kind == "forkserver" else pool_executor(2, multiprocessing.get_context("spawn"))
        futures = [pool.submit(pid_then_sleep, i) for i in range(2)]
        time.sleep(120)
""")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (exited, not yet reaped by its parent) counts as gone
    stat = Path(f"/proc/{pid}/stat")
    return not (stat.exists() and stat.read_text().split(") ")[-1].startswith("Z"))


def test_results_come_back_in_task_order_whatever_the_workers() -> None:
    items = list(range(7))
    assert map_ordered(abs, [-i for i in items], workers=2) == items
    assert map_ordered(abs, [-i for i in items], workers=1) == items


@pytest.mark.parametrize("kind", ["forkserver", "spawn"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_workers_end_when_their_run_is_killed(tmp_path: Path, kind: str, sig: signal.Signals) -> None:
    script = tmp_path / "run.py"
    script.write_text(_RUN)
    run = subprocess.Popen([sys.executable, str(script), kind], stdout=subprocess.PIPE, text=True, cwd=tmp_path)
    try:
        pids = [int(run.stdout.readline()) for _ in range(2)]  # both workers are busy with a task
        assert all(_alive(p) for p in pids)
        run.send_signal(sig)
        run.wait(timeout=30)
        deadline = time.monotonic() + 30.0  # the watch polls every second; generous for a loaded machine
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [p for p in pids if _alive(p)], f"workers {pids} outlived their run ({kind}, {sig.name})"
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
