"""Wall time of the whole training pipeline (paper Section IV), split by stage.

Bars (defined on the machine at hand, as ratios within one run): the pipeline end to end <= 4x its
physics floor, the iLQR stage <= 3x its own (the paper: 5 minutes on a 4-core laptop for optimising the
two local policies, learning the dynamics and training both networks; its ratio is printed too).
Runs ``hopper_learning.pipeline`` from scratch into a fresh folder and prints, per stage, its wall
time and share, the splits inside the stages and the load average before and after (the machine is shared: numbers taken under load say so).
``--compare-data-workers`` then re-records the training data with 1 and with 2 processes from the
same iLQR policies (does the parallel data stage pay off?).

Physics floor: the time this machine needs, in the same run, for the pipeline's PyBullet
stepping alone, i.e. every rollout it runs (iLQR iterations, distillation data, selection and
evaluation) at its substeps, on 2 processes. Every process of the run carries a probe
(``pipeline_probe/sitecustomize.py``) that times each ``stepSimulation`` and torque call; the floor
is their total over all processes, per stage, halved (2 processes in parallel). Printed with the
ratio pipeline / floor (bar <= 4; the iLQR stage's <= 3). The probe costs ~0.4 us per call (a few % of a substep).
``--profile`` also runs cProfile in every process and prints, per stage, the functions with the
most own time summed over the processes (the timings of that run are then inflated by the profiler).

    source scripts/env.sh
    python benchmarks/bench_pipeline.py [--fast] [--out DIR] [--workers 2] [--profile] [--compare-data-workers] [--hidden 10,10,10]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import pstats
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from hopper_learning.distill.teacher_bags import dataset_from_bag_dir, record_distill_rollouts  # noqa: E402
from hopper_learning.pipeline.config import load_pipeline_config  # noqa: E402
from hopper_learning.pipeline.stages import Pipeline  # noqa: E402

PROBE_DIR = Path(__file__).resolve().parent / "pipeline_probe"
FLOOR_PROCESSES = 2
FLOOR_TARGET_RATIO = 4.0
ILQR_FLOOR_TARGET_RATIO = 3.0
PAPER_S = 300.0
TRAINING_STAGES = ("ilqr_x01", "ilqr_x02", "data", "networks")  # what the paper's 5 minutes cover


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


# Where a process waits (for its workers, a pipe, a lock) rather than works; the profiler also books
# the time of a profile it stops on its disable().
WAITING = frozenset({"<method 'acquire' of '_thread.lock' objects>", "<built-in method posix.read>",
                     "<method '__enter__' of '_multiprocessing.SemLock' objects>", "<built-in method time.sleep>",
                     "<method 'disable' of '_lsprof.Profiler' objects>", "<built-in method select.select>",
                     "<method 'poll' of 'select.poll' objects>", "<built-in method posix.waitpid>"})


class Probe:
    """The probe of this process and of every process the pipeline starts (see the module doc)."""

    STAGES = ("ilqr", "data", "networks", "evaluation")

    def __init__(self, profile: bool) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="bench_pipeline_probe_"))
        os.environ["HOPPER_PROBE_DIR"] = str(self.dir)
        os.environ["HOPPER_PROBE_PROFILE"] = "1" if profile else "0"
        os.environ["PYTHONPATH"] = os.pathsep.join([str(PROBE_DIR), *filter(None, [os.environ.get("PYTHONPATH")])])
        spec = importlib.util.spec_from_file_location("hopper_pipeline_probe", PROBE_DIR / "sitecustomize.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        self.profile = profile
        self.probe = module.install(str(self.dir), profile)

    def set_stage(self, stage: str) -> None:
        (self.dir / "stage").write_text(stage)
        self.probe.switch(stage)

    def staged(self, stage: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def run(*args: Any, **kwargs: Any) -> Any:
            self.set_stage(stage)
            try:
                return fn(*args, **kwargs)
            finally:
                self.set_stage("between")

        return run

    def physics_s(self) -> tuple[dict[str, float], dict[str, int], int]:
        """Seconds in PyBullet's stepping and calls per stage, summed over the processes; process count."""
        self.probe.flush()
        seconds: dict[str, float] = {}
        calls: dict[str, int] = {}
        files = sorted(self.dir.glob("physics-*.json"))
        for path in files:
            for stage, (n, s) in json.loads(path.read_text()).items():
                seconds[stage] = seconds.get(stage, 0.0) + s
                calls[stage] = calls.get(stage, 0) + n
        return seconds, calls, len(files)

    def print_profiles(self, top: int = 12) -> None:
        print(f"\nprofile per stage (cProfile in every process, own time summed over them; top {top}):")
        for stage in self.STAGES:
            files = sorted(str(p) for p in self.dir.glob(f"profile-{stage}-*.prof.*"))
            if not files:
                continue
            stats = pstats.Stats(*files, stream=sys.stdout)
            rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)  # type: ignore[attr-defined]
            waiting = sum(v[2] for key, v in rows if key[2] in WAITING)
            rows = [(key, v) for key, v in rows if key[2] not in WAITING]
            total = sum(v[2] for _, v in rows)
            print(f"  {stage} ({len(files)} process profiles, {total:.1f} s of own time working, "
                  f"{waiting:.1f} s waiting for workers, pipes and locks, not listed):")
            print(f"    {'own [s]':>8} {'cum [s]':>8} {'calls':>10}  function")
            for (file, line, name), (_cc, nc, tt, ct, _callers) in rows[:top]:
                where = name if file == "~" else f"{name} ({Path(file).name}:{line})"
                print(f"    {tt:8.2f} {ct:8.2f} {nc:10d}  {where}")

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def print_floor(probe: Probe, spans: dict[str, float], wall: float) -> None:
    seconds, calls, processes = probe.physics_s()
    floor_total = sum(seconds.values()) / FLOOR_PROCESSES
    print(f"\nphysics floor: the run's PyBullet stepping alone (stepSimulation + torque calls, "
          f"{sum(calls.values())} calls in {processes} processes), on {FLOOR_PROCESSES} processes:")
    print(f"{'stage':<22}{'floor [s]':>10}{'stage [s]':>10}{'ratio':>8}")
    names = {"ilqr (x0^1 || x0^2)": "ilqr", "data": "data", "networks": "networks", "evaluation": "evaluation"}
    for label, stage in names.items():
        floor = seconds.get(stage, 0.0) / FLOOR_PROCESSES
        ratio = f"{spans[label] / floor:8.1f}" if floor > 0 else f"{'-':>8}"
        bar = ""
        if stage == "ilqr" and floor > 0:
            bar = f"   (bar <= {ILQR_FLOOR_TARGET_RATIO:g}: {'met' if spans[label] <= ILQR_FLOOR_TARGET_RATIO * floor else 'MISSED'})"
        print(f"{label:<22}{floor:>10.2f}{spans[label]:>10.1f}{ratio}{bar}")
    other = sum(v for k, v in seconds.items() if k not in names.values()) / FLOOR_PROCESSES
    if other > 0:
        print(f"{'(outside the stages)':<22}{other:>10.2f}")
    print(f"pipeline / physics floor = {wall:.1f} s / {floor_total:.2f} s = {wall / floor_total:.1f}  "
          f"(bar <= {FLOOR_TARGET_RATIO:g}: {'met' if wall <= FLOOR_TARGET_RATIO * floor_total else 'MISSED'})")


def compare_data_workers(config, out: Path) -> None:
    """The data stage on 1 and 2 processes, from the same iLQR policies."""
    print("\ndata stage, 1 vs 2 processes (same iLQR policies):")
    policies = {i: out / f"ilqr_x0{i}" / "policy.npz" for i in (1, 2)}
    for workers in (1, 2):
        folder = Path(tempfile.mkdtemp(prefix=f"bench_data_w{workers}_"))
        c = type(config.distill)(**{**config.distill.to_dict(), "workers": workers})
        t = time.perf_counter()
        record_distill_rollouts(policies, folder, c, progress=False)
        t_rec = time.perf_counter() - t
        dataset_from_bag_dir(folder / "bags", workers)
        print(f"  {workers} process(es): record {t_rec:.1f} s, read {time.perf_counter() - t - t_rec:.1f} s "
              f"(load {load()})")
        shutil.rmtree(folder)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fast", action="store_true", help="the --fast preset instead of the paper's settings")
    parser.add_argument("--out", type=Path, default=None, help="keep the run here (default: a temp folder)")
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--compare-data-workers", action="store_true")
    parser.add_argument("--profile", action="store_true", help="cProfile every process; print the top functions per stage")
    parser.add_argument("--hidden", help="both nets' hidden layer widths, e.g. 10,10,10 (the paper's; default: train.yaml's)")
    args = parser.parse_args()
    probe = Probe(args.profile)

    overrides: dict = {"workers": args.workers} if args.workers else {}
    if args.hidden:
        overrides["train"] = {"network": {"hidden": [int(w) for w in args.hidden.split(",")]}}
    config = load_pipeline_config(fast=args.fast, overrides=overrides)
    tmp = None
    if args.out is None:
        tmp = tempfile.mkdtemp(prefix="bench_pipeline_")
        out = Path(tmp) / "out"
    else:
        out = args.out
        if out.exists():
            raise SystemExit(f"{out} exists: the benchmark runs every stage from scratch")
    print(f"pipeline ({'fast preset' if args.fast else 'paper settings'}), {config.workers} workers, "
          f"{os.cpu_count()} CPUs; load average before: {load()}")
    t0 = time.perf_counter()
    pipeline = Pipeline(out, config, progress=False)
    for stage, method in (("ilqr", "_run_ilqr"), ("data", "_run_data"), ("networks", "_run_networks"),
                          ("evaluation", "_run_evaluation")):
        setattr(pipeline, method, probe.staged(stage, getattr(pipeline, method)))
    summary = pipeline.run()
    wall = time.perf_counter() - t0
    print(f"load average after: {load()}")
    stages = summary["stages"]
    # The two optimisations run side by side: the pipeline's wall time is their maximum, not their sum.
    ilqr_wall = max(stages["ilqr_x01"]["wall_s"], stages["ilqr_x02"]["wall_s"])
    spans = {"ilqr (x0^1 || x0^2)": ilqr_wall, "data": stages["data"]["wall_s"],
             "networks": stages["networks"]["wall_s"], "evaluation": stages["evaluation"]["wall_s"]}
    total = sum(spans.values())
    print(f"\n{'stage':<22}{'wall [s]':>10}{'share':>8}")
    for name, s in spans.items():
        print(f"{name:<22}{s:>10.1f}{100 * s / total:>7.0f}%")
    training = total - spans["evaluation"]
    print(f"{'total':<22}{total:>10.1f}   (end to end {wall:.1f} s)")
    print(f"training stages (the paper's 5 min): {training:.1f} s; paper {PAPER_S:.0f} s on 4 cores -> ratio {PAPER_S / training:.1f}x")
    print("\ninside the stages:")
    for s in ("ilqr_x01", "ilqr_x02"):
        info = summary["ilqr"][s]
        print(f"  {s}: {stages[s]['wall_s']:.1f} s wall ({info.get('wall_time_s', float('nan')):.1f} s in the "
              f"iterations), {info.get('liftoffs')} lift-offs, PHVS {info.get('phvs', float('nan')):.4f}")
    d = summary["data"]
    print(f"  data: {d['rollouts']} rollouts + bags {d['record_s']:.1f} s, reading the bags back {d['read_s']:.1f} s, "
          f"{d['samples']} samples")
    marker = json.loads((out / ".stages" / "networks.json").read_text())["info"]
    for kind in ("feedback_net", "torque_net"):
        batches = getattr(config.train, kind).batches
        print(f"  {kind}: {marker[kind]['wall_s']:.1f} s for {batches} batches "
              f"({1e3 * marker[kind]['wall_s'] / batches:.2f} ms/batch), held-out loss {marker[kind]['held_out']['loss']:.4g}")

    print_floor(probe, spans, wall)
    if args.profile:
        probe.print_profiles()
    probe.close()

    if args.compare_data_workers:
        compare_data_workers(config, out)
    print(f"\nrun folder: {out}" + (" (temporary, removed)" if tmp else ""))
    if tmp:
        shutil.rmtree(tmp)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
