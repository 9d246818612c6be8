"""The numpy policies: the structured output u = k + K (x - x_hat) for every kind."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.policy.base import PolicyError
from hopper_common.policy.networks import FeedbackNetPolicy, TorqueNetPolicy
from hopper_common.policy.pd_hop import PdHopParameters, PdHopPolicy
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.robot import REAL, SIM
from hopper_common.state import CONTACT, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, initial_state


def random_mlp(rng: np.random.Generator, sizes: list[int]) -> tuple[list, list, np.ndarray, np.ndarray]:
    weights = [rng.normal(scale=0.5, size=(sizes[i + 1], sizes[i])) for i in range(len(sizes) - 1)]
    biases = [rng.normal(scale=0.1, size=sizes[i + 1]) for i in range(len(sizes) - 1)]
    return weights, biases, rng.normal(size=7), rng.uniform(0.5, 2.0, size=7)


def reference_mlp(x, weights, biases, mean, std):
    """The textbook forward pass, written independently of the policy's in-place version."""
    h = (x - mean) / std
    for w, b in zip(weights[:-1], biases[:-1]):
        z = w @ h + b
        h = np.where(z > 0, z, np.exp(z) - 1.0)
    return weights[-1] @ h + biases[-1]


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    x = rng.normal(size=(n, 7))
    x[:, CONTACT] = rng.integers(0, 2, n)
    return x


def held(policy, u: np.ndarray) -> np.ndarray:
    return np.clip(u, -policy.torque_limit, policy.torque_limit)


def test_feedback_net_layout_and_structured_action() -> None:
    rng = np.random.default_rng(1)
    w, b, mean, std = random_mlp(rng, [7, 10, 10, 10, 23])
    policy = FeedbackNetPolicy(w, b, mean, std)
    for x in random_states(rng, 20):
        y = reference_mlp(x, w, b, mean, std)
        terms = policy.output(x)
        np.testing.assert_allclose(terms.k, y[0:2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(terms.K, y[2:16].reshape(2, 7), rtol=0, atol=1e-12)
        np.testing.assert_allclose(terms.x_desired, y[16:23], rtol=0, atol=1e-12)
        np.testing.assert_allclose(terms.u, held(policy, y[0:2] + y[2:16].reshape(2, 7) @ (x - y[16:23])),
                                   rtol=0, atol=1e-12)
        assert terms.covariance is None


def test_single_and_batch_agree_and_outputs_are_owned_copies() -> None:
    rng = np.random.default_rng(2)
    policy = FeedbackNetPolicy(*random_mlp(rng, [7, 10, 10, 10, 23]))
    xs = random_states(rng, 30)
    batch = policy.outputs(xs)
    first = policy.output(xs[0])
    kept = first.u.copy(), first.K.copy()
    for i, x in enumerate(xs):
        t = policy.output(x)
        np.testing.assert_allclose(t.u, batch.u[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.K, batch.K[i], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(first.u, kept[0])  # later calls did not overwrite it
    np.testing.assert_array_equal(first.K, kept[1])


def test_torque_net_reports_identity_terms() -> None:
    rng = np.random.default_rng(3)
    w, b, mean, std = random_mlp(rng, [7, 10, 10, 10, 2])
    policy = TorqueNetPolicy(w, b, mean, std, robot="real")
    x = random_states(rng, 1)[0]
    t = policy.output(x)
    np.testing.assert_allclose(t.u, held(policy, reference_mlp(x, w, b, mean, std)), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t.k, t.u)
    np.testing.assert_array_equal(t.K, np.zeros((2, 7)))
    np.testing.assert_array_equal(t.x_desired, x)
    assert policy.torque_limit == pytest.approx(REAL.nominal_torque_limit)


def test_bad_networks_and_states_are_rejected() -> None:
    rng = np.random.default_rng(4)
    w, b, mean, std = random_mlp(rng, [7, 10, 10, 10, 23])
    with pytest.raises(PolicyError, match=r"layer 1 weight has shape \(10, 9\), expected \(n, 10\)"):
        FeedbackNetPolicy([w[0], rng.normal(size=(10, 9)), w[2], w[3]], b, mean, std)
    with pytest.raises(PolicyError, match="feedback_net must have 23 outputs, last layer has 2"):
        FeedbackNetPolicy(*random_mlp(rng, [7, 10, 2]))
    with pytest.raises(PolicyError, match="input_std must be positive"):
        FeedbackNetPolicy(w, b, mean, np.zeros(7))
    bad = [a.copy() for a in w]
    bad[2][0, 0] = np.inf
    with pytest.raises(PolicyError, match=r"layer 2 weight has a non-finite entry at index \(0, 0\)"):
        FeedbackNetPolicy(bad, b, mean, std)
    with pytest.raises(PolicyError, match="activation 'softsign'"):
        FeedbackNetPolicy(w, b, mean, std, activation="softsign")
    with pytest.raises(PolicyError, match=r"torque_limit 2.0 must be in \(0, 1.3\]"):
        FeedbackNetPolicy(w, b, mean, std, torque_limit=2.0)
    policy = FeedbackNetPolicy(w, b, mean, std)
    with pytest.raises(PolicyError, match=r"state has shape \(6,\), expected \(7,\)"):
        policy.output(np.zeros(6))


def _tvlg(rng: np.random.Generator, T: int = 5, **kw) -> TvlgPolicy:
    a = rng.normal(size=(T, 2, 2))
    return TvlgPolicy(rng.normal(size=(T, 2)), rng.normal(size=(T, 2, 7)), rng.normal(size=(T, 7)),
                      a @ np.swapaxes(a, 1, 2), **kw)


def test_tvlg_steps_through_time_and_resets() -> None:
    rng = np.random.default_rng(5)
    policy = _tvlg(rng)
    xs = random_states(rng, 7)
    answers = [policy.output(x) for x in xs]
    assert policy.step == 7 and policy.finished
    for t, (x, terms) in enumerate(zip(xs, answers)):
        i = min(t, 4)  # hold_last beyond the horizon
        np.testing.assert_array_equal(terms.k, policy.k[i])
        np.testing.assert_allclose(terms.u, held(policy, policy.k[i] + policy.K[i] @ (x - policy.x_hat[i])),
                                   rtol=0, atol=1e-12)
        np.testing.assert_array_equal(terms.covariance, policy.sigma[i])
    batch = policy.outputs(xs)
    np.testing.assert_allclose(batch.u, np.array([a.u for a in answers]), rtol=0, atol=1e-12)
    policy.reset()
    assert policy.step == 0
    np.testing.assert_array_equal(policy.output(xs[0]).u, answers[0].u)


def test_every_policy_holds_its_mean_within_its_torque_limit() -> None:
    """Section II-C: the means stay within 90 % of the max torque (the policies' default limit), the
    rest is left for exploration noise; the terms are reported as computed. Batch and single agree."""
    rng = np.random.default_rng(11)
    xs = random_states(rng, 200) * 3.0
    w, b, mean, std = random_mlp(rng, [7, 10, 10, 10, 23])
    policies = [FeedbackNetPolicy(w, b, mean, std),
                TorqueNetPolicy(*random_mlp(rng, [7, 10, 10, 10, 2]), robot="real", torque_limit=0.4),
                _tvlg(rng)]
    policies[1].weights[-1] *= 3
    for policy in policies:
        limit = policy.torque_limit
        assert limit == pytest.approx(SIM.nominal_torque_limit if policy.robot == "sim" else 0.4)
        if isinstance(policy, TvlgPolicy):
            policy.k[:] *= 3
            steps = np.arange(len(xs)) % policy.horizon
            single = [policy.output_at(x, int(t)) for x, t in zip(xs, steps)]
            batch = policy.outputs(xs, steps)
            raw = np.array([policy.mean(int(t), x) for x, t in zip(xs, steps)])  # the optimiser's: unclipped
        else:
            single = [policy.output(x) for x in xs]
            batch = policy.outputs(xs)
            raw = np.array([s.k + s.K @ (x - s.x_desired) for s, x in zip(single, xs)])
            if isinstance(policy, TorqueNetPolicy):
                raw = policy.forward(xs)
        u = np.array([s.u for s in single])
        assert np.abs(raw).max() > limit and (np.abs(raw) < limit).any(), policy.kind  # both sides were met
        np.testing.assert_allclose(u, np.clip(raw, -limit, limit), rtol=0, atol=1e-12, err_msg=policy.kind)
        np.testing.assert_allclose(batch.u, u, rtol=0, atol=1e-12, err_msg=policy.kind)


def test_tvlg_zero_torque_beyond_horizon_and_validation() -> None:
    rng = np.random.default_rng(6)
    policy = _tvlg(rng, T=3, beyond_horizon="zero_torque")
    x = random_states(rng, 1)[0]
    assert np.any(policy.output_at(x, 2).u != 0)
    np.testing.assert_array_equal(policy.output_at(x, 3).u, np.zeros(2))
    np.testing.assert_array_equal(policy.outputs(np.stack([x] * 5)).u[3:], np.zeros((2, 2)))
    with pytest.raises(PolicyError, match=r"K has shape \(3, 7, 2\)"):
        TvlgPolicy(policy.k, np.zeros((3, 7, 2)), policy.x_hat, policy.sigma)
    bad_sigma = policy.sigma.copy()
    bad_sigma[1] = -np.eye(2)
    with pytest.raises(PolicyError, match="not positive semi-definite at step 1"):
        TvlgPolicy(policy.k, policy.K, policy.x_hat, bad_sigma)
    with pytest.raises(PolicyError, match="beyond_horizon 'wrap'"):
        TvlgPolicy(policy.k, policy.K, policy.x_hat, policy.sigma, beyond_horizon="wrap")


def test_pd_hop_crouches_in_flight_and_stretches_on_contact() -> None:
    policy = PdHopPolicy.for_robot(SIM)
    limit = SIM.nominal_torque_limit
    assert policy.torque_limit == pytest.approx(limit)

    crouched = initial_state(1)  # in the air at hip 1.3, knee 2.3: the flight target itself
    np.testing.assert_allclose(policy.output(crouched).u, [0.0, 0.0], atol=1e-12)

    stretched = crouched.copy()
    stretched[PHI_H], stretched[PHI_K] = 0.2, 0.3  # in the air, leg stretched: bend it (positive)
    u = policy.output(stretched).u
    assert u[0] > 0 and u[1] > 0

    landed = crouched.copy()
    landed[CONTACT] = 1.0  # touch-down while crouched: push hard toward hip 0 / knee 0
    terms = policy.output(landed)
    np.testing.assert_allclose(terms.u, [-limit, -limit])
    np.testing.assert_allclose(terms.x_desired[[PHI_H, PHI_K, PHI_H_DOT, PHI_K_DOT]], 0.0)

    moving = crouched.copy()
    moving[PHI_K_DOT] = 10.0  # flight damping opposes the knee rate
    assert policy.output(moving).u[1] < 0


def test_pd_hop_torques_are_finite_and_limited_everywhere() -> None:
    rng = np.random.default_rng(7)
    policy = PdHopPolicy(PdHopParameters(flight_kp=(3.0, 1.0)), robot="real")
    xs = random_states(rng, 500) * np.array([0.2, 2.0, 3.0, 50.0, 3.0, 200.0, 1.0])
    batch = policy.outputs(xs)
    assert np.all(np.isfinite(batch.u))
    assert np.max(np.abs(batch.u)) <= REAL.nominal_torque_limit + 1e-15
    for i in range(0, 500, 50):
        np.testing.assert_allclose(policy.output(xs[i]).u, batch.u[i], rtol=0, atol=1e-12)
    with pytest.raises(PolicyError, match="must be non-negative"):
        PdHopParameters.from_dict({"stance_kp": [-1.0, 1.0]})
    with pytest.raises(PolicyError, match=r"unknown pd_hop parameter\(s\) \['gain'\]"):
        PdHopParameters.from_dict({"gain": [1.0, 1.0]})
