"""KL-constrained iLQR on fitted linear-Gaussian dynamics (paper Section III).

The backward pass ``eq:q_xut`` ... ``eq:v_xuxut`` is :mod:`hopper_learning.traj_opt.riccati`. The trust region of "Parameter choices
for unstable tasks": the cost is augmented to l/eta - log p_old(u|x), and eta is searched in log
space until the trajectory KL  D_KL(p_old || p_new) <= epsilon (0.5), the KL summed over time under
p_old's state marginals in the fitted dynamics, as in guided policy search -- and, as GPS does
(``kl_step *= T``), epsilon is per time step by default: the sum is bounded by epsilon * T
(``kl_per_step: false`` bounds the sum by epsilon itself). The new policy's
covariance is fixed (0.01 I), not Q_uu^{-1}.

Failure handling (never raise on numerical trouble): a non-PD Q_uu adds mu I and restarts the pass
(mu grows by 10 up to ``mu_max``), a pass that still fails or yields non-finite values counts as
"eta too small" and eta grows; a search that cannot meet the constraint logs a warning and returns
the old policy unchanged (the most conservative choice, KL 0).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.robot import SIM
from hopper_common.state import ACTION_DIM, STATE_DIM
from hopper_learning.dynamics.linear_gaussian import XU_DIM, LinearGaussianDynamics
from hopper_learning.traj_opt.cost import CostExpansion
from hopper_learning.traj_opt.riccati import backward_pass, cost_terms, neg_log_policy_terms

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

LOG = logging.getLogger(__name__)


@dataclass(frozen=True)
class ILQRConfig:
    kl_epsilon: float = 0.5
    # GPS convention (TrajOptLQR: ``kl_step *= T`` unless constraints are per step): epsilon bounds
    # the KL per time step, i.e. the summed trajectory KL is bounded by epsilon * T.
    kl_per_step: bool = True
    kl_tolerance: float = 0.1  # accept KL in [(1 - tol) eps, eps]
    eta_min: float = 1e-8
    eta_max: float = 1e16
    max_eta_iterations: int = 40
    policy_sigma: float = 0.01  # new policy covariance sigma * I
    # |nominal torque| bound, 90 % of max; rounded to the 1.17 config/optimize.yaml has always said
    # (0.9 * 1.3 is 1.1700000000000002 in floating point).
    torque_limit: float = round(SIM.nominal_torque_limit, 12)
    mu_init: float = 0.0  # Q_uu regularisation of the first try; failures raise it to >= 1e-6, x10
    mu_max: float = 1e10
    reset_at_switch: bool = True
    # Trust-region size over the iterations: "fixed" keeps epsilon (the paper); "gps" scales it by
    # a multiplier adapted to the predicted vs actual cost improvement (:mod:`hopper_learning.traj_opt.step_size`).
    step_adaptation: str = "gps"
    min_step_mult: float = 0.01
    max_step_mult: float = 10.0
    # Gain rows of controls the box QP clamps at the limit: "zero" (Tassa et al., the paper);
    # "unconstrained": the rows of -Q_uu^-1 Q_ux, so a state that asks for less than the limit gets
    # less (the executed mean is clipped). The value recursion keeps Tassa's rows either way.
    clamped_gains: str = "zero"

    def __post_init__(self) -> None:
        if self.clamped_gains not in ("zero", "unconstrained"):
            raise ValueError(f"clamped_gains must be 'zero' or 'unconstrained', got {self.clamped_gains!r}")
        if self.step_adaptation not in ("fixed", "gps"):
            raise ValueError(f"step_adaptation must be 'fixed' or 'gps', got {self.step_adaptation!r}")
        if not 0 < self.min_step_mult <= 1.0 <= self.max_step_mult:
            raise ValueError(f"need 0 < min_step_mult <= 1 <= max_step_mult, got {self.min_step_mult}, {self.max_step_mult}")
        if not self.kl_epsilon > 0:
            raise ValueError(f"kl_epsilon must be positive, got {self.kl_epsilon}")
        if not 0 < self.eta_min < self.eta_max:
            raise ValueError(f"need 0 < eta_min < eta_max, got {self.eta_min}, {self.eta_max}")
        if not self.policy_sigma > 0:
            raise ValueError(f"policy_sigma must be positive, got {self.policy_sigma}")
        if not self.torque_limit > 0:
            raise ValueError(f"torque_limit must be positive, got {self.torque_limit}")


def linear_forward(
    dynamics: LinearGaussianDynamics,
    x_bar: FloatArray,
    u_bar: FloatArray,
    K: FloatArray,
    k: FloatArray,
    torque_limit: float,
) -> tuple[FloatArray, FloatArray]:
    """Shooting phase on the linear model: states (T+1, 7), mean actions (T, 2) clipped to the limit."""
    T = dynamics.horizon
    x_hat = np.empty((T + 1, STATE_DIM))
    u_hat = np.empty((T, ACTION_DIM))
    x_hat[0] = dynamics.x0_mean
    for t in range(T):
        u_hat[t] = np.clip(u_bar[t] + k[t] + K[t] @ (x_hat[t] - x_bar[t]), -torque_limit, torque_limit)
        x_hat[t + 1] = dynamics.Fxu[t, :, :STATE_DIM] @ x_hat[t] + dynamics.Fxu[t, :, STATE_DIM:] @ u_hat[t] + dynamics.fc[t]
    return x_hat, u_hat


def state_marginals(
    dynamics: LinearGaussianDynamics, K_abs: FloatArray, k_abs: FloatArray, sigma: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Gaussian state marginals (T, 7), (T, 7, 7) of u ~ N(K x + k, sigma) in the dynamics."""
    T = dynamics.horizon
    n = STATE_DIM
    mu = np.empty((T, STATE_DIM))
    S = np.empty((T, STATE_DIM, STATE_DIM))
    m_t, S_t = dynamics.x0_mean.copy(), dynamics.x0_cov.copy()
    # The joint (x, u) moments are assembled in place: np.block's and np.concatenate's Python
    # overhead was most of this function's time (6.2 -> 2.5 ms at T = 100). Same values, same layout.
    mean_xu = np.empty(XU_DIM)
    cov_xu = np.empty((XU_DIM, XU_DIM))
    for t in range(T):
        mu[t], S[t] = m_t, S_t
        if t == T - 1:
            break
        Kt = K_abs[t]
        mean_xu[:n] = m_t
        mean_xu[n:] = Kt @ m_t + k_abs[t]
        SK = S_t @ Kt.T
        cov_xu[:n, :n] = S_t
        cov_xu[:n, n:] = SK
        cov_xu[n:, :n] = SK.T
        cov_xu[n:, n:] = Kt @ SK + sigma[t]
        F = dynamics.Fxu[t]
        m_t = F @ mean_xu + dynamics.fc[t]
        S_t = F @ cov_xu @ F.T + dynamics.F[t]
        S_t = 0.5 * (S_t + S_t.T)
    return mu, S


def policy_kl(
    mu: FloatArray,
    S: FloatArray,
    p: tuple[FloatArray, FloatArray, FloatArray],
    q: tuple[FloatArray, FloatArray, FloatArray],
) -> FloatArray:
    """Per-step E_{x ~ N(mu_t, S_t)} KL(p(u|x) || q(u|x)) for (K, k, sigma) linear-Gaussian policies.

    Summed over t with p's state marginals it is the KL between the trajectory distributions of p
    and q under the same dynamics.
    """
    Kp, kp, Sp = p
    Kq, kq, Sq = q
    Pq = np.linalg.inv(Sq)
    dK = Kp - Kq
    dm = np.einsum("tij,tj->ti", dK, mu) + kp - kq
    _, logdet_p = np.linalg.slogdet(Sp)
    _, logdet_q = np.linalg.slogdet(Sq)
    trace = np.einsum("tij,tji->t", Pq, Sp)
    mahal = np.einsum("ti,tij,tj->t", dm, Pq, dm)
    spread = np.einsum("tai,tab,tbj,tji->t", dK, Pq, dK, S)
    return 0.5 * (trace - ACTION_DIM + logdet_q - logdet_p + mahal + spread)


def expected_cost(dynamics: LinearGaussianDynamics, policy: TvlgPolicy, cost_fn) -> float:
    """Cost of the mean trajectory of ``policy`` in ``dynamics`` over the dynamics' horizon.

    ``cost_fn(x, u)`` gives per-step costs for (T, 7) states and (T, 2) actions.
    """
    T = dynamics.horizon
    K, k = policy.absolute_gains()
    mu, _ = state_marginals(dynamics, K[:T], k[:T], policy.sigma[:T])
    u = np.einsum("tij,tj->ti", K[:T], mu) + k[:T]
    return float(np.sum(cost_fn(mu, u)))


def nominal_actions(policy: TvlgPolicy, x_bar: FloatArray, torque_limit: float) -> FloatArray:
    """The old policy's mean along the nominal states, clipped to the nominal torque limit.

    The cost expansion passed to :func:`ilqr_update` must be taken at (x_bar[:-1], these actions).
    """
    T = x_bar.shape[0] - 1
    K, k = policy.absolute_gains()
    return np.clip(np.einsum("tij,tj->ti", K[:T], x_bar[:-1]) + k[:T], -torque_limit, torque_limit)


@dataclass
class ILQRResult:
    policy: TvlgPolicy
    eta: float
    kl: float
    converged: bool  # the KL constraint is met by the returned policy
    retreated: bool  # the search failed and the old policy was returned
    n_backward_passes: int
    n_clamped: int  # clamped (step, control) pairs of the returned update
    message: str
    x_hat: FloatArray = field(repr=False)  # mean states (T_opt+1, 7) the linear model predicts for the new policy
    predicted_cost: float = float("nan")


def ilqr_update(
    dynamics: LinearGaussianDynamics,
    x_bar: FloatArray,
    expansion: CostExpansion,
    old_policy: TvlgPolicy,
    config: ILQRConfig = ILQRConfig(),
    eta_init: float = 1.0,
    cost_fn=None,
    anchor: tuple[FloatArray, FloatArray] | None = None,
) -> ILQRResult:
    """One KL-constrained iLQR step over the first ``dynamics.horizon`` steps of ``old_policy``.

    ``x_bar`` (T+1, 7) is the nominal (e.g. the sample mean); ``expansion`` the cost expansion at
    (x_bar, u_bar) with the cost modes chosen by the caller. Steps past the optimised horizon keep
    the old policy. ``cost_fn(x, u)`` (optional) scores the predicted mean trajectory.

    ``anchor`` (K (T, 7->2), k (T, 2) of u = K x + k, covariance ``policy_sigma`` I): centre the trust
    region on this linear-Gaussian policy instead of ``old_policy``, the C-step of mirror-descent guided
    policy search (Montgomery & Levine 2016) with the anchor a network's linearisation along x_bar:
    the teacher improves its cost while staying within epsilon of what the network does. The KL is
    still taken under the old policy's state marginals, where the samples and the fit are.
    """
    T = _checked_horizon(dynamics, x_bar, expansion, old_policy)
    K_all, _ = old_policy.absolute_gains()
    u_bar = nominal_actions(old_policy, x_bar, config.torque_limit)
    # The trust region is centred on the old policy as it can be executed: its feedforward at the
    # nominal clipped to the torque limit (identical where the limit is not active). Otherwise
    # a nominal beyond the limit puts p_old out of reach of every feasible policy and no eta,
    # however large, satisfies the KL bound.
    K_old, S_old = K_all[:T], old_policy.sigma[:T]
    k_old = u_bar - np.einsum("tij,tj->ti", K_old, x_bar[:-1])
    base = cost_terms(expansion)
    mu_old, S_marg = state_marginals(dynamics, K_old, k_old, S_old)
    sigma_new = config.policy_sigma * np.broadcast_to(np.eye(ACTION_DIM), (T, ACTION_DIM, ACTION_DIM))
    if anchor is not None:
        K_old, k_old, S_old = (*_checked_anchor(anchor, T), sigma_new)
    kl_terms = neg_log_policy_terms(K_old, k_old, S_old, x_bar[:-1], u_bar)
    reset = expansion.switch_after if config.reset_at_switch else None
    eps = config.kl_epsilon * (T if config.kl_per_step else 1.0)

    n_passes = 0
    k_warm: FloatArray | None = None

    def solve(eta: float):
        nonlocal n_passes, k_warm
        n_passes += 1
        terms = base.scaled(1.0 / eta) + kl_terms
        bp = backward_pass(dynamics, x_bar, u_bar, terms, reset, config.torque_limit, config.mu_init, config.mu_max, k_warm,
                           config.clamped_gains)
        if not bp.ok:
            return None, math.inf, bp.message
        # eq:ilqr_policy with alpha = 1: k_t = u_bar_t + du_t about x_hat_t = x_bar_t (the nominal the
        # backward pass linearised about). The box QP keeps k inside the nominal torque limit.
        k_abs = u_bar + bp.k - np.einsum("tij,tj->ti", bp.K, x_bar[:-1])
        kl = float(np.sum(policy_kl(mu_old, S_marg, (K_old, k_old, S_old), (bp.K, k_abs, sigma_new))))
        if not math.isfinite(kl):
            return None, math.inf, "non-finite KL"
        k_warm = bp.k
        return bp, kl, ""

    best, lo, hi, last_message = _search_eta(solve, eta_init, eps, config)

    if best is None:
        return _retreat(old_policy, config, eps, lo, hi, n_passes, last_message, mu_old)
    eta, kl, bp = best
    # The mean trajectory the model predicts with the mean action held to the nominal limit, as
    # the rollouts execute it (Section II-C).
    x_pred, u_pred = linear_forward(dynamics, x_bar, u_bar, bp.K, bp.k, config.torque_limit)
    policy = _policy_about_prediction(old_policy, bp.K, x_pred, u_pred, sigma_new)
    predicted = float(np.sum(cost_fn(x_pred[:-1], u_pred))) if cost_fn is not None else float("nan")
    return ILQRResult(
        policy=policy, eta=eta, kl=kl, converged=True, retreated=False, n_backward_passes=n_passes,
        n_clamped=int(bp.clamped.sum()), message=f"KL {kl:.3g} at eta {eta:.3g} ({n_passes} passes)",
        x_hat=x_pred, predicted_cost=predicted,
    )


def _retreat(old_policy: TvlgPolicy, config: ILQRConfig, eps: float, lo: float, hi: float, n_passes: int,
             last_message: str, mu_old: FloatArray) -> ILQRResult:
    """The old policy unchanged (KL 0, the most conservative choice) when no eta met the constraint."""
    message = (
        f"eta search could not meet KL <= {eps:g} within eta <= {hi:.3g} after {n_passes} backward passes "
        f"({last_message}); keeping the old policy"
    )
    LOG.warning(message)
    return ILQRResult(
        policy=old_policy.copy(), eta=config.eta_max if lo >= config.eta_max else lo, kl=0.0,
        converged=False, retreated=True, n_backward_passes=n_passes, n_clamped=0,
        message=message, x_hat=mu_old,
    )


def _checked_horizon(dynamics: LinearGaussianDynamics, x_bar: FloatArray, expansion: CostExpansion,
                     old_policy: TvlgPolicy) -> int:
    """The optimised horizon T; ValueError when the policy, nominal or cost do not cover it."""
    T = dynamics.horizon
    if old_policy.horizon < T:
        raise ValueError(f"policy horizon {old_policy.horizon} shorter than the dynamics horizon {T}")
    if x_bar.shape != (T + 1, STATE_DIM) or expansion.horizon != T:
        raise ValueError(f"nominal states {x_bar.shape} / cost horizon {expansion.horizon} do not match T={T}")
    return T


def _checked_anchor(anchor: tuple[FloatArray, FloatArray], T: int) -> tuple[FloatArray, FloatArray]:
    """The anchor's gains (T, 2, 7) and offsets (T, 2) as float arrays; ValueError on other shapes."""
    K_anchor, k_anchor = (np.asarray(a, dtype=float) for a in anchor)
    if K_anchor.shape != (T, ACTION_DIM, STATE_DIM) or k_anchor.shape != (T, ACTION_DIM):
        raise ValueError(f"anchor gains {K_anchor.shape} / offsets {k_anchor.shape} do not match T={T}")
    return K_anchor, k_anchor


def _search_eta(solve, eta_init: float, eps: float, config: ILQRConfig):
    """The smallest dual variable eta whose update meets KL <= eps (eq. ``eq:ilqr_kl``'s constraint),
    by a bracketing search in log space; returns (best (eta, kl, solution) or None, lo, hi, last message)."""
    lo, hi = config.eta_min, config.eta_max  # lo: known (or assumed) too aggressive, hi: known safe
    eta = float(np.clip(eta_init, config.eta_min, config.eta_max))
    best = None  # (eta, kl, solution) with the smallest feasible eta
    last_message = ""
    for _ in range(config.max_eta_iterations):
        solution, kl, message = solve(eta)
        if solution is None or kl > eps:
            last_message = message or f"KL {kl:.3g} > {eps:g} at eta {eta:.3g}"
            lo = eta
            if eta >= config.eta_max * (1 - 1e-12):
                break
        else:
            hi = eta
            best = (eta, kl, solution)
            if kl >= (1.0 - config.kl_tolerance) * eps or eta <= config.eta_min * (1 + 1e-12):
                break
        if hi / lo < 1.0 + 1e-3:
            break
        geometric = math.sqrt(lo * hi)
        # Move at most a factor of ten per evaluation, in log space, towards the bracket's middle.
        eta = min(geometric, 10.0 * lo) if eta == lo else max(geometric, 0.1 * hi)
        eta = float(np.clip(eta, config.eta_min, config.eta_max))
    return best, lo, hi, last_message


def _policy_about_prediction(old_policy: TvlgPolicy, K: FloatArray, x_pred: FloatArray, u_pred: FloatArray,
                             sigma_new: FloatArray) -> TvlgPolicy:
    """The updated policy written about the trajectory the model predicts for it; steps past the
    optimised horizon keep the old policy."""
    T = K.shape[0]
    k_new = old_policy.k.copy()
    K_new = old_policy.K.copy()
    x_hat_new = old_policy.x_hat.copy()
    sigma_all = old_policy.sigma.copy()
    # eq:ilqr_policy about "the new desired trajectory": x_hat_t is the mean state the fitted model
    # predicts for the new policy and k_t its (limited) action there, u = k_t + K_t (x - x_hat_t):
    # u_bar + du + K (x - x_bar) written about the trajectory it is expected to follow (the same
    # policy wherever the limit is not active), so the distillation labels (k, K, x_hat) of a state
    # are the policy's own nominal and k stays within the nominal torque limit.
    k_new[:T] = u_pred
    K_new[:T] = K
    x_hat_new[:T] = x_pred[:-1]
    sigma_all[:T] = sigma_new
    return TvlgPolicy(k=k_new, K=K_new, x_hat=x_hat_new, sigma=sigma_all, metadata=dict(old_policy.metadata),
                      robot=old_policy.robot, torque_limit=old_policy.torque_limit)
