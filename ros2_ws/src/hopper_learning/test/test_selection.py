"""Selection keeps the member that hops: real nets, real simulator rollouts."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from hopper_common.policy_file import load_policy
from hopper_learning.networks import FeedbackNet, to_policy
from hopper_learning.selection import SelectionConfig, best, validate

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
    assert set(reports[1]["phvs"]) == {"x0^1 beta 0", "x0^1 beta 0.1", "x0^2 beta 0", "x0^2 beta 0.1"}
    # Same seed, same noise: the reports do not depend on who else is validated.
    assert validate([hopper], config, seed=0)[0] == reports[1]


@pytest.mark.parametrize("bad, message", [
    (dict(x0=(3,)), "selection.x0"),
    (dict(betas=(-0.1,)), "selection.betas"),
    (dict(rollouts=0), "rollouts >= 1"),
    (dict(duration_s=0.0), "duration_s > 0"),
])
def test_bad_selection_config_is_named(bad: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SelectionConfig(**bad)
