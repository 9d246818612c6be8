"""Box-constrained quadratic programme by projected Newton (Tassa, Mansard, Todorov, ICRA 2014,
"Control-limited differential dynamic programming", Algorithm 3).

    minimise  1/2 x^T H x + g^T x   subject to   lower <= x <= upper

The iLQR backward pass uses it for the control change du of every step (``x`` = du, bounds are the
torque limits minus the nominal torque); the returned ``free`` mask and Cholesky factor of H_ff give
the feedback gains of the free controls, the rows of clamped controls are zeroed.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class BoxQPStatus(Enum):
    HESSIAN_NOT_PD = -1
    NO_DESCENT = 0
    MAX_ITERATIONS = 1
    SMALL_IMPROVEMENT = 2
    SMALL_GRADIENT = 3
    ALL_CLAMPED = 4

    @property
    def converged(self) -> bool:
        return self.value >= BoxQPStatus.SMALL_IMPROVEMENT.value


@dataclass(frozen=True)
class BoxQPResult:
    x: FloatArray
    free: BoolArray  # variables not held at a bound at the solution
    chol_free: FloatArray | None  # lower Cholesky factor of H[free][:, free]; None if none free
    status: BoxQPStatus
    iterations: int

    @property
    def clamped(self) -> BoolArray:
        return ~self.free


def box_qp(
    H: FloatArray,
    g: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    x0: FloatArray | None = None,
    max_iterations: int = 100,
    min_gradient: float = 1e-8,
    min_relative_improvement: float = 1e-8,
    step_decrease: float = 0.6,
    min_step: float = 1e-22,
    armijo: float = 0.1,
    clamp_tolerance: float = 1e-9,
) -> BoxQPResult:
    """Solve the box QP; ``x0`` warm-starts (clamped into the box first).

    A variable at a bound counts as clamped only when the gradient pushes it outward by more than
    ``clamp_tolerance * max(1, max diag H)``: with a vanishing gradient (the trust-region limit of
    iLQR, where du -> 0 at a nominal on the limit) round-off must not decide whether its feedback
    row is zeroed.
    """
    H, g, lower, upper = _checked_problem(H, g, lower, upper)
    n = g.shape[0]
    x = np.clip(np.zeros(n) if x0 is None else np.asarray(x0, dtype=float), lower, upper)

    def value(z: FloatArray) -> float:
        return float(0.5 * z @ H @ z + g @ z)

    f = value(x)
    gtol = clamp_tolerance * max(1.0, float(np.max(np.abs(np.diag(H))))) if n else 0.0
    free = np.ones(n, dtype=bool)
    chol: FloatArray | None = None
    old_free: BoolArray | None = None
    status = BoxQPStatus.MAX_ITERATIONS
    iteration = 0
    for iteration in range(1, max_iterations + 1):
        grad = g + H @ x
        free = _free_set(x, grad, lower, upper, gtol)
        if not free.any():
            status, chol = BoxQPStatus.ALL_CLAMPED, None
            break
        if old_free is None or np.any(free != old_free):
            chol = _factor(H, free)
            if chol is None:
                status = BoxQPStatus.HESSIAN_NOT_PD
                break
        old_free = free
        if np.linalg.norm(grad[free]) < min_gradient:
            status = BoxQPStatus.SMALL_GRADIENT
            break
        # Newton step on the free variables with the clamped ones held where they are.
        clamped = ~free
        grad_clamped = g + H[:, clamped] @ x[clamped]
        search = np.zeros(n)
        search[free] = -_chol_solve(chol, grad_clamped[free]) - x[free]
        slope = float(search @ grad)
        if slope >= 0:
            status = BoxQPStatus.NO_DESCENT
            break
        accepted = _armijo_step(value, x, f, search, slope, lower, upper, step_decrease, min_step, armijo)
        if accepted is None:
            status = BoxQPStatus.NO_DESCENT
            break
        candidate, f_new = accepted
        improvement = f - f_new
        x, f = candidate, f_new
        if improvement < min_relative_improvement * abs(f):
            status = BoxQPStatus.SMALL_IMPROVEMENT
            # The free set and factor must describe the final point, so refresh them once more.
            free = _free_set(x, g + H @ x, lower, upper, gtol)
            if np.any(free != old_free):
                chol = _factor(H, free) if free.any() else None
                if chol is None and free.any():
                    status = BoxQPStatus.HESSIAN_NOT_PD
            break
    return BoxQPResult(x=x, free=free, chol_free=chol, status=status, iterations=iteration)


def _checked_problem(H: FloatArray, g: FloatArray, lower: FloatArray,
                     upper: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The problem as float arrays; ValueError when the shapes disagree or a bound pair is crossed."""
    H, g, lower, upper = (np.asarray(a, dtype=float) for a in (H, g, lower, upper))
    n = g.shape[0]
    if H.shape != (n, n) or lower.shape != (n,) or upper.shape != (n,):
        raise ValueError(f"box_qp: H {H.shape}, g {g.shape}, lower {lower.shape}, upper {upper.shape} disagree")
    if np.any(lower > upper):
        raise ValueError(f"box_qp: lower bound above upper bound at {np.flatnonzero(lower > upper).tolist()}")
    return H, g, lower, upper


def _free_set(x: FloatArray, grad: FloatArray, lower: FloatArray, upper: FloatArray, gtol: float) -> BoolArray:
    """Variables not held at a bound: a bound holds one only while the gradient pushes it outward."""
    return ~(((x <= lower) & (grad > gtol)) | ((x >= upper) & (grad < -gtol)))


def _factor(H: FloatArray, free: BoolArray) -> FloatArray | None:
    """Lower Cholesky factor of H over the free variables; None where that block is not positive definite."""
    try:
        return np.linalg.cholesky(H[np.ix_(free, free)])
    except np.linalg.LinAlgError:
        return None


def _armijo_step(value, x: FloatArray, f: float, search: FloatArray, slope: float, lower: FloatArray,
                 upper: FloatArray, step_decrease: float, min_step: float, armijo: float) -> tuple[FloatArray, float] | None:
    """Projected backtracking along ``search`` (Tassa et al. 2014, Alg. 3): the first step meeting Armijo's
    condition as (point, value), or None when none down to ``min_step`` does."""
    step = 1.0
    while step >= min_step:
        candidate = (x + step * search).clip(lower, upper)  # np.clip's ufunc; 2.5 -> 1.1 us without its dispatch
        if np.array_equal(candidate, x):
            # The step no longer moves x in floating point, nor will any shorter one (rounding
            # and clipping are monotone), so f_new == f and Armijo fails all the way down to
            # min_step: stop now (the same result, without up to ~100 more evaluations).
            return None
        f_new = value(candidate)
        if (f_new - f) / (step * slope) > armijo:
            return candidate, f_new
        step *= step_decrease
    return None


def _chol_solve(chol: FloatArray, rhs: FloatArray) -> FloatArray:
    y = np.linalg.solve(chol, rhs)
    return np.linalg.solve(chol.T, y)
