"""The transfer table's reference: what the paper's own optimiser reaches when it is told the robot.

``real_transfer``'s ``oracle_phvs`` column. For each true joint damping of the table, iLQR teachers
(paper Section III, the `real` recipe: ``optimize_real.yaml`` merged over ``optimize.yaml``, the
pipeline's teacher from x0^1) are optimised in this process on the ``real`` physics with that damping,
one per seed; the oracle is the best noise-free PHVS (``eq:policy_perf_metric``, the teacher's final 1-s
rollout) of those that do not fall, 0 where every one falls. The teachers are judged by the table's own
rule (``real_transfer.judge``: the hip on the floor, or the knee resting on it for 0.1 s), not by the
optimiser's simulator latch, whose 0.1-m "fall" line the `real` robot's landing crosses on every hop and
which records only the first of its failures. It is a judge, never an input: the policies
of the table are not told the damping, and nothing here feeds a recipe. Where the oracle itself hops low,
no policy can be asked for more (the damping eats the torque at push-off speed), which is why the
transfer bar is relative to it there.

Each teacher's optimisation folder (``config.yaml``, ``metrics.csv``, ``summary.json``) is kept under the
experiment's work folder, the true-damping parameter file it ran on beside it; a later run on the same
work folder reuses a teacher whose config is the same.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import yaml

from hopper_common.state import CONTROL_PERIOD_S

ROBOT = "real"
TASK = "hopper_learning.experiments.oracle:oracle_task"


def robot_file(damping: float, folder: Path) -> Path:
    """A ``real``-based parameter file with the true damping (hip = knee), for the oracle's optimiser only."""
    from dataclasses import replace

    from hopper_common.robot import robot_file_text, robot_parameters

    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"robot_true_d{damping:g}.yaml"
    robot = replace(robot_parameters(ROBOT), joint_damping=(float(damping), float(damping)),
                    damping_source="the emulated robot's hidden truth, given to the oracle only")
    path.write_text(robot_file_text(robot, ROBOT))
    return path


def oracle_tasks(dampings: Sequence[float], seeds: Sequence[int], folder: Path,
                 overrides: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """One optimisation per damping x seed (plain data, for :func:`oracle_task` in any worker); ``overrides``:
    keys of the optimisation config to change (``optimize.yaml``'s sections, as the pipeline's ``optimize``)."""
    return [{"damping": float(d), "seed": int(s), "robot": str(robot_file(float(d), folder)),
             "out": str(folder / f"d{float(d):g}_seed{int(s)}"), "overrides": dict(overrides or {})}
            for d in dampings for s in seeds]


def oracle_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """The noise-free PHVS of one iLQR teacher from x0^1 optimised on the task's true robot."""
    from hopper_learning.config import merge
    from hopper_learning.experiments.real_transfer import judge
    from hopper_learning.loop.optimize import load_config, optimize
    from hopper_learning.pipeline.config import robot_optimize_config

    robot = str(task["robot"])
    config = load_config(robot_optimize_config(robot), merge(task.get("overrides") or {}, {
        "run": {"x0": 1, "seed": int(task["seed"])}, "simulator": {"robot": robot}}))

    out = Path(task["out"])
    done = out / "summary.json"
    if done.exists() and yaml.safe_load((out / "config.yaml").read_text()) == yaml.safe_load(
            yaml.safe_dump(config.to_dict(), sort_keys=False)):
        summary = json.loads(done.read_text())  # this teacher, optimised by an earlier run on the same work folder
    else:
        summary = optimize(config, out, progress=False).summary
    states = np.load(out / "final_rollout.npz")["states"]
    verdict = judge(states, np.zeros((len(states), 2)), (len(states) - 1) * CONTROL_PERIOD_S)  # flat floor
    return {"damping": float(task["damping"]), "seed": int(task["seed"]), "phvs": verdict["phvs"],
            "failure": verdict["failure"], "hops": verdict["hops"], "final_horizon": summary["final_horizon"]}


def best_by_damping(results: Sequence[Mapping[str, Any]]) -> dict[float, float]:
    """The oracle per damping: the best teacher over the seeds that does not fall; 0 where all fall (a
    teacher that falls does not show what the robot can do without falling)."""
    best: dict[float, float] = {}
    for r in results:
        d = float(r["damping"])
        best[d] = max(best.get(d, 0.0), 0.0 if r["failure"] else float(r["phvs"]))
    return best
