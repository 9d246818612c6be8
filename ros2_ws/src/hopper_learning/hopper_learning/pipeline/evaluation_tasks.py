"""The evaluation stage's tasks: which of them give distinct rollouts, and the ones begun early on the
core the torque net's training leaves idle (:class:`EvaluationPrefetch`)."""

from __future__ import annotations

import json
import os
import threading
from concurrent.futures import Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence


def task_key(task: Mapping[str, Any]) -> str:
    return json.dumps(task, sort_keys=True)


def distinct_rollouts(tasks: Sequence[Mapping[str, Any]]) -> tuple[list[Mapping[str, Any]], list[int]]:
    """The tasks that give distinct rollouts, and for each task the index of the one it equals.

    A noise-free cell's rollouts (beta = 0: the paper's 10 per cell) are one rollout: its scenario
    draws nothing, so its keys do not matter (``Scenario.draws_nothing``)."""
    from hopper_learning.evaluation import Scenario

    distinct: list[Mapping[str, Any]] = []
    first: dict[str, int] = {}
    of_task = []
    for task in tasks:
        same_for_any_keys = Scenario.from_dict(task["scenario"]).draws_nothing and not task.get("random_initial")
        key = task_key({k: v for k, v in task.items() if k not in ("keys", "tag")} if same_for_any_keys else task)
        if key not in first:
            first[key] = len(distinct)
            distinct.append(task)
        of_task.append(first[key])
    return distinct, of_task


class EvaluationPrefetch:
    """The evaluation's rollouts that need no feedback net, begun on the core the torque net's
    training leaves idle while the feedback net still trains.

    Once ``torque`` is done, a thread moves its policy file into place (``torque_file``: from, to)
    and submits ``tasks`` one at a time, so that a single worker computes them and the feedback
    net keeps its core. The evaluation stage takes the started futures' results (the same tasks,
    hence the same numbers) and runs the rest.
    """

    def __init__(self, executor: ProcessPoolExecutor, torque: Future, torque_file: tuple[Path, Path],
                 tasks: Sequence[Mapping[str, Any]], evaluate: Callable[[Mapping[str, Any]], Any]) -> None:
        self._executor, self._torque, self._torque_file, self._tasks = executor, torque, torque_file, list(tasks)
        self._evaluate = evaluate
        self._lock = threading.Lock()
        self._stopped = False
        self._started: dict[str, Future] = {}
        self._file_moved = threading.Event()
        self._error: BaseException | None = None
        threading.Thread(target=self._run, name="evaluation-prefetch", daemon=True).start()

    def _run(self) -> None:
        try:
            self._torque.result()
            os.replace(*self._torque_file)
        except BaseException as err:  # raised again by stop(), in the pipeline's thread
            self._error = err
            return
        finally:
            self._file_moved.set()
        for task in self._tasks:
            with self._lock:
                if self._stopped:
                    return
                try:
                    future = self._executor.submit(self._evaluate, task)
                except RuntimeError:  # the pool is shut down: the stage failed
                    return
                self._started[task_key(task)] = future
            wait([future])

    def stop(self) -> dict[str, Future]:
        """Submit nothing more; the futures submitted so far, by task (after the file moved)."""
        self._file_moved.wait()
        with self._lock:
            self._stopped = True
            started = dict(self._started)
        if self._error is not None:
            raise self._error
        return started
