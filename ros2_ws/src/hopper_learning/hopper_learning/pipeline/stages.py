"""Running the pipeline's stages into OUT and deciding which are done (see :mod:`hopper_learning.pipeline`)."""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

from hopper_learning.pipeline.config import (
    DEPENDS_ON,
    FEEDBACK_FILE,
    FORCE_ALIASES,
    POLICY_FILES,
    STAGES,
    TORQUE_FILE,
    X0_INDICES,
    PipelineConfig,
    _fingerprint,
    resolved_config_dict,
)
from hopper_learning.pipeline.evaluation_tasks import EvaluationPrefetch, distinct_rollouts, task_key
from hopper_learning.pipeline.outputs import phvs_table, summary_markdown, write_evaluation
from hopper_learning.workers import map_ordered, process_pool

LOG = logging.getLogger("hopper_learning.pipeline")


class StageError(RuntimeError):
    """A stage failed; its outputs are incomplete and it runs again next time."""

    def __init__(self, stage: str, error: BaseException | str) -> None:
        reason = error if isinstance(error, str) else f"{type(error).__name__}: {error}"
        super().__init__(f"stage {stage} failed: {reason}")
        self.stage = stage
        self.reason = reason

    def __reduce__(self):
        # A pipeline run in a process pool (experiment seed_sweep) sends its failure back pickled; the
        # default (cls, args) would call __init__ with the message alone, fail, and break the pool.
        return (type(self), (self.stage, self.reason))


@dataclass
class StageResult:
    stage: str
    ran: bool  # False: skipped, done before
    wall_s: float  # of the run that produced the outputs
    info: dict[str, Any] = field(default_factory=dict)
    reason: str = ""  # why it ran


class Pipeline:
    """Runs the stages into ``out``; see the module doc for the layout and the resumption rules."""

    def __init__(self, out: str | os.PathLike[str], config: PipelineConfig, *, progress: bool = True) -> None:
        self.out = Path(out)
        self.config = config
        self.progress = progress
        self._executor: ProcessPoolExecutor | None = None
        self.results: dict[str, StageResult] = {}
        # evaluation rollouts begun during the networks stage, by task (_task_key)
        self._prefetched: dict[str, Future] = {}

    # -- paths ------------------------------------------------------------------------------
    def marker_path(self, stage: str) -> Path:
        return self.out / ".stages" / f"{stage}.json"

    def outputs(self, stage: str) -> list[Path]:
        """The files a finished stage has written (all must exist for it to count as done)."""
        o = self.out
        if stage.startswith("ilqr_x0"):
            run = o / stage
            return [run / "policy.npz", run / "summary.json", run / "metrics.csv"]
        if stage == "data":
            return [o / "data" / "dataset.npz", o / "data" / "summary.json"]
        if stage == "networks":
            return [o / FEEDBACK_FILE, o / TORQUE_FILE, o / "networks" / "feedback_net" / "metrics.json",
                    o / "networks" / "torque_net" / "metrics.json"]
        if stage == "evaluation":
            return [o / "evaluation" / "phvs_table.csv", o / "evaluation" / "phvs_table.md"]
        raise KeyError(stage)

    def _remove_outputs(self, stage: str) -> None:
        o = self.out
        folders = {"data": [o / "data"], "networks": [o / "networks"], "evaluation": [o / "evaluation"]}
        for folder in folders.get(stage, [o / stage] if stage.startswith("ilqr_x0") else []):
            if folder.exists():
                shutil.rmtree(folder)
        if stage == "networks":
            for name in POLICY_FILES.values():
                (o / name).unlink(missing_ok=True)
        self.marker_path(stage).unlink(missing_ok=True)

    def _expected_marker(self, stage: str) -> dict[str, Any]:
        upstream = {}
        for dep in self.config.depends_on(stage):
            marker = self._read_marker(dep)
            upstream[dep] = marker.get("run_id") if marker else None
        return {"fingerprint": _fingerprint(self.config.stage_config(stage)), "upstream": upstream}

    def _read_marker(self, stage: str) -> dict[str, Any] | None:
        path = self.marker_path(stage)
        try:
            marker = json.loads(path.read_text())
        except FileNotFoundError:
            return None
        except (OSError, json.JSONDecodeError) as err:
            LOG.warning("%s: unreadable done-marker (%s); the stage runs again", path, err)
            return None
        return marker if isinstance(marker, dict) else None

    def status(self, stage: str) -> str:
        """'' when ``stage`` is done, else why it has to run."""
        marker = self._read_marker(stage)
        if marker is None:
            return "not run yet"
        expected = self._expected_marker(stage)
        if marker.get("fingerprint") != expected["fingerprint"]:
            return "its configuration changed"
        if marker.get("upstream") != expected["upstream"]:
            changed = [d for d in expected["upstream"] if marker.get("upstream", {}).get(d) != expected["upstream"][d]]
            return f"{', '.join(changed)} ran again"
        missing = [p for p in self.outputs(stage) if not p.exists()]
        if missing:
            return f"output {missing[0].relative_to(self.out)} is missing"
        return ""

    def _write_marker(self, stage: str, wall_s: float, info: Mapping[str, Any]) -> None:
        marker = {**self._expected_marker(stage), "stage": stage, "run_id": uuid.uuid4().hex, "wall_s": wall_s,
                  "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "info": dict(info)}
        path = self.marker_path(stage)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".partial")
        tmp.write_text(json.dumps(marker, indent=2, default=str))
        os.replace(tmp, path)

    # -- workers ----------------------------------------------------------------------------
    def executor(self) -> ProcessPoolExecutor:
        if self._executor is None:
            self._executor = process_pool(self.config.workers, ["numpy", "hopper_common.bag.rollout", "hopper_sim.simulator",
                                                                "hopper_learning.loop.optimize",
                                                                "hopper_learning.distill.teacher_bags"])
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    # -- running ----------------------------------------------------------------------------
    def run(self, force: Sequence[str] = ()) -> dict[str, Any]:
        """Run every stage that is not done; return the summary (also written to OUT/summary.json)."""
        forced = expand_force(force)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "pipeline.yaml").write_text(yaml.safe_dump(resolved_config_dict(self.config), sort_keys=False))
        for stage in forced:
            self.marker_path(stage).unlink(missing_ok=True)  # dependents see the missing run id
        started = time.perf_counter()
        try:
            pending_ilqr = []
            for stage in self._teacher_stages():
                reason = self.status(stage) if stage not in forced else "forced"
                if reason:
                    pending_ilqr.append((stage, reason))
                else:
                    self._skip(stage)
            if pending_ilqr:
                self._run_ilqr(pending_ilqr)
            for stage, runner in (("data", self._run_data), ("networks", self._run_networks),
                                  ("evaluation", self._run_evaluation)):
                reason = "forced" if stage in forced else self.status(stage)
                if not reason:
                    self._skip(stage)
                    continue
                self._log(f"{stage}: running ({reason})")
                self._remove_outputs(stage)
                t0 = time.perf_counter()
                try:
                    info = runner()
                except Exception as err:
                    raise StageError(stage, err) from err
                wall = time.perf_counter() - t0
                self._write_marker(stage, wall, info)
                self.results[stage] = StageResult(stage, True, wall, info, reason)
        finally:
            self.close()
        summary = self._summary(time.perf_counter() - started)
        return summary

    def _teacher_stages(self) -> tuple[str, ...]:
        return tuple(s for s in self.config.stages if s.startswith("ilqr_x0"))

    def _skip(self, stage: str) -> None:
        marker = self._read_marker(stage) or {}
        self.results[stage] = StageResult(stage, False, float(marker.get("wall_s", float("nan"))), marker.get("info", {}))
        self._log(f"{stage}: done before, skipped")

    def _log(self, message: str) -> None:
        if self.progress:
            from tqdm import tqdm

            tqdm.write(f"[pipeline] {message}", file=sys.stderr)
        LOG.info(message)

    def _run_ilqr(self, pending: Sequence[tuple[str, str]]) -> None:
        from tqdm import tqdm

        futures: dict[Future, tuple[str, float]] = {}
        for stage, reason in pending:
            self._log(f"{stage}: running ({reason})")
            self._remove_outputs(stage)
            i = int(stage[-1])
            futures[self.executor().submit(_optimize_task, self.config.optimize[i].to_dict(), str(self.out / stage))] = (
                stage, time.perf_counter())
        total = sum(self.config.optimize[int(s[-1])].run.iterations for s, _ in pending)
        remaining = set(futures)
        with tqdm(total=total, desc="iLQR " + " + ".join(s for s, _ in pending), unit="it",
                  disable=not self.progress, file=sys.stderr) as bar:
            while remaining:
                done, remaining = wait(remaining, timeout=0.5, return_when=FIRST_COMPLETED)
                for future in done:
                    stage, t0 = futures[future]
                    try:
                        summary = future.result()
                    except Exception as err:
                        raise StageError(stage, err) from err
                    wall = time.perf_counter() - t0
                    info = {k: summary.get(k) for k in ("phvs", "liftoffs", "failure", "final_horizon",
                                                        "phvs_noisy_mean", "wall_time_s")}
                    self._write_marker(stage, wall, info)
                    self.results[stage] = StageResult(stage, True, wall, info, dict(pending)[stage])
                bar.n = sum(_metrics_rows(self.out / s / "metrics.csv") for s, _ in pending)
                bar.refresh()

    def _run_data(self) -> dict[str, Any]:
        from hopper_learning.distill.teacher_bags import (
            DATASET_FILE,
            dataset_from_bag_dir,
            record_distill_rollouts,
            save_dataset,
            summarize,
        )

        data_dir = self.out / "data"
        policies = {i: self.out / f"ilqr_x0{i}" / "policy.npz" for i in self.config.teacher_x0s}
        t0 = time.perf_counter()
        records = record_distill_rollouts(policies, data_dir, self.config.distill, progress=self.progress,
                                          executor=self.executor())
        t1 = time.perf_counter()
        data = dataset_from_bag_dir(data_dir / "bags", self.config.workers, progress=self.progress,
                                    executor=self.executor())
        save_dataset(data, data_dir / DATASET_FILE)
        t2 = time.perf_counter()
        info = summarize(records, data) | {"record_s": t1 - t0, "read_s": t2 - t1}
        (data_dir / "summary.json").write_text(json.dumps(info, indent=2))
        return info

    def _run_networks(self) -> dict[str, Any]:
        from hopper_learning.distill.teacher_bags import DATASET_FILE

        net_dir = self.out / "networks"
        dataset = str(self.out / "data" / DATASET_FILE)
        train = self.config.train.to_dict()
        kinds = ("feedback_net", "torque_net")
        # The feedback net trains here (its progress bar is visible), the torque net in a worker,
        # which is done ~15-20 s sooner: that core then runs the evaluation's rollouts of the
        # policies other than the feedback net (EvaluationPrefetch).
        futures = {}
        prefetch = None
        if self.config.workers > 1:
            futures["torque_net"] = self.executor().submit(_train_task, "torque_net", train, dataset, str(net_dir), False)
            distinct, _ = distinct_rollouts(self._evaluation_tasks())
            tasks = [t for t in distinct if t["tag"]["policy"] != "feedback_net"]
            torque_file = (net_dir / "torque_net" / "torque_net.policy.safetensors", self.out / TORQUE_FILE)
            prefetch = EvaluationPrefetch(self.executor(), futures["torque_net"], torque_file, tasks, _evaluate_task)
        local = [k for k in kinds if k not in futures]
        # its members' validation rollouts go to the workers (the torque net's is done by then)
        validators = self.executor() if self.config.workers > 1 else None
        metrics = {k: _train_task(k, train, dataset, str(net_dir), self.progress, validators) for k in local}
        for kind, future in futures.items():
            metrics[kind] = future.result()
        if prefetch is not None:
            self._prefetched = prefetch.stop()  # it has moved the torque net's file
        for kind in local if prefetch is not None else kinds:
            os.replace(net_dir / kind / f"{kind}.policy.safetensors", self.out / POLICY_FILES[kind])
        return {kind: {"held_out": metrics[kind]["held_out"], "train": metrics[kind]["train"],
                       "selection": metrics[kind]["selection"], "wall_s": metrics[kind]["wall_s"]}
                for kind in kinds} | {"samples": metrics["feedback_net"]["samples"]}

    def _evaluation_tasks(self) -> list[dict[str, Any]]:
        """The evaluation's rollouts as plain data, in the order of its table."""
        from hopper_learning.evaluation import Scenario

        e = self.config.evaluation
        seed = self.config.stage_config("evaluation")["seed"]
        paths = {"feedback_net": self.out / FEEDBACK_FILE, "torque_net": self.out / TORQUE_FILE}
        tasks = []
        for x0 in X0_INDICES:
            for b, beta in enumerate(e.betas):
                for name in e.policies:
                    path = self.out / f"ilqr_x0{x0}" / "policy.npz" if name == "ilqr" else paths[name]
                    scenario = Scenario(initial=x0, duration_s=e.duration_s, beta=beta).to_dict()
                    for r in range(e.rollouts):
                        # Keys without the policy: every policy meets the same noise draws.
                        tasks.append({"policy": str(path), "scenario": scenario, "seed": seed, "robot": self.config.robot,
                                      "keys": [x0, b, r], "tag": {"policy": name, "x0": x0, "beta": beta, "rollout": r}})
        return tasks

    def _run_evaluation(self) -> dict[str, Any]:
        e = self.config.evaluation
        tasks = self._evaluation_tasks()
        distinct, of_task = distinct_rollouts(tasks)
        prefetched, self._prefetched = self._prefetched, {}
        started = {i: prefetched[task_key(t)] for i, t in enumerate(distinct) if task_key(t) in prefetched}
        computed = map_ordered(_evaluate_task, distinct, executor=self.executor() if self.config.workers > 1 else None,
                               progress=self.progress, desc="evaluation", started=started)
        # what run_task gives each task: its rollout's summary and the task's own tag
        results = [{**computed[j], "tag": task["tag"]} for task, j in zip(tasks, of_task)]
        rows = phvs_table(results, e.policies)
        write_evaluation(self.out / "evaluation", results, rows)
        return {"table": rows, "rollouts_run": len(distinct), "rollouts_begun_early": len(started)}

    # -- summary ----------------------------------------------------------------------------
    def _summary(self, total_s: float) -> dict[str, Any]:
        stages = {s: {"ran": r.ran, "wall_s": r.wall_s, **({"reason": r.reason} if r.ran else {})}
                  for s, r in self.results.items()}
        nets = self.results.get("networks")
        held_out, selection = {}, {}
        if nets is not None:
            for kind in ("feedback_net", "torque_net"):
                h = (nets.info.get(kind) or {}).get("held_out") or {}
                held_out[kind] = {k: v for k, v in h.items() if k != "samples"}
                selection[kind] = (nets.info.get(kind) or {}).get("selection") or {}
        evaluation = self.results.get("evaluation")
        summary = {
            "out": str(self.out),
            "feedback_policy": str(self.out / FEEDBACK_FILE),
            "torque_policy": str(self.out / TORQUE_FILE),
            "wall_s_this_run": total_s,
            # The optimisations share the workers: at least the longest one, and at least their sum
            # spread over the processes (one process: one after the other).
            "wall_s_all_stages": _side_by_side([self.results[s].wall_s for s in self._teacher_stages() if s in self.results],
                                               self.config.workers)
            + sum(r.wall_s for s, r in self.results.items() if not s.startswith("ilqr_x0")),
            "stages": stages,
            "ilqr": {s: self.results[s].info for s in self._teacher_stages() if s in self.results},
            "data": self.results["data"].info if "data" in self.results else {},
            "held_out": held_out,
            "selection": selection,
            "phvs_table": evaluation.info.get("table", []) if evaluation else [],
        }
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
        (self.out / "summary.md").write_text(summary_markdown(summary))
        return summary


def expand_force(force: Sequence[str]) -> set[str]:
    """The stages ``--force`` names, with everything depending on them."""
    chosen: set[str] = set()
    for name in force:
        if name in FORCE_ALIASES:
            chosen.update(FORCE_ALIASES[name])
        elif name in STAGES:
            chosen.add(name)
        else:
            raise ValueError(f"--force {name!r}: no such stage; choose from {list(STAGES) + list(FORCE_ALIASES)}")
    changed = True
    while changed:
        changed = False
        for stage, deps in DEPENDS_ON.items():
            if stage not in chosen and chosen.intersection(deps):
                chosen.add(stage)
                changed = True
    return chosen


def _side_by_side(walls: Sequence[float], workers: int) -> float:
    """The wall time of jobs of ``walls`` run on ``workers`` processes: the longest, or their sum spread."""
    return max(max(walls, default=0.0), sum(walls) / max(1, min(workers, len(walls))))


def _metrics_rows(path: Path) -> int:
    try:
        with open(path) as fh:
            return max(0, sum(1 for _ in fh) - 1)
    except OSError:
        return 0


# --------------------------------------------------------------------------------------------
# Worker tasks (plain data in, plain data out)
# --------------------------------------------------------------------------------------------


def _optimize_task(config: Mapping[str, Any], out_dir: str) -> dict[str, Any]:
    from hopper_learning.loop.optimize import config_from_mapping, optimize

    result = optimize(config_from_mapping(config, f"pipeline {out_dir}"), out_dir, progress=False)
    return dict(result.summary)


def _train_task(kind: str, train: Mapping[str, Any], dataset: str, net_dir: str, progress: bool,
                validators: ProcessPoolExecutor | None = None) -> dict[str, Any]:
    from hopper_learning.distill.teacher_bags import load_dataset
    from hopper_learning.distill.train_config import load_train_config
    from hopper_learning.distill.training import train_policies

    t0 = time.perf_counter()
    report = train_policies(load_dataset(dataset), load_train_config(None, dict(train)), Path(net_dir) / kind,
                            kinds=(kind,), progress=progress, executor=validators)
    m = report.metrics
    return {"held_out": m[kind]["held_out"], "train": m[kind]["train"], "samples": m["samples"],
            "selection": _selection_info(m[kind]), "wall_s": time.perf_counter() - t0}


def _selection_info(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """The kept member and every member's validation score (None: one member, nothing chosen)."""
    scores = [(m.get("validation") or {}).get("score") for m in metrics["members"]]
    return {"chosen_seed": metrics["chosen_seed"], "seeds": [m["seed"] for m in metrics["members"]],
            "validation_scores": scores}


def _evaluate_task(task: Mapping[str, Any]) -> dict[str, Any]:
    from hopper_learning.evaluation import run_task

    return run_task(task)
