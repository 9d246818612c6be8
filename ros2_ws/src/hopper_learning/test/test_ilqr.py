import logging

import numpy as np

from hopper_common.policy.tvlg import TvlgPolicy
from hopper_learning.dynamics.linear_gaussian import LinearGaussianDynamics
from hopper_learning.traj_opt.cost import CostExpansion
from hopper_learning.traj_opt.ilqr import ILQRConfig, ilqr_update, linear_forward, policy_kl, state_marginals
from hopper_learning.traj_opt.riccati import QuadraticTerms, backward_pass

N_X, N_U = 7, 2


def random_dynamics(rng, T, noise=1e-4, offset=0.0):
    A = np.eye(N_X) + 0.1 * rng.normal(size=(T, N_X, N_X))
    B = 0.5 * rng.normal(size=(T, N_X, N_U))
    return LinearGaussianDynamics(
        Fxu=np.concatenate([A, B], axis=2), fc=offset * rng.normal(size=(T, N_X)),
        F=np.broadcast_to(noise * np.eye(N_X), (T, N_X, N_X)).copy(),
        x0_mean=rng.normal(size=N_X), x0_cov=1e-4 * np.eye(N_X),
    )


def quadratic_cost(rng, T):
    M = rng.normal(size=(N_X, N_X))
    Q = M @ M.T / N_X
    R = 0.5 * np.eye(N_U)
    C = np.zeros((T, N_X + N_U, N_X + N_U))
    C[:, :N_X, :N_X] = Q
    C[:, N_X:, N_X:] = R
    return Q, R, C


def riccati_gains(A, B, Q, R):
    """Textbook finite-horizon discrete Riccati recursion with zero terminal cost."""
    T = A.shape[0]
    P = np.zeros((N_X, N_X))
    gains = np.zeros((T, N_U, N_X))
    for t in range(T - 1, -1, -1):
        gains[t] = -np.linalg.solve(R + B[t].T @ P @ B[t], B[t].T @ P @ A[t])
        P = Q + A[t].T @ P @ A[t] + A[t].T @ P @ B[t] @ gains[t]
        P = 0.5 * (P + P.T)
    return gains


def test_backward_pass_equals_exact_lqr():
    rng = np.random.default_rng(0)
    T = 30
    dyn = random_dynamics(rng, T)
    Q, R, C = quadratic_cost(rng, T)
    terms = QuadraticTerms(C, np.zeros((T, N_X + N_U)))
    x_bar, u_bar = np.zeros((T + 1, N_X)), np.zeros((T, N_U))
    bp = backward_pass(dyn, x_bar, u_bar, terms, None, torque_limit=1e9)
    assert bp.ok
    assert np.allclose(bp.K, riccati_gains(dyn.A, dyn.B, Q, R), atol=1e-8)
    assert np.allclose(bp.k, 0.0)


def test_affine_problem_about_a_nominal_matches_direct_qp_solution():
    """Open-loop optimum of the stacked QP (eliminating states) equals the iLQR mean trajectory."""
    rng = np.random.default_rng(1)
    T = 12
    dyn = random_dynamics(rng, T, offset=0.3)
    Q, R, C = quadratic_cost(rng, T)
    target = rng.normal(size=N_X)
    x_bar = rng.normal(size=(T + 1, N_X))  # an arbitrary nominal, not a trajectory of the model
    u_bar = rng.normal(size=(T, N_U))
    c = np.concatenate([(x_bar[:-1] - target) @ Q, u_bar @ R], axis=1)  # gradient of the cost at the nominal
    bp = backward_pass(dyn, x_bar, u_bar, QuadraticTerms(C, c), None, torque_limit=1e9)
    x_hat, u_hat = linear_forward(dyn, x_bar, u_bar, bp.K, bp.k, torque_limit=1e9)
    # Direct solution: x = Sx x0 + Su u + s, minimise sum (x_t - target)^T Q (x_t - target)/2 + u^T R u/2.
    Su = np.zeros((T, N_X, T * N_U))
    base = np.zeros((T, N_X))
    x, G = dyn.x0_mean.copy(), np.zeros((N_X, T * N_U))
    for t in range(T):
        base[t], Su[t] = x, G
        x = dyn.A[t] @ x + dyn.fc[t]
        G = dyn.A[t] @ G
        G[:, t * N_U:(t + 1) * N_U] += dyn.B[t]
    H = np.kron(np.eye(T), R) + sum(Su[t].T @ Q @ Su[t] for t in range(T))
    g = sum(Su[t].T @ Q @ (base[t] - target) for t in range(T))
    u_opt = -np.linalg.solve(H, g).reshape(T, N_U)
    assert np.allclose(u_hat, u_opt, atol=1e-7)


def test_box_constraints_clamp_and_zero_gain_rows():
    rng = np.random.default_rng(2)
    T = 15
    dyn = random_dynamics(rng, T)
    _, _, C = quadratic_cost(rng, T)
    c = np.zeros((T, N_X + N_U))
    c[:, N_X] = -5.0  # a strong pull on the first torque
    bp = backward_pass(dyn, np.zeros((T + 1, N_X)), np.zeros((T, N_U)), QuadraticTerms(C, c), None, torque_limit=0.3)
    assert bp.ok
    assert np.all(np.abs(bp.k) <= 0.3 + 1e-12)
    assert bp.clamped.any()
    assert np.all(bp.K[bp.clamped] == 0.0)
    assert np.all(np.isclose(np.abs(bp.k[bp.clamped]), 0.3))


def test_unconstrained_clamped_gains_change_only_the_clamped_rows():
    """clamped_gains: unconstrained gives a clamped control the gain it would have off the limit; the
    feedforward, the free rows and the value recursion (hence every earlier step) stay Tassa's."""
    rng = np.random.default_rng(2)
    T = 15
    dyn = random_dynamics(rng, T)
    _, _, C = quadratic_cost(rng, T)
    c = np.zeros((T, N_X + N_U))
    c[:, N_X] = -5.0
    args = (dyn, np.zeros((T + 1, N_X)), np.zeros((T, N_U)), QuadraticTerms(C, c), None, 0.3)
    zero = backward_pass(*args)
    extended = backward_pass(*args, clamped_gains="unconstrained")
    assert extended.ok and np.array_equal(extended.clamped, zero.clamped) and zero.clamped.any()
    np.testing.assert_array_equal(extended.k, zero.k)
    free = ~zero.clamped
    np.testing.assert_array_equal(extended.K[free], zero.K[free])
    # every clamped step but the last (V = 0 there and the cost has no cross term: Q_ux = 0) gets a gain
    assert np.all(np.abs(extended.K[:-1][zero.clamped[:-1]]).max(axis=-1) > 0.1)


def test_cost_switch_resets_value_function():
    rng = np.random.default_rng(3)
    T, switch = 20, 9
    dyn = random_dynamics(rng, T)
    _, _, C = quadratic_cost(rng, T)
    c = rng.normal(size=(T, N_X + N_U))
    c2 = c.copy()
    c2[switch + 1:] *= -3.0  # a different cost after the switch
    reset = np.zeros(T, dtype=bool)
    reset[switch] = True
    x_bar, u_bar = np.zeros((T + 1, N_X)), np.zeros((T, N_U))
    a = backward_pass(dyn, x_bar, u_bar, QuadraticTerms(C, c), reset, 1e9)
    b = backward_pass(dyn, x_bar, u_bar, QuadraticTerms(C, c2), reset, 1e9)
    assert np.allclose(a.K[: switch + 1], b.K[: switch + 1]) and np.allclose(a.k[: switch + 1], b.k[: switch + 1])
    assert not np.allclose(a.k[switch + 1:], b.k[switch + 1:])
    # The step before the switch acts as a last step: only its own cost matters (V_{t+1} = 0).
    H = C[switch, N_X:, N_X:]
    assert np.allclose(a.k[switch], -np.linalg.solve(H, c[switch, N_X:]))
    no_reset_a = backward_pass(dyn, x_bar, u_bar, QuadraticTerms(C, c), None, 1e9)
    no_reset_b = backward_pass(dyn, x_bar, u_bar, QuadraticTerms(C, c2), None, 1e9)
    assert not np.allclose(no_reset_a.k[: switch + 1], no_reset_b.k[: switch + 1])


def expansion_from(C, c):
    T = C.shape[0]
    return CostExpansion(
        l=np.zeros(T), lx=c[:, :N_X], lu=c[:, N_X:], lxx=C[:, :N_X, :N_X], luu=C[:, N_X:, N_X:],
        lux=C[:, N_X:, :N_X], jump=np.zeros(T, bool), switch_after=np.zeros(T, bool),
    )


def old_policy(rng, T, dyn):
    K = 0.05 * rng.normal(size=(T, N_U, N_X))
    return TvlgPolicy(k=0.1 * rng.normal(size=(T, N_U)), K=K, x_hat=np.tile(dyn.x0_mean, (T, 1)),
                      sigma=np.broadcast_to(0.01 * np.eye(N_U), (T, N_U, N_U)).copy())


def nominal(dyn, policy):
    K, k = policy.absolute_gains()
    mu, _ = state_marginals(dyn, K, k, policy.sigma)
    x_last = dyn.Fxu[-1] @ np.concatenate([mu[-1], K[-1] @ mu[-1] + k[-1]]) + dyn.fc[-1]
    return np.vstack([mu, x_last])


def trust_region_problem(seed, T):
    """A random KL-step problem: dynamics, a cost with a linear term, an old policy and its nominal."""
    rng = np.random.default_rng(seed)
    dyn = random_dynamics(rng, T, noise=1e-3)
    _, _, C = quadratic_cost(rng, T)
    c = 3.0 * rng.normal(size=(T, N_X + N_U))
    p_old = old_policy(rng, T, dyn)
    return rng, dyn, expansion_from(C, c), p_old, nominal(dyn, p_old)


def test_kl_bound_holds_after_eta_search_and_matches_monte_carlo():
    T = 25
    rng, dyn, expansion, p_old, x_bar = trust_region_problem(4, T)
    config = ILQRConfig(kl_epsilon=0.5, kl_per_step=False, torque_limit=1.17)
    result = ilqr_update(dyn, x_bar, expansion, p_old, config, eta_init=1.0)
    assert result.converged and not result.retreated
    assert (1 - config.kl_tolerance) * 0.5 <= result.kl <= 0.5
    assert np.allclose(result.policy.sigma, 0.01 * np.eye(2))
    assert np.all(np.abs(result.policy.k) <= 1.17 + 1e-12)
    # Independent check: E_{tau ~ p_old}[log p_old(u|x) - log p_new(u|x)] by sampling the model.
    n = 20000
    x = rng.multivariate_normal(dyn.x0_mean, dyn.x0_cov, size=n)
    Ko, ko = p_old.absolute_gains()
    Kn, kn = result.policy.absolute_gains()
    total = np.zeros(n)
    for t in range(T):
        u = x @ Ko[t].T + ko[t] + 0.1 * rng.normal(size=(n, N_U))
        r_old = u - (x @ Ko[t].T + ko[t])
        r_new = u - (x @ Kn[t].T + kn[t])
        total += 0.5 * (np.sum(r_new**2, 1) - np.sum(r_old**2, 1)) / 0.01
        x = np.concatenate([x, u], 1) @ dyn.Fxu[t].T + dyn.fc[t] + rng.multivariate_normal(np.zeros(N_X), dyn.F[t], size=n)
    assert abs(total.mean() - result.kl) < 0.05 * result.kl
    # A tighter trust region gives a larger eta and a smaller step.
    tight = ilqr_update(dyn, x_bar, expansion, p_old, ILQRConfig(kl_epsilon=0.05, kl_per_step=False, torque_limit=1.17))
    per_step = ilqr_update(dyn, x_bar, expansion, p_old, ILQRConfig(kl_epsilon=0.02, torque_limit=1.17))
    assert (1 - config.kl_tolerance) * 0.02 * T <= per_step.kl <= 0.02 * T
    assert tight.kl <= 0.05 and tight.eta > result.eta


def test_policy_kl_of_identical_policies_is_zero():
    rng = np.random.default_rng(5)
    T = 5
    dyn = random_dynamics(rng, T)
    p = old_policy(rng, T, dyn)
    K, k = p.absolute_gains()
    mu, S = state_marginals(dyn, K, k, p.sigma)
    assert np.allclose(policy_kl(mu, S, (K, k, p.sigma), (K, k, p.sigma)), 0.0)


def test_non_pd_cost_raises_eta_instead_of_crashing():
    rng = np.random.default_rng(6)
    T = 10
    dyn = random_dynamics(rng, T)
    _, _, C = quadratic_cost(rng, T)
    C[:, N_X:, N_X:] = -50.0 * np.eye(N_U)  # concave in u: Q_uu is not PD for small eta
    c = rng.normal(size=(T, N_X + N_U))
    p_old = old_policy(rng, T, dyn)
    result = ilqr_update(dyn, nominal(dyn, p_old), expansion_from(C, c), p_old, ILQRConfig(kl_per_step=False), eta_init=1e-3)
    assert result.converged and result.kl <= 0.5
    assert result.eta > 50.0 / 100.0  # Q_uu = -50/eta + 100 (old-policy precision) must be PD


def test_nan_dynamics_retreat_to_old_policy_with_a_log_line(caplog):
    rng = np.random.default_rng(7)
    T = 8
    dyn = random_dynamics(rng, T)
    Fxu = dyn.Fxu.copy()
    Fxu[3, 2, 1] = np.nan
    bad = LinearGaussianDynamics(Fxu, dyn.fc, dyn.F, dyn.x0_mean, dyn.x0_cov)
    _, _, C = quadratic_cost(rng, T)
    p_old = old_policy(rng, T, dyn)
    with caplog.at_level(logging.WARNING, logger="hopper_learning.traj_opt.ilqr"):
        result = ilqr_update(bad, np.zeros((T + 1, N_X)), expansion_from(C, np.zeros((T, 9))), p_old, ILQRConfig())
    assert result.retreated and not result.converged
    assert np.array_equal(result.policy.k, p_old.k) and np.array_equal(result.policy.K, p_old.K)
    assert "keeping the old policy" in caplog.text


def test_steps_past_the_optimised_horizon_keep_the_old_policy():
    rng = np.random.default_rng(8)
    T_full, T = 20, 12
    dyn = random_dynamics(rng, T)
    _, _, C = quadratic_cost(rng, T)
    p_old = old_policy(rng, T_full, dyn)
    result = ilqr_update(dyn, nominal(dyn, TvlgPolicy(p_old.k[:T], p_old.K[:T], p_old.x_hat[:T], p_old.sigma[:T])),
                         expansion_from(C, rng.normal(size=(T, 9))), p_old, ILQRConfig())
    assert result.policy.horizon == T_full
    assert np.array_equal(result.policy.k[T:], p_old.k[T:])
    assert not np.allclose(result.policy.k[:T], p_old.k[:T])


def test_old_policy_beyond_the_torque_limit_still_gets_a_trust_region_step():
    rng = np.random.default_rng(9)
    T = 15
    dyn = random_dynamics(rng, T)
    _, _, C = quadratic_cost(rng, T)
    p_old = old_policy(rng, T, dyn)
    p_old.k[:] = 2.0  # mean far beyond the 1.17 N m nominal limit
    p_old.K[:] = 0.0  # (clamped controls lose their feedback rows, which would cost KL of its own)
    x_bar = nominal(dyn, p_old)
    result = ilqr_update(dyn, x_bar, expansion_from(C, rng.normal(size=(T, 9))), p_old, ILQRConfig(kl_epsilon=0.01))
    assert result.converged and not result.retreated
    assert result.kl <= 0.01 * T
    assert np.all(np.abs(result.policy.k) <= 1.17 + 1e-12)


def test_anchor_at_the_old_policy_is_the_plain_update_and_another_anchor_pulls_the_step_to_it():
    T = 20
    rng, dyn, expansion, p_old, x_bar = trust_region_problem(11, T)
    config = ILQRConfig(kl_epsilon=0.05, torque_limit=1.17)
    plain = ilqr_update(dyn, x_bar, expansion, p_old, config)
    own = ilqr_update(dyn, x_bar, expansion, p_old, config, anchor=p_old.absolute_gains())
    assert np.array_equal(own.policy.k, plain.policy.k) and np.array_equal(own.policy.K, plain.policy.K)
    # Centred elsewhere, the update lands within the bound of that anchor, far from the old policy.
    K_a = p_old.absolute_gains()[0] + 0.05 * rng.normal(size=(T, N_U, N_X))
    k_a = p_old.absolute_gains()[1] + 0.2 * rng.normal(size=(T, N_U))
    pulled = ilqr_update(dyn, x_bar, expansion, p_old, config, anchor=(K_a, k_a))
    assert pulled.converged and pulled.kl <= 0.05 * T
    K_old, k_old = p_old.absolute_gains()
    mu, _ = state_marginals(dyn, K_old, k_old, p_old.sigma)
    Kn, kn = pulled.policy.absolute_gains()
    to_anchor = np.abs(np.einsum("tij,tj->ti", Kn - K_a, mu) + kn - k_a).mean()
    to_old = np.abs(np.einsum("tij,tj->ti", Kn - K_old, mu) + kn - k_old).mean()
    assert to_anchor < 0.5 * to_old
