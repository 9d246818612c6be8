"""One control step: the structured policy terms, action noise Sigma = beta I, the safety gate."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.policy.networks import FeedbackNetPolicy, TorqueNetPolicy
from hopper_common.policy.pd_hop import PdHopPolicy
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.robot import SIM
from hopper_common.state import CONTACT, CONTROL_PERIOD_S, X0_1, X0_2
from hopper_controller.controller import PolicyController
from hopper_controller.safety import Mode, SafetyConfig, SafetySupervisor

PERIOD_NS = int(CONTROL_PERIOD_S * 1e9)


def feedback_net(seed: int = 0, scale: float = 0.5) -> FeedbackNetPolicy:
    rng = np.random.default_rng(seed)
    sizes = [7, 10, 10, 10, 23]
    weights = [rng.normal(scale=scale, size=(sizes[i + 1], sizes[i])) for i in range(4)]
    biases = [rng.normal(scale=0.1, size=sizes[i + 1]) for i in range(4)]
    return FeedbackNetPolicy(weights, biases, np.zeros(7), np.ones(7))


def controller(policy, *, beta=0.0, seed=0, max_torque=SIM.max_torque, autostart=True, **kw):
    sup = SafetySupervisor(SafetyConfig(max_torque, autostart=autostart, **kw))
    return PolicyController(policy, sup, beta=beta, rng=np.random.default_rng(seed))


def run(ctrl, states, t0=0.0):
    out = []
    for i, x in enumerate(states):
        t = t0 + i * CONTROL_PERIOD_S
        out.append(ctrl.step(np.asarray(x, float), 1_000_000_000 + int(round(t * 1e9)), t))
    return out


def test_feedback_terms_and_command_follow_the_structured_law():
    policy = feedback_net()
    ctrl = controller(policy, max_torque=1e9)  # no clamp: the command is the mean exactly
    rng = np.random.default_rng(3)
    states = X0_1 + 0.05 * rng.normal(size=(10, 7))
    states[:, CONTACT] = 0.0
    for x, step in zip(states, run(ctrl, states)):
        assert step.mode is Mode.RUNNING
        limit = policy.torque_limit  # the policy holds its mean there (hopper_common.policy)
        np.testing.assert_allclose(step.u_mean, np.clip(step.k + step.K @ (x - step.x_desired), -limit, limit), atol=1e-12)
        np.testing.assert_array_equal(step.command, step.u_mean)
        ref = policy.output(x)
        np.testing.assert_array_equal(step.K, ref.K)


def test_command_is_clamped_but_the_reported_mean_is_not():
    # the policy holds its own mean at its file's limit (1.17 N m); the supervisor's clamp (here a
    # lower 0.5 N m) acts on the command only, and the mean is reported as the policy gave it
    policy = feedback_net(scale=3.0)
    steps = run(controller(policy, max_torque=0.5), [X0_1, X0_2])
    assert any(np.any(np.abs(s.u_mean) > 0.5) for s in steps)
    for s in steps:
        assert np.all(np.abs(s.u_mean) <= policy.torque_limit)
        np.testing.assert_array_equal(s.command, np.clip(s.u_mean, -0.5, 0.5))


def test_action_noise_has_covariance_beta_identity_and_is_seeded():
    beta = 0.04
    policy = feedback_net()
    states = np.tile(X0_1, (4000, 1))
    a = run(controller(policy, beta=beta, seed=7, max_torque=1e9), states)
    b = run(controller(policy, beta=beta, seed=7, max_torque=1e9), states[:50])
    c = run(controller(policy, beta=beta, seed=8, max_torque=1e9), states[:50])
    noise = np.array([s.command - s.u_mean for s in a])
    cov = np.cov(noise.T)
    np.testing.assert_allclose(np.diag(cov), [beta, beta], rtol=0.1)
    assert abs(cov[0, 1]) < 0.1 * beta
    np.testing.assert_array_equal([s.command for s in a[:50]], [s.command for s in b])
    assert not np.allclose([s.command for s in a[:50]], [s.command for s in c])


def test_no_noise_and_no_torque_while_not_running():
    ctrl = controller(feedback_net(), beta=0.1, autostart=False)
    for s in run(ctrl, [X0_1] * 5):
        assert s.mode is Mode.IDLE and np.all(s.command == 0.0)
        assert np.any(s.u_mean != 0.0)  # the policy's answer is still reported


def test_invalid_state_gives_zero_terms_and_zero_torque():
    ctrl = controller(feedback_net())
    bad = X0_1.copy()
    bad[2] = np.nan
    first, second = run(ctrl, [X0_1, bad])
    assert first.mode is Mode.RUNNING
    assert not second.verdict.valid and np.all(second.command == 0.0)
    assert all(np.all(np.isfinite(a)) for a in (second.k, second.K, second.x_desired, second.u_mean))
    assert any("phi_h is nan" in r for r in second.verdict.reasons)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning", "ignore:invalid value:RuntimeWarning")
def test_non_finite_policy_output_faults_without_crashing():
    policy = feedback_net(scale=1e200)  # overflows to inf/nan
    steps = run(controller(policy), [X0_1, X0_2])
    for s in steps:
        assert np.all(s.command == 0.0) and s.policy_error == "policy output is not finite"
    assert steps[-1].mode is Mode.FAULT


def test_policy_exception_faults_without_crashing():
    ctrl = controller(TvlgPolicy(np.zeros((3, 2)), np.zeros((3, 2, 7)), np.zeros((3, 7)), np.zeros((3, 2, 2))))
    ctrl.policy.k = np.zeros((3, 5))  # corrupted in memory: the step must survive it
    step = run(ctrl, [X0_1])[0]
    assert np.all(step.command == 0.0) and "failed" in step.policy_error
    assert ctrl.supervisor.mode is Mode.FAULT


def test_tvlg_is_time_indexed_from_the_start_of_running():
    T = 4
    k = np.arange(T, dtype=float)[:, None] * np.array([[0.1, -0.1]])
    policy = TvlgPolicy(k, np.zeros((T, 2, 7)), np.zeros((T, 7)), np.zeros((T, 2, 2)))
    ctrl = controller(policy, autostart=False)
    idle = run(ctrl, [X0_1] * 3)
    assert all(np.allclose(s.u_mean, k[0]) for s in idle)  # idle does not advance time
    sup = ctrl.supervisor
    assert sup.arm(0.03).success and sup.start(0.03).success
    steps = run(ctrl, [X0_1] * 6, t0=0.04)
    # the first state once running is time 0, beyond the horizon the last step is held
    np.testing.assert_allclose([s.command for s in steps], k[[0, 1, 2, 3, 3, 3]])


def test_torque_net_and_pd_hop_report_consistent_terms():
    rng = np.random.default_rng(0)
    tn = TorqueNetPolicy([rng.normal(size=(10, 7)), rng.normal(size=(2, 10))], [np.zeros(10), np.zeros(2)],
                         np.zeros(7), np.ones(7))
    for x, s in zip([X0_1, X0_2], run(controller(tn, max_torque=1e9), [X0_1, X0_2])):
        np.testing.assert_allclose(s.u_mean, s.k + s.K @ (x - s.x_desired), atol=1e-12)
    pd = PdHopPolicy.for_robot(SIM)  # a bring-up script that saturates its own output
    for x, s in zip([X0_1, X0_2], run(controller(pd, max_torque=1e9), [X0_1, X0_2])):
        limit = SIM.nominal_torque_limit
        np.testing.assert_allclose(s.u_mean, np.clip(s.k + s.K @ (x - s.x_desired), -limit, limit), atol=1e-12)


def test_beta_must_be_a_variance_with_a_generator():
    sup = SafetySupervisor(SafetyConfig(1.0))
    with pytest.raises(ValueError, match="beta"):
        PolicyController(feedback_net(), sup, beta=-0.1, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="Generator"):
        PolicyController(feedback_net(), sup, beta=0.1)
