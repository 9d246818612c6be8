"""KL-constrained iLQR on fitted linear-Gaussian dynamics (paper Section III).

Backward pass ``eq:q_xut`` ... ``eq:v_xuxut`` in deviation coordinates about a nominal trajectory
(x_bar, u_bar), control limits by the box QP of Tassa et al. 2014 (gain rows of clamped controls
zeroed), V/Q derivatives reset where the cost term switches. The trust region of "Parameter choices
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
from hopper_learning.traj_opt.box_qp import box_qp
from hopper_learning.traj_opt.cost import CostExpansion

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


@dataclass(frozen=True)
class QuadraticTerms:
    """Cost in deviation coordinates z = (dx, du) per step: 1/2 z^T C z + c^T z."""

    C: FloatArray  # (T, 9, 9)
    c: FloatArray  # (T, 9)

    def __add__(self, other: "QuadraticTerms") -> "QuadraticTerms":
        return QuadraticTerms(self.C + other.C, self.c + other.c)

    def scaled(self, factor: float) -> "QuadraticTerms":
        return QuadraticTerms(self.C * factor, self.c * factor)


def cost_terms(expansion: CostExpansion) -> QuadraticTerms:
    """The cost expansion (taken at the nominal) as QuadraticTerms."""
    T = expansion.horizon
    C = np.zeros((T, XU_DIM, XU_DIM))
    C[:, :STATE_DIM, :STATE_DIM] = expansion.lxx
    C[:, STATE_DIM:, STATE_DIM:] = expansion.luu
    C[:, STATE_DIM:, :STATE_DIM] = expansion.lux
    C[:, :STATE_DIM, STATE_DIM:] = np.swapaxes(expansion.lux, 1, 2)
    return QuadraticTerms(C, np.concatenate([expansion.lx, expansion.lu], axis=1))


def neg_log_policy_terms(
    K_abs: FloatArray, k_abs: FloatArray, sigma: FloatArray, x_bar: FloatArray, u_bar: FloatArray
) -> QuadraticTerms:
    """-log p_old(u_bar + du | x_bar + dx) up to a constant, for p_old(u|x) = N(K x + k, sigma)."""
    P = np.linalg.inv(sigma)  # (T, 2, 2)
    d = u_bar - (np.einsum("tij,tj->ti", K_abs, x_bar) + k_abs)  # nominal action minus old mean
    # residual r = du + d - K dx = G z + d with G = (-K, I)
    G = np.concatenate([-K_abs, np.broadcast_to(np.eye(ACTION_DIM), K_abs.shape[:1] + (ACTION_DIM, ACTION_DIM))], axis=2)
    C = np.einsum("tai,tab,tbj->tij", G, P, G)
    c = np.einsum("tai,tab,tb->ti", G, P, d)
    return QuadraticTerms(C, c)


@dataclass(frozen=True)
class BackwardPassResult:
    ok: bool
    K: FloatArray  # (T, 2, 7) feedback on x - x_bar
    k: FloatArray  # (T, 2) control change du at the nominal
    clamped: BoolArray  # (T, 2)
    mu: float
    message: str = ""


def backward_pass(
    dynamics: LinearGaussianDynamics,
    x_bar: FloatArray,
    u_bar: FloatArray,
    terms: QuadraticTerms,
    reset_after: BoolArray | None,
    torque_limit: float,
    mu_init: float = 0.0,
    mu_max: float = 1e10,
    k_warm: FloatArray | None = None,
    clamped_gains: str = "zero",
) -> BackwardPassResult:
    """Riccati recursion ``eq:q_xut``-``eq:v_xuxut`` with box-QP controls (Tassa et al. 2014).

    ``x_bar`` (T+1, 7) and ``u_bar`` (T, 2) are the nominal; the dynamics' offset from it
    (Fxu [x_bar; u_bar] + fc - x_bar_{t+1}) enters as the affine term. ``reset_after[t]`` zeroes
    V_{t+1} before Q_t is formed (cost switch). Returns ``ok=False`` instead of raising.
    ``clamped_gains`` (:class:`ILQRConfig`) sets the returned gain rows of clamped controls.
    """
    T = dynamics.horizon
    n, m = STATE_DIM, ACTION_DIM
    Fxu = dynamics.Fxu
    offset = np.einsum("tij,tj->ti", Fxu, np.concatenate([x_bar[:-1], u_bar], axis=1)) + dynamics.fc - x_bar[1:]
    reset = np.zeros(T, dtype=bool) if reset_after is None else np.asarray(reset_after, dtype=bool)
    lower = -torque_limit - u_bar
    upper = torque_limit - u_bar
    # The fast path's box test with its 1e-12 slack, formed once per pass rather than once per step.
    inside_lower = lower - 1e-12
    inside_upper = upper + 1e-12
    Fxu_T = np.swapaxes(Fxu, 1, 2)
    mu = mu_init
    eye_m = np.eye(m)
    while True:
        K = np.zeros((T, m, n))
        kff = np.zeros((T, m))
        clamped = np.zeros((T, m), dtype=bool)
        Vx = np.zeros(n)
        Vxx = np.zeros((n, n))
        failure = ""
        for t in range(T - 1, -1, -1):
            if reset[t]:
                Vx = np.zeros(n)
                Vxx = np.zeros((n, n))
            FT = Fxu_T[t]
            VF = Vxx @ Fxu[t]
            Qzz = terms.C[t] + FT @ VF
            Qz = terms.c[t] + FT @ (Vx + Vxx @ offset[t])
            Qxx = Qzz[:n, :n]
            Quu = Qzz[n:, n:]
            Qux = Qzz[n:, :n]
            Qx = Qz[:n]
            Qu = Qz[n:]
            Hreg = Quu + mu * eye_m
            # ndarray.all, not np.all: the same reduction without np.all's dispatch (2.7 -> 1.3 us on
            # a 9 x 9 mask), and an optimisation makes ~130k of these tests.
            if not (np.isfinite(Qzz).all() and np.isfinite(Qz).all()):
                failure = f"non-finite Q at step {t}"
                break
            controls = _step_controls(Hreg, Qu, Qux, lower[t], upper[t], inside_lower[t], inside_upper[t],
                                      None if k_warm is None else k_warm[t], t)
            if isinstance(controls, str):
                failure = controls
                break
            du, Kt, free, Hinv = controls
            K[t] = Kt
            if clamped_gains == "unconstrained" and not free.all():
                K[t][~free] = (-Hinv @ Qux)[~free]
            kff[t] = du
            clamped[t] = ~free
            KtQuu = Kt.T @ Quu
            Vx = Qx + KtQuu @ du + Kt.T @ Qu + Qux.T @ du
            Vxx = Qxx + KtQuu @ Kt + Kt.T @ Qux + Qux.T @ Kt
            Vxx = 0.5 * (Vxx + Vxx.T)
        if not failure and not (np.all(np.isfinite(K)) and np.all(np.isfinite(kff))):
            failure = "non-finite gains"
        if not failure:
            return BackwardPassResult(True, K, kff, clamped, mu)
        mu = max(10.0 * mu, 1e-6)
        if mu > mu_max:
            return BackwardPassResult(False, K, kff, clamped, mu, failure + f" (regularisation mu exceeded {mu_max:g})")


def _step_controls(
    Hreg: FloatArray, Qu: FloatArray, Qux: FloatArray, lower: FloatArray, upper: FloatArray,
    inside_lower: FloatArray, inside_upper: FloatArray, warm: FloatArray | None, t: int,
) -> tuple[FloatArray, FloatArray, BoolArray, FloatArray] | str:
    """Step ``t``'s control change du, gains and free mask (Tassa et al. 2014), with the 2x2 inverse of
    the regularised Q_uu; a string saying why where there is none."""
    m, n = Qux.shape
    # Fast path for the common case: the unconstrained minimiser lies inside the box.
    a, b, d = Hreg[0, 0], Hreg[0, 1], Hreg[1, 1]
    det = a * d - b * b
    if not (a > 0 and det > 0):
        return f"Q_uu not positive definite at step {t}"
    Hinv = np.array([[d, -b], [-b, a]]) / det
    du = -Hinv @ Qu
    if (du >= inside_lower).all() and (du <= inside_upper).all():
        return du.clip(lower, upper), -Hinv @ Qux, np.ones(m, dtype=bool), Hinv
    qp = box_qp(Hreg, Qu, lower, upper, x0=warm)
    if qp.status.value < 0:
        return f"box QP failed at step {t}: {qp.status.name}"
    free = qp.free
    Kt = np.zeros((m, n))
    if free.any():
        Kt[free] = -np.linalg.solve(Hreg[np.ix_(free, free)], Qux[free])
    return qp.x, Kt, free, Hinv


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
