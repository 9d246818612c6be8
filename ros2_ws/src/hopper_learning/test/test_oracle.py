"""The transfer table's oracle (``real_transfer``'s ``oracle_phvs``): iLQR teachers optimised on the true
damping, the best that does not fall, on the flat cells at torque scale 1. No ROS graph."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from hopper_common.robot import robot_parameters
from hopper_learning.experiments import oracle
from hopper_learning.experiments.real_transfer import aggregate, judge

SHORT = {"run": {"iterations": 2, "eval_samples": 0}}  # a cheap teacher: what is tested is which robot it ran on


def test_a_teacher_is_optimised_on_the_true_damping_with_the_real_recipe_and_reused(tmp_path: Path) -> None:
    [task] = oracle.oracle_tasks([0.01], [3], tmp_path, SHORT)
    result = oracle.oracle_task(task)
    assert result["damping"] == 0.01 and result["seed"] == 3 and math.isfinite(result["phvs"])
    # judged as the table judges a run (its final 1-s rollout on flat ground), not by the optimiser's latch
    states = np.load(Path(task["out"]) / "final_rollout.npz")["states"]
    verdict = judge(states, np.zeros((len(states), 2)), 1.0)
    assert (result["phvs"], result["failure"], result["hops"]) == (verdict["phvs"], verdict["failure"], verdict["hops"])
    config = yaml.safe_load((Path(task["out"]) / "config.yaml").read_text())
    assert robot_parameters(config["simulator"]["robot"]).joint_damping == (0.01, 0.01)
    assert robot_parameters(config["simulator"]["robot"]).name == "real"
    assert config["run"]["x0"] == 1 and config["run"]["seed"] == 3
    assert config["cost"]["land_target"] == [0.8, 1.4]  # the real recipe (optimize_real.yaml), not the sim one
    assert oracle.oracle_task(task) == result  # the same work folder: the teacher is reused, not re-optimised
    with pytest.raises(FileExistsError):  # a different config never overwrites a kept teacher
        oracle.oracle_task(oracle.oracle_tasks([0.01], [3], tmp_path, {"run": {"iterations": 3}})[0])


def test_the_oracle_is_the_best_teacher_that_does_not_fall() -> None:
    results = [{"damping": 0.01, "phvs": 0.4, "failure": "fall"}, {"damping": 0.01, "phvs": 0.2, "failure": ""},
               {"damping": 0.01, "phvs": 0.1, "failure": ""}, {"damping": 0.05, "phvs": 0.3, "failure": "fall"}]
    assert oracle.best_by_damping(results) == {0.01: 0.2, 0.05: 0.0}


def test_the_table_carries_the_oracle_on_flat_cells_at_torque_scale_one_only(tmp_path: Path) -> None:
    from hopper_learning.experiments.real_transfer_plots import plot_damping

    run = {"policy": "feedback_net", "path": "link", "latency_ms": 4, "run": 0, "phvs": 0.1, "phvs_true": 0.1,
           "hops": 2, "failure": "", "failure_true": ""}
    rows = [run | {"ground": g, "damping": d, "torque_scale": s}
            for g in ("flat", "slope_25") for d in (0.01, 0.02) for s in (1.0, 1.1)]
    agg = aggregate(rows, {0.01: 0.25})
    cells = {(a["ground"], a["damping"], a["torque_scale"]): a["oracle_phvs"] for a in agg}
    assert cells.pop(("flat", 0.01, 1.0)) == 0.25
    assert all(math.isnan(v) for v in cells.values()), cells
    assert plot_damping(agg, tmp_path / "damping.png", 1, 2.0).stat().st_size > 0  # the oracle drawn beside the nets
