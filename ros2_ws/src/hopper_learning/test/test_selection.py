"""Selection keeps the member that hops: real nets, real simulator rollouts."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
import torch

from hopper_common.policy.file import load_policy
from hopper_learning.distill.networks import FeedbackNet, to_policy
from hopper_learning.distill.selection import SelectionConfig, best, validate
from hopper_learning.evaluation import GroundRange

BUNDLED = Path(__file__).resolve().parents[2] / "hopper_controller" / "policies" / "default_feedback.policy.safetensors"


def test_the_hopping_net_beats_an_untrained_one_whatever_the_order() -> None:
    torch.manual_seed(0)
    untrained = to_policy(FeedbackNet())
    hopper = load_policy(BUNDLED)
    config = SelectionConfig(duration_s=1.5)
    reports = validate([untrained, hopper], config, seed=0)
    assert best(reports) == 1
    assert reports[1]["score"] > 0.1 > reports[0]["score"]
    assert reports[1]["hops_mean"] >= 3
    assert set(reports[1]["phvs"]) == {"x0^1 beta 0", "x0^1 beta 0.1", "x0^2 beta 0", "x0^2 beta 0.1",
                                       "terrain height 0.25 slope 15 deg", "terrain height 0 slope 30 deg"}
    # Same seed, same noise: the reports do not depend on who else is validated, or where.
    assert validate([hopper], config, seed=0)[0] == reports[1]
    from hopper_learning.workers import process_pool

    with process_pool(2) as pool:
        assert validate([untrained, hopper], config, seed=0, executor=pool) == reports


@pytest.mark.parametrize("bad, message", [
    (dict(x0=(3,)), "selection.x0"),
    (dict(betas=(-0.1,)), "selection.betas"),
    (dict(rollouts=0), "rollouts >= 1"),
    (dict(duration_s=0.0), "duration_s > 0"),
    (dict(duration_s=1.0, start_window_s=1.5), "start_window_s"),
    (dict(start_window_s=0.0), "start_window_s"),
    (dict(joint_damping=()), "selection.joint_damping"),
    (dict(joint_damping=(0.01, -0.01)), "selection.joint_damping"),
])
def test_bad_selection_config_is_named(bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SelectionConfig(**bad)


def test_terrain_cells_add_rollouts_on_changing_ground_and_leave_the_flat_cells_alone() -> None:
    hopper = load_policy(BUNDLED)
    flat = SelectionConfig(duration_s=1.5, terrain=())
    rough = SelectionConfig(duration_s=1.5, terrain=(GroundRange(0.25, 15.0),))
    flat_report, rough_report = validate([hopper], flat, seed=0)[0], validate([hopper], rough, seed=0)[0]
    # The flat cells are the same rollouts with or without terrain cells (own generator keys).
    assert {k: v for k, v in rough_report["phvs"].items() if not k.startswith("terrain")} == flat_report["phvs"]
    assert rough_report["phvs"]["terrain height 0.25 slope 15 deg"] > 0.1  # the bundled net hops on it


@pytest.mark.parametrize("bad", [(1.5, 10.0), (0.2, 85.0), (-0.1, 0.0), (float("nan"), 10.0)])
def test_bad_ground_range_is_named(bad: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match=r"terrain.max_(height_fraction|slope_deg) must be in"):
        GroundRange(*bad)


def test_start_window_scores_the_first_seconds_of_the_same_rollouts() -> None:
    hopper = load_policy(BUNDLED)
    plain = SelectionConfig(duration_s=1.5, terrain=(GroundRange(0.0, 30.0),))
    whole, start = (validate([hopper], replace(plain, start_window_s=w), seed=0)[0] for w in (1.5, 0.5))
    base = validate([hopper], plain, seed=0)[0]
    flat_cells = [k for k in base["phvs"] if k.startswith("x0^")]
    for cell in flat_cells:
        # a window as long as the rollout is the rollout; the terrain cells get no window
        assert whole["phvs"][f"{cell}, first 1.5 s"] == pytest.approx(base["phvs"][cell], rel=1e-12)
        assert start["phvs"][cell] == base["phvs"][cell]
        assert start["phvs"][f"{cell}, first 0.5 s"] != base["phvs"][cell]
    assert len(start["phvs"]) == len(base["phvs"]) + len(flat_cells)
    assert base["score"] != start["score"]


def test_listed_dampings_run_every_cell_on_each_robot_and_the_worst_robot_scores() -> None:
    """A listed damping equal to the robot's own gives the nominal robot's rollouts; another gives a robot
    that hops differently; the score is the worst robot's."""
    from hopper_common.robot import robot_parameters

    hopper = load_policy(BUNDLED)
    nominal = SelectionConfig(duration_s=1.5, terrain=(GroundRange(0.0, 30.0),))
    own = robot_parameters("sim").joint_damping[0]
    base = validate([hopper], nominal, seed=0)[0]
    heavy = validate([hopper], replace(nominal, joint_damping=(0.3,)), seed=0)[0]
    both = validate([hopper], replace(nominal, joint_damping=(own, 0.3)), seed=0)[0]
    suffix = f" on damping {own:g}"
    assert {k.removesuffix(suffix): v for k, v in both["phvs"].items() if k.endswith(suffix)} == base["phvs"]
    assert {k: v for k, v in both["phvs"].items() if k.endswith(" on damping 0.3")} == heavy["phvs"]
    assert len(both["phvs"]) == 2 * len(base["phvs"])
    assert heavy["score"] != base["score"]  # the damping reached the simulator
    assert both["score"] == min(base["score"], heavy["score"])
