"""Worker processes for the many independent rollouts, trainings and evaluations of a run.

One rule for every stage: tasks are plain data, results come back in the order of the tasks, so
a run's numbers do not depend on how many processes computed them.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
import time
from concurrent.futures import Executor, Future, ProcessPoolExecutor, as_completed
from typing import Any, Callable, Mapping, Sequence

PARENT_POLL_S = 1.0


def exit_with_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """Pool initializer: end this worker within ``poll_s`` once ``parent_pid`` is gone.

    A run stopped by SIGTERM or SIGKILL (``kill``, a CI timeout) never shuts its pool down, and its
    workers (children of the forkserver, or of the run itself under spawn) went on computing: two
    orphans of a stopped ``experiment dynamics_samples`` took a third of both cores for 13 minutes.
    """

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:  # the pid now belongs to another user's process: ours is gone
                os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def pool_executor(workers: int, context: Any) -> ProcessPoolExecutor:
    """A ProcessPoolExecutor whose workers end with this process (:func:`exit_with_parent`)."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=exit_with_parent,
                               initargs=(os.getpid(),))


def process_pool(workers: int, preload: Sequence[str] = ("numpy",)) -> ProcessPoolExecutor:
    """``workers`` processes started by a forkserver that has imported ``preload``.

    forkserver, not fork: the parent may hold torch threads or a PyBullet client, neither of which
    survives a fork.
    """
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(preload))
    return pool_executor(workers, context)


def map_ordered(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    executor: Executor | None = None,
    workers: int = 1,
    preload: Sequence[str] = ("numpy",),
    progress: bool = False,
    desc: str = "",
    started: Mapping[int, Future] | None = None,
) -> list[Any]:
    """``fn`` over ``items``, results in the order of ``items``.

    Runs in ``executor`` when given; else in a pool of ``workers`` processes (closed afterwards)
    when there is more than one worker and item; else in this process. ``started`` maps indices of
    ``items`` to futures of ``fn(item)`` submitted earlier (work begun while the cores were idle):
    their results are used, and those items are not run again.
    """
    from tqdm import tqdm

    started = dict(started or {})
    results: list[Any] = [None] * len(items)
    with tqdm(total=len(items), desc=desc, disable=not progress, file=sys.stderr, mininterval=0.5) as bar:
        if executor is None and (workers <= 1 or len(items) <= 1):
            for i, item in enumerate(items):
                results[i] = started[i].result() if i in started else fn(item)
                bar.update()
            return results
        pool = executor if executor is not None else process_pool(workers, preload)
        try:
            futures = {future: i for i, future in started.items()}
            futures.update({pool.submit(fn, item): i for i, item in enumerate(items) if i not in started})
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update()
        finally:
            if executor is None:
                pool.shutdown(wait=True, cancel_futures=True)
    return results
