"""DAgger: the members' own rollouts in the simulator, labelled with their teachers' clock-step terms."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from hopper_common.state import initial_state
from hopper_learning.distill.dagger import DaggerConfig, member_rollouts
from hopper_learning.distill.data import DistillDataset, concatenate
from hopper_learning.distill.label_alignment import TeacherTerms, teacher_terms
from hopper_learning.distill.networks import FeedbackNet, to_policy
from hopper_learning.distill.selection import SelectionConfig
from hopper_learning.distill.train_config import NetTraining, TrainConfig
from hopper_learning.distill.training import train_policies

STEPS = 30


def _teacher(x0: int, seed: int) -> TeacherTerms:
    rng = np.random.default_rng(seed)
    start = initial_state(x0)
    return TeacherTerms(start, rng.normal(scale=0.2, size=(STEPS, 2)), rng.normal(scale=0.5, size=(STEPS, 2, 7)),
                        start + rng.normal(scale=0.01, size=(STEPS, 7)))


def _teacher_data(teachers: list[TeacherTerms], per_teacher: int = 3, seed: int = 0) -> DistillDataset:
    """Rollouts of each teacher: states near its nominal, every state labelled with its step's terms."""
    rng = np.random.default_rng(seed)
    parts: dict[str, list[np.ndarray]] = {n: [] for n in ("states", "k", "K", "x_hat", "rollout")}
    for j, t in enumerate(teachers):
        for r in range(per_teacher):
            x = t.x_hat + rng.normal(scale=0.02, size=t.x_hat.shape)
            x[0] = t.start
            x[:, 6] = t.start[6]
            parts["states"].append(x)
            parts["k"].append(t.k)
            parts["K"].append(t.K)
            parts["x_hat"].append(t.x_hat)
            parts["rollout"].append(np.full(STEPS, j * per_teacher + r))
    a = {n: np.concatenate(v) for n, v in parts.items()}
    g = a["k"] + np.einsum("nij,nj->ni", a["K"], a["states"] - a["x_hat"])
    n = len(teachers) * per_teacher
    return DistillDataset(a["states"], g, a["k"], a["K"], a["x_hat"], a["rollout"].astype(np.int64),
                          tuple(f"r{i}" for i in range(n)), (), (0.0,) * n)


def _member(seed: int):
    torch.manual_seed(seed)
    net = FeedbackNet((10, 10, 10), "elu", torch.float64)
    return to_policy(net, "sim")


def test_teachers_are_read_from_the_labels_with_their_start_states() -> None:
    teachers = [_teacher(1, 0), _teacher(2, 1)]
    found = teacher_terms(_teacher_data(teachers))
    assert len(found) == 2
    for want, got in zip(teachers, found):
        np.testing.assert_array_equal(got.start, want.start)
        np.testing.assert_array_equal(got.k, want.k)
        np.testing.assert_array_equal(got.K, want.K)
        np.testing.assert_array_equal(got.x_hat, want.x_hat)


def test_member_states_get_the_teachers_terms_of_their_clock_step() -> None:
    teachers = [_teacher(1, 0), _teacher(2, 1)]
    config = DaggerConfig(rounds=1, betas=(0.0, 0.1), rollouts=2)
    data = member_rollouts([_member(0), _member(1)], teachers, config, seed=3, round_index=0)
    # 2 members x 2 teachers x (1 noise-free + 2 noisy) rollouts
    assert data.num_rollouts == len(data.sources) == 12
    assert data.noise_levels == (0.0, 0.1, 0.1) * 4
    for i in range(12):
        rows = np.flatnonzero(data.rollout == i)
        teacher = teachers[(i // 3) % 2]
        n = len(rows)
        assert 1 <= n <= STEPS
        np.testing.assert_array_equal(data.states[rows[0]], teacher.start)  # each run starts at its teacher's x0
        np.testing.assert_array_equal(data.k[rows], teacher.k[:n])
        np.testing.assert_array_equal(data.K[rows], teacher.K[:n])
        np.testing.assert_array_equal(data.x_hat[rows], teacher.x_hat[:n])
    np.testing.assert_allclose(data.g, data.k + np.einsum("nij,nj->ni", data.K, data.states - data.x_hat), atol=1e-12)
    # the noise-free rollout of a member is the same whatever the seed; the noisy ones are not
    other = member_rollouts([_member(0), _member(1)], teachers, config, seed=4, round_index=0)
    first = lambda d, i: d.states[d.rollout == i]  # noqa: E731
    np.testing.assert_array_equal(first(data, 0), first(other, 0))
    assert not np.array_equal(first(data, 1), first(other, 1))


def test_rounds_take_their_batches_from_the_schedule() -> None:
    assert DaggerConfig().round_starts(20000) == []
    assert DaggerConfig(rounds=2, batches_per_round=4000).round_starts(20000) == [12000, 16000]
    with pytest.raises(ValueError, match="do not fit in 8000 batches"):
        DaggerConfig(rounds=2, batches_per_round=4000).round_starts(8000)
    with pytest.raises(ValueError, match="dagger.rollouts"):
        DaggerConfig(rounds=1, rollouts=-1)
    with pytest.raises(ValueError, match="do not fit"):
        TrainConfig(dagger=DaggerConfig(rounds=3, batches_per_round=10000))


def test_concatenated_rollouts_keep_their_own_numbers() -> None:
    a = _teacher_data([_teacher(1, 0)], per_teacher=2)
    b = _teacher_data([_teacher(2, 1)], per_teacher=3)
    c = concatenate(a, b)
    assert c.sources == a.sources + b.sources and len(c) == len(a) + len(b)
    np.testing.assert_array_equal(c.rollout, np.concatenate([a.rollout, b.rollout + 2]))
    np.testing.assert_array_equal(c.states[c.rollout == 3], b.states[b.rollout == 1])


def test_training_with_dagger_adds_the_members_rollouts_and_is_seeded(tmp_path: Path) -> None:
    data = _teacher_data([_teacher(1, 0), _teacher(2, 1)], per_teacher=3)
    dagger = DaggerConfig(rounds=2, batches_per_round=20, betas=(0.0, 0.1), rollouts=1)
    config = TrainConfig(torque_net=NetTraining(1e-3, 60, 64, 2), feedback_net=NetTraining(1e-3, 60, 64, 2),
                         eval_every=20, selection=SelectionConfig(duration_s=0.2), dagger=dagger)
    report = train_policies(data, config, tmp_path / "a", kinds=("feedback_net",), progress=False)
    metrics = json.loads(report.files["metrics"].read_text())["feedback_net"]
    added = metrics["dagger"]["samples_added"]
    assert metrics["dagger"]["rounds"] == 2 and metrics["dagger"]["teachers"] == 2
    # 2 members x 2 teachers x 2 rollouts per round, each up to the teachers' 30 steps
    assert all(8 <= n <= 8 * STEPS for n in added)
    assert metrics["train"]["samples"] == report.metrics["samples"]["train"] + sum(added)
    again = train_policies(data, config, tmp_path / "b", kinds=("feedback_net",), progress=False)
    assert json.loads(again.files["metrics"].read_text())["feedback_net"]["train"] == metrics["train"]
