"""bench_pipeline's probe, loaded by every process of a benchmarked pipeline run (and only then).

``bench_pipeline.py`` puts this folder on PYTHONPATH and sets ``HOPPER_PROBE_DIR``; Python imports
``sitecustomize`` at start-up, so the pipeline's forkserver and the workers it forks carry the probe.
It wraps PyBullet's ``stepSimulation`` and ``setJointMotorControlArray`` (the stepping any
simulation of the rollouts needs at the least) to count and time them, and with
``HOPPER_PROBE_PROFILE=1`` runs cProfile. Both are kept per stage: the parent writes the current
stage to ``DIR/stage`` and a process looks at it every 2000 PyBullet calls (~0.1 s of rollouts), so
a worker's numbers land on the stage it worked for. Results: ``DIR/physics-<pid>.json`` and
``DIR/profile-<stage>-<pid>.prof`` (pstats files), written on a stage change and at exit.
"""

from __future__ import annotations

import os

_DIR = os.environ.get("HOPPER_PROBE_DIR")


class _Probe:
    def __init__(self, directory: str, profile: bool) -> None:
        self.dir = directory
        self.profile = profile
        self.stage = self._read_stage()
        self.totals: dict[str, list[float]] = {}
        self.calls = 0
        self.seconds = 0.0
        self.profiler = None
        self._start_profiler()

    def _read_stage(self) -> str:
        try:
            with open(os.path.join(self.dir, "stage"), encoding="utf-8") as f:
                return f.read().strip() or "start-up"
        except OSError:
            return "start-up"

    def _start_profiler(self) -> None:
        if self.profile:
            import cProfile

            self.profiler = cProfile.Profile()
            self.profiler.enable()

    def after_fork(self) -> None:  # a fork starts with its parent's numbers: forget them
        if self.profiler is not None:
            self.profiler.disable()
        self.totals, self.calls, self.seconds = {}, 0, 0.0
        self._start_profiler()

    def switch(self, stage: str) -> None:
        """Book what was measured on the old stage and start on ``stage``."""
        self.flush()
        self.stage = stage
        self._start_profiler()

    def flush(self) -> None:
        import json

        entry = self.totals.setdefault(self.stage, [0, 0.0])
        entry[0] += self.calls
        entry[1] += self.seconds
        self.calls, self.seconds = 0, 0.0
        if not os.path.isdir(self.dir):
            # the bench has read the totals and removed its folder: a process exiting after that
            # (the pools' forkserver and its idle children) has nothing left it could report
            return
        path = os.path.join(self.dir, f"physics-{os.getpid()}.json")
        with open(path + ".tmp", "w", encoding="utf-8") as f:
            json.dump(self.totals, f)
        os.replace(path + ".tmp", path)
        if self.profiler is not None:
            self.profiler.disable()
            self.profiler.dump_stats(os.path.join(self.dir, f"profile-{self.stage}-{os.getpid()}.prof.{id(self.profiler)}"))
            self.profiler = None

    def check_stage(self) -> None:
        stage = self._read_stage()
        if stage != self.stage:
            self.switch(stage)


PROBE: _Probe | None = None


def install(directory: str, profile: bool) -> _Probe:
    """Wrap PyBullet in this process (the bench calls it for its own process)."""
    global PROBE
    import multiprocessing.util
    import time

    import pybullet

    probe = _Probe(directory, profile)
    PROBE = probe
    clock = time.perf_counter

    def timed(fn):  # type: ignore[no-untyped-def]
        def wrapper(*args, **kwargs):  # type: ignore[no-untyped-def]
            t = clock()
            result = fn(*args, **kwargs)
            probe.seconds += clock() - t
            probe.calls += 1
            if probe.calls % 2000 == 0:
                probe.check_stage()
            return result

        return wrapper

    pybullet.stepSimulation = timed(pybullet.stepSimulation)
    pybullet.setJointMotorControlArray = timed(pybullet.setJointMotorControlArray)
    os.register_at_fork(after_in_child=probe.after_fork)
    import atexit

    atexit.register(probe.flush)
    # Pool workers leave through os._exit, which skips atexit but runs multiprocessing's finalizers;
    # a child starts with an empty finalizer registry, hence the registration after each fork.
    multiprocessing.util.Finalize(None, probe.flush, exitpriority=100)
    multiprocessing.util.register_after_fork(probe, lambda p: multiprocessing.util.Finalize(None, p.flush, exitpriority=100))
    return probe


if _DIR:
    install(_DIR, os.environ.get("HOPPER_PROBE_PROFILE") == "1")
