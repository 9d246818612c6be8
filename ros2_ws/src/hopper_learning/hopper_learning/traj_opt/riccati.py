"""The iLQR backward pass (paper Section III, ``eq:q_xut`` ... ``eq:v_xuxut``) in deviation coordinates
about a nominal trajectory (x_bar, u_bar): control limits by the box QP of Tassa et al. 2014 (gain rows
of clamped controls zeroed), V/Q derivatives reset where the cost term switches, and the quadratic
terms it is given (the cost's, and the trust region's -log p_old(u|x)). A non-PD Q_uu adds mu I and
restarts the pass (mu grows by 10 up to ``mu_max``); numerical trouble is returned, never raised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hopper_common.state import ACTION_DIM, STATE_DIM
from hopper_learning.dynamics.linear_gaussian import XU_DIM, LinearGaussianDynamics
from hopper_learning.traj_opt.box_qp import box_qp
from hopper_learning.traj_opt.cost import CostExpansion

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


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
