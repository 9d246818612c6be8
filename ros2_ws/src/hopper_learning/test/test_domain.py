"""Randomised dynamics of the distillation rollouts (pipeline ``domain``): each rollout's robot is drawn
from the ranges, seeded, recorded in its bag, and really simulated; off, nothing changes."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hopper_common.bag.rollout import read_rollout_bag
from hopper_common.robot import REAL
from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, X0_2, initial_state
from hopper_learning.distill.domain import DynamicsRange
from hopper_learning.distill.teacher_bags import DistillRolloutConfig, plan_rollouts, record_distill_rollouts
from hopper_learning.loop.sample_sources import run_policy
from hopper_learning.pipeline.config import load_pipeline_config
from hopper_learning.tvlg import load_npz, pd_hold_policy, save_npz

RANGE = {"joint_damping": [0.005, 0.03], "torque_scale": [0.9, 1.1]}
SMALL = dict(gamma_stop=0.02, gamma_step=0.01, rollouts_per_level=2, steps=30, workers=1, robot="real")


@pytest.fixture(scope="module")
def teachers(tmp_path_factory) -> dict[int, Path]:
    """Two PD teachers that swing the leg from x0^1 / x0^2 toward another posture: the damping shows."""
    folder = tmp_path_factory.mktemp("teachers")
    policy = pd_hold_policy(X0_2, 40, kp=1.0, kd=0.02, sigma=0.0, joint_indices=((PHI_H, PHI_H_DOT), (PHI_K, PHI_K_DOT)),
                            robot="real")
    return {i: save_npz(policy, folder / f"x0{i}.npz") for i in (1, 2)}


def config(domain: dict | None) -> DistillRolloutConfig:
    return DistillRolloutConfig.from_mapping({**SMALL, "domain": domain})


def test_each_rollout_gets_its_own_seeded_robot_from_the_ranges(teachers, tmp_path):
    tasks = plan_rollouts(teachers, tmp_path, config(RANGE))
    again = plan_rollouts(teachers, tmp_path, config(RANGE))
    assert tasks == again  # the draw is a function of the rollout's keys
    dampings = [d for t in tasks for d in t.joint_damping]
    scales = [t.torque_scale for t in tasks]
    assert len(set(dampings)) == len(dampings) == 2 * len(tasks)  # hip and knee drawn apart, per rollout
    assert all(0.005 <= d <= 0.03 for d in dampings) and all(0.9 <= s <= 1.1 for s in scales)
    nominal = plan_rollouts(teachers, tmp_path, config(None))
    assert all(t.joint_damping is None and t.torque_scale == 1.0 for t in nominal)
    # the action noise of a rollout is the one it has on the nominal robot
    assert [t.rng_keys for t in tasks] == [t.rng_keys for t in nominal]
    other = plan_rollouts(teachers, tmp_path, replace(config(RANGE), seed=1))
    assert [t.joint_damping for t in other] != [t.joint_damping for t in tasks]


def test_the_bags_come_from_the_drawn_robots_deterministically(teachers, tmp_path):
    records = {}
    for name, domain in (("a", RANGE), ("b", RANGE), ("off", None)):
        record_distill_rollouts(teachers, tmp_path / name, config(domain), progress=False)
        records[name] = {p.name: read_rollout_bag(p) for p in sorted((tmp_path / name / "bags").iterdir())}
    assert records["a"].keys() == records["off"].keys()
    tasks = {Path(t.bag_path).name: t for t in plan_rollouts(teachers, tmp_path, config(RANGE))}
    from hopper_sim.simulator import HopperSimulator, SimConfig

    for name, bag in records["a"].items():
        np.testing.assert_array_equal(bag.states, records["b"][name].states)  # bit for bit, run again
        assert "robot_draw" not in records["off"][name].metadata
        draw = bag.metadata["robot_draw"]
        assert draw == {"joint_damping": list(tasks[name].joint_damping), "torque_scale": tasks[name].torque_scale}
        assert np.max(np.abs(bag.states - records["off"][name].states)) > 1e-4  # another robot moved
    # and the drawn robot is the one simulated: the noise-free rollout re-run on it is the bag
    name, task = next((n, t) for n, t in tasks.items() if t.gamma == 0.0)
    robot = replace(REAL, joint_damping=task.joint_damping)
    with HopperSimulator(SimConfig(robot=robot, torque_scale=task.torque_scale)) as sim:
        again = run_policy(sim, load_npz(teachers[task.x0_index]), initial_state(task.x0_index), task.steps, None,
                           robot.nominal_torque_limit)
    np.testing.assert_array_equal(again.states, records["a"][name].states)


def test_the_pipeline_option_is_off_by_default_and_named_when_wrong():
    default = load_pipeline_config(fast=True)
    assert default.distill.domain is None
    assert "domain" not in default.stage_config("data")  # a run without it keeps its data-stage fingerprint
    on = load_pipeline_config(fast=True, overrides={"robot": "real", "domain": RANGE})
    assert on.distill.domain == DynamicsRange(joint_damping=(0.005, 0.03), torque_scale=(0.9, 1.1))
    assert on.stage_config("data")["domain"] == {"joint_damping": (0.005, 0.03), "torque_scale": (0.9, 1.1)}
    assert on.stage_config("ilqr_x01") == load_pipeline_config(fast=True, overrides={"robot": "real"}).stage_config("ilqr_x01")
    with pytest.raises(ValueError, match="domain.joint_damping"):
        load_pipeline_config(fast=True, overrides={"domain": {"joint_damping": [0.03, 0.005]}})
    with pytest.raises(ValueError, match="domain.torque_scale"):
        load_pipeline_config(fast=True, overrides={"domain": {"torque_scale": [0.1, 1.0]}})
    # the optimiser's drawn samples: absent from a default teacher's fingerprint, in a set one's
    assert "domain" not in default.stage_config("ilqr_x01")["simulator"]
    teachers = load_pipeline_config(fast=True, overrides={"optimize": {"simulator": {"domain": {"joint_damping": [0.005, 0.03]}}}})
    assert teachers.stage_config("ilqr_x02")["simulator"]["domain"]["joint_damping"] == (0.005, 0.03)
    with pytest.raises(ValueError, match="domain.joint_damping"):
        load_pipeline_config(fast=True, overrides={"optimize": {"simulator": {"domain": {"joint_damping": [0.03, 0.005]}}}})


def test_the_pipeline_command_refuses_a_bad_domain(capsys):
    from hopper_learning.cli.pipeline import main

    assert main(["--out", "/nonexistent/never", "--domain", "[0.005, 0.03]"]) == 2
    assert "--domain" in capsys.readouterr().err


def test_the_optimisers_samples_span_the_damping_range_and_run_on_their_robots(tmp_path):
    """``optimize: {simulator: {domain}}``: an iteration's n samples each on a robot from its own n-th of
    the range, the draw in its bag and fixed by the run's seed; the same noise on the nominal robot differs."""
    from hopper_learning.loop.optimize import load_config, optimize

    def run(name: str, domain: dict | None, seed: int = 0):
        cfg = load_config(None, {"simulator": {"robot": "real", "domain": domain},
                                 "run": {"iterations": 1, "eval_samples": 0, "seed": seed}})
        optimize(cfg, tmp_path / name, progress=False)
        return [read_rollout_bag(p) for p in sorted((tmp_path / name / "bags" / "iter_001").iterdir())]

    drawn, again, nominal = run("a", {"joint_damping": [0.005, 0.03]}), run("b", {"joint_damping": [0.005, 0.03]}), run("off", None)
    dampings = [r.metadata["robot_draw"]["joint_damping"] for r in drawn]
    assert len(dampings) == 5
    for i, pair in enumerate(dampings):  # stratified: sample i in the i-th fifth, hip and knee apart
        assert all(0.005 + 0.005 * i <= d <= 0.005 + 0.005 * (i + 1) for d in pair) and pair[0] != pair[1]
    assert dampings == [r.metadata["robot_draw"]["joint_damping"] for r in again]
    assert all(np.array_equal(a.states, b.states) for a, b in zip(drawn, again))
    assert all("robot_draw" not in r.metadata for r in nominal)
    # the initial PD hold swings the leg down: a light joint moves otherwise than the nominal 0.05
    assert all(not np.allclose(a.states, b.states) for a, b in zip(drawn, nominal))
    other = run("seed1", {"joint_damping": [0.005, 0.03]}, seed=1)
    assert [r.metadata["robot_draw"]["joint_damping"] for r in other] != dampings
