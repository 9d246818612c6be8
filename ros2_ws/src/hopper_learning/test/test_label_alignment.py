"""Phase-aligned labels: a state gets the terms of the nominal step it is at, within the window."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_learning.distill_data import DistillDataset
from hopper_learning.label_alignment import align_labels

T = 60


def _policy(seed: int, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A time-indexed policy: random k_t, K_t and a nominal trajectory whose steps are all distinct."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)
    x_hat = np.zeros((T, 7))
    x_hat[:, 0] = 0.3 + 0.1 * np.sin(2 * np.pi * t / 30) + offset
    x_hat[:, 1] = np.cos(2 * np.pi * t / 30)
    x_hat[:, 2] = 0.02 * t  # monotonic: the nearest nominal step is unique
    x_hat[:, 4] = 1.0 + 0.01 * t
    x_hat[:, 6] = (t % 30) < 10
    return rng.normal(size=(T, 2)), rng.normal(size=(T, 2, 7)), x_hat


def _dataset(policies: list[tuple[np.ndarray, np.ndarray, np.ndarray]], states: list[np.ndarray]) -> DistillDataset:
    """Rollout i of policy i % len(policies) visits states[i]; labels are its own time steps (the paper's)."""
    parts = {"states": [], "g": [], "k": [], "K": [], "x_hat": [], "rollout": []}
    for i, x in enumerate(states):
        k, K, x_hat = (a[: len(x)] for a in policies[i % len(policies)])
        parts["states"].append(x)
        parts["g"].append(k + np.einsum("tij,tj->ti", K, x - x_hat))
        parts["k"].append(k)
        parts["K"].append(K)
        parts["x_hat"].append(x_hat)
        parts["rollout"].append(np.full(len(x), i))
    arrays = {n: np.concatenate(v) for n, v in parts.items()}
    return DistillDataset(**arrays, sources=tuple(f"r{i}" for i in range(len(states))))


def _delayed(x_hat: np.ndarray, delay: int) -> np.ndarray:
    """The nominal trajectory run ``delay`` steps late: x_s = x_hat_{s - delay} (x_hat_0 before)."""
    return x_hat[np.clip(np.arange(T) - delay, 0, None)]


def test_a_rollout_on_its_nominal_trajectory_keeps_the_papers_labels() -> None:
    policy = _policy(0)
    data = _dataset([policy], [policy[2].copy(), policy[2] + 1e-4])
    aligned, stats = align_labels(data, 15)
    np.testing.assert_array_equal(aligned.k, data.k)
    np.testing.assert_array_equal(aligned.K, data.K)
    np.testing.assert_array_equal(aligned.x_hat, data.x_hat)
    np.testing.assert_allclose(aligned.g, data.g)
    assert stats.relabelled_fraction == 0.0 and stats.policies == 1


def test_a_late_hop_is_labelled_with_the_steps_it_is_at() -> None:
    k, K, x_hat = policy = _policy(1)
    delay = 4
    x = _delayed(x_hat, delay)
    data = _dataset([policy], [x_hat.copy(), x])
    aligned, stats = align_labels(data, 15)
    late = aligned.rollout == 1
    s = np.arange(delay, T)
    np.testing.assert_array_equal(aligned.k[late][s], k[s - delay])
    np.testing.assert_array_equal(aligned.K[late][s], K[s - delay])
    np.testing.assert_array_equal(aligned.x_hat[late][s], x_hat[s - delay])
    # On the nominal state of the step it is labelled with, the command is that step's k.
    np.testing.assert_allclose(aligned.g[late][s], k[s - delay], atol=1e-12)
    # The paper's labels ask a different command for the same state.
    assert np.abs(data.g[data.rollout == 1][s] - k[s - delay]).max() > 0.1
    assert stats.relabelled_fraction == pytest.approx((T - 1) / (2 * T))  # all but its first step
    assert stats.mean_abs_shift > 0


def test_the_window_bounds_how_far_a_label_moves() -> None:
    policy = _policy(2)
    data = _dataset([policy], [_delayed(policy[2], 12)])
    aligned, _ = align_labels(data, 5)
    steps = [int(np.flatnonzero((policy[0] == row).all(axis=1))[0]) for row in aligned.k]
    shifts = np.array(steps) - np.arange(T)
    assert np.abs(shifts).max() == 5


def test_window_zero_gives_the_papers_labels() -> None:
    policy = _policy(3)
    data = _dataset([policy], [_delayed(policy[2], 3) + 0.01])
    aligned, stats = align_labels(data, 0)
    for name in ("k", "K", "x_hat", "g"):
        np.testing.assert_allclose(getattr(aligned, name), getattr(data, name), atol=1e-12)
    assert stats.relabelled_fraction == 0.0


def test_a_step_of_another_contact_phase_is_not_taken_when_one_of_the_same_is_in_the_window() -> None:
    k, K, x_hat = policy = _policy(4)
    x = x_hat.copy()
    # Step 10 is the first of flight (nominal contact 0); make it look like step 9's stance state but
    # keep the flight flag: the nearest state is step 9, the nearest of the same phase is step 10.
    x[10, :6] = x_hat[9, :6]
    data = _dataset([policy], [x])
    aligned, _ = align_labels(data, 15)
    assert x_hat[9, 6] == 1 and x_hat[10, 6] == 0
    np.testing.assert_array_equal(aligned.k[10], k[10])


def test_rollouts_are_aligned_to_their_own_policy_only() -> None:
    a, b = _policy(5), _policy(6, offset=0.001)  # b's nominal states lie next to a's
    data = _dataset([a, b], [_delayed(a[2], 2), _delayed(b[2], 2), a[2][:40].copy()])
    aligned, stats = align_labels(data, 15)
    assert stats.policies == 2  # the short rollout of a shares a's table
    for rollout, (k, _, _) in ((0, a), (1, b), (2, a)):
        rows = aligned.k[aligned.rollout == rollout]
        assert all((k == row).all(axis=1).any() for row in rows)


def test_a_negative_window_is_refused() -> None:
    policy = _policy(7)
    with pytest.raises(ValueError, match="window must be >= 0"):
        align_labels(_dataset([policy], [policy[2]]), -1)
