from pathlib import Path

import numpy as np
import pytest

from hopper_common.state import CONTACT
from hopper_learning.evaluation import load_any_policy
from hopper_learning.loop.gps import anchor_of, linearized_policy

BUNDLED = Path(__file__).resolve().parents[2] / "hopper_controller" / "policies" / "default_feedback.policy.safetensors"


class AffinePolicy:
    """u = clip(G x + g) for every state: its linearisation is G, g wherever it does not clip."""

    def __init__(self, G, g, limit):
        self.G, self.g, self.limit = G, g, limit

    def outputs(self, states):
        class Terms:
            pass
        terms = Terms()
        terms.u = np.clip(states @ self.G.T + self.g, -self.limit, self.limit)
        return terms


def test_linearisation_recovers_an_affine_policy_and_zeroes_the_contact_and_clamped_columns():
    rng = np.random.default_rng(0)
    G = 0.1 * rng.normal(size=(2, 7))
    policy = AffinePolicy(G, np.array([0.05, -0.02]), limit=1.17)
    x = 0.5 * rng.normal(size=(6, 7))
    K, k = linearized_policy(policy, x)
    expected = G.copy()
    expected[:, CONTACT] = 0.0
    assert np.allclose(K, expected[None], atol=1e-8)
    assert np.allclose(np.einsum("tij,tj->ti", K, x) + k, policy.outputs(x).u, atol=1e-12)
    clamped = AffinePolicy(G, np.array([5.0, 0.0]), limit=1.17)  # the hip output held at its limit
    K, _ = linearized_policy(clamped, x)
    assert np.allclose(K[:, 0], 0.0) and np.allclose(K[:, 1], expected[1], atol=1e-8)


def test_a_network_is_linearised_at_the_contact_flag_its_samples_agree_on():
    net = load_any_policy(BUNDLED)
    rng = np.random.default_rng(1)
    x = np.tile([0.15, 0.3, 1.2, 0.5, 2.0, -0.5, 0.0], (4, 1)) + 0.05 * rng.normal(size=(4, 7))
    x[:, CONTACT] = [0.2, 0.6, 1.0, 0.0]  # a sample mean's flag: the share of samples in contact
    K, k = anchor_of(net)(x)
    rounded = x.copy()
    rounded[:, CONTACT] = [0.0, 1.0, 1.0, 0.0]
    K_r, k_r = linearized_policy(net, rounded)
    assert np.array_equal(K, K_r) and np.array_equal(k, k_r)
    # the linear model reproduces the net's own held mean at each state, and its gains are the net's slope
    assert np.allclose(np.einsum("tij,tj->ti", K, rounded) + k, net.outputs(rounded).u, atol=1e-9)
    dx = np.zeros(7)
    dx[1] = 1e-3
    slope = (net.outputs(rounded + dx).u - net.outputs(rounded - dx).u) / 2e-3
    assert np.allclose(K[:, :, 1], slope, atol=1e-3)


def test_bad_states_are_refused():
    policy = AffinePolicy(np.zeros((2, 7)), np.zeros(2), 1.0)
    with pytest.raises(ValueError, match="finite"):
        linearized_policy(policy, np.full((3, 7), np.nan))


def test_a_teacher_reoptimised_against_the_net_moves_towards_it_and_the_control_does_not():
    from hopper_common.state import initial_state
    from hopper_learning.loop.gps import reoptimize
    from hopper_learning.loop.optimize import initial_policy, load_config

    config = load_config(overrides={"run": {"samples": 3}})
    teacher = initial_policy(config, initial_state(1))
    net = load_any_policy(BUNDLED)
    anchored, rows = reoptimize(teacher, config, 1, 1, net, seed=3)
    control, control_rows = reoptimize(teacher, config, 1, 1, None, seed=3)
    assert len(rows) == 1 and np.isfinite(rows[0]["phvs_eval"]) and rows[0]["kl"] <= config.ilqr.kl_epsilon * rows[0]["horizon"] + 1e-9
    # along the teacher's own noise-free nominal, the anchored teacher's mean is nearer the net's
    x = initial_state(1)[None]
    gap = {}
    for name, policy in (("anchored", anchored), ("control", control)):
        gap[name] = float(np.abs(policy.output_at(x[0], 0).u - net.outputs(x).u[0]).sum())
    assert gap["anchored"] < gap["control"]
