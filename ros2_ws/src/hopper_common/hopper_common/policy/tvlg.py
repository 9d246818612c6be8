"""The time-varying linear-Gaussian policy the iLQR optimises (``eq:ilqr_policy``), in pure numpy."""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from ..robot import robot_parameters
from ..state import ACTION_DIM, STATE_DIM
from .base import FloatArray, Policy, PolicyError, PolicyOutputTerms, _check_batch, _check_state, _finite

BEYOND_HORIZON = ("hold_last", "zero_torque")


class TvlgPolicy(Policy):
    """The time-indexed iLQR policy of ``eq:ilqr_policy``: N(k_t + K_t (x - x_hat_t), Sigma_t).

    ``output(x)`` answers with step ``self.step`` and advances it; ``reset()`` returns to step 0.
    Past the horizon T the policy holds its last step (``hold_last``) or commands zero torque
    (``zero_torque``, k = K = 0); ``output`` holds u within ``torque_limit`` (module doc). The
    optimiser's side works by explicit step, unclipped (it clips with its own limit): ``mean(t, x)``,
    ``act(t, x, rng)`` (a sample of N(mean, Sigma_t)), ``means(X)``. ``metadata`` holds strings
    (iteration, horizon) that travel with the iLQR's ``.npz`` files.
    """

    kind = "tvlg"

    def __init__(
        self,
        k: Any,
        K: Any,
        x_hat: Any,
        sigma: Any,
        *,
        dt: float = 0.01,
        beyond_horizon: str = "hold_last",
        robot: str = "sim",
        torque_limit: float | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__(robot, robot_parameters(robot).nominal_torque_limit if torque_limit is None else torque_limit)
        # Copies: a policy owns its arrays (the optimiser derives new policies from old ones).
        k = _finite("k", np.array(k, dtype=np.float64))
        if k.ndim != 2 or k.shape[1] != ACTION_DIM or k.shape[0] < 1:
            raise PolicyError(f"k has shape {k.shape}, expected (T, {ACTION_DIM}) with T >= 1")
        T = k.shape[0]
        self.k = k
        self.K = _finite("K", np.array(K, dtype=np.float64), (T, ACTION_DIM, STATE_DIM))
        self.x_hat = _finite("x_hat", np.array(x_hat, dtype=np.float64), (T, STATE_DIM))
        self.sigma = _finite("sigma", np.array(sigma, dtype=np.float64), (T, ACTION_DIM, ACTION_DIM))
        asym = np.abs(self.sigma - np.swapaxes(self.sigma, 1, 2)).max(axis=(1, 2))
        if np.any(asym > 1e-9 * (1.0 + np.abs(self.sigma).max())):
            raise PolicyError(f"sigma is not symmetric at step {int(np.argmax(asym))}")
        eig_min = np.linalg.eigvalsh(self.sigma).min(axis=1)
        if np.any(eig_min < -1e-12):
            raise PolicyError(f"sigma is not positive semi-definite at step {int(np.argmin(eig_min))} "
                              f"(smallest eigenvalue {eig_min.min():.3g})")
        if not (math.isfinite(dt) and dt > 0):
            raise PolicyError(f"dt must be positive, got {dt}")
        if beyond_horizon not in BEYOND_HORIZON:
            raise PolicyError(f"beyond_horizon {beyond_horizon!r} is not one of {BEYOND_HORIZON}")
        self.dt = float(dt)
        self.beyond_horizon = beyond_horizon
        self.step = 0
        self.metadata = {str(a): str(b) for a, b in (metadata or {}).items()}
        self._sqrt_sigma: FloatArray | None = None

    def _copy_with(self, k: Any, K: Any, x_hat: Any, sigma: Any) -> "TvlgPolicy":
        return TvlgPolicy(k, K, x_hat, sigma, dt=self.dt, beyond_horizon=self.beyond_horizon, robot=self.robot,
                          torque_limit=self.torque_limit, metadata=self.metadata)

    @classmethod
    def from_absolute(cls, K: FloatArray, k0: FloatArray, x_hat: FloatArray, sigma: FloatArray,
                      **kw: Any) -> "TvlgPolicy":
        """The policy u = K x + k0 written about the nominal states ``x_hat``."""
        return cls(k0 + np.einsum("tij,tj->ti", K, x_hat), K, x_hat, sigma, **kw)

    def absolute_gains(self) -> tuple[FloatArray, FloatArray]:
        """(K, k0) with mean action u = K x + k0, the form the iLQR backward pass works in."""
        return self.K.copy(), self.k - np.einsum("tij,tj->ti", self.K, self.x_hat)

    def with_sigma(self, sigma: Any) -> "TvlgPolicy":
        """A copy with covariance ``sigma`` (a scalar gamma means gamma * I at every step)."""
        if np.isscalar(sigma):
            sigma = float(sigma) * np.broadcast_to(np.eye(ACTION_DIM), self.sigma.shape)
        return self._copy_with(self.k, self.K, self.x_hat, sigma)

    def copy(self) -> "TvlgPolicy":
        return self._copy_with(self.k, self.K, self.x_hat, self.sigma)

    def mean(self, t: int, x: Any) -> FloatArray:
        """Noise-free action k_t + K_t (x - x_hat_t) at step ``t`` of the horizon."""
        if not 0 <= t < self.horizon:
            raise IndexError(f"time step {t} outside the policy's horizon [0, {self.horizon})")
        return self.k[t] + self.K[t] @ (np.asarray(x, dtype=float) - self.x_hat[t])

    def act(self, t: int, x: Any, rng: np.random.Generator | None = None) -> FloatArray:
        """A sample of p(u_t | x) = N(mean, Sigma_t); with ``rng=None`` the mean."""
        u = self.mean(t, x)
        if rng is None:
            return u
        return u + self.noise(t, rng)

    def noise(self, t: int, rng: np.random.Generator) -> FloatArray:
        """One draw of N(0, Sigma_t), the exploration added to the mean at step ``t``."""
        if self._sqrt_sigma is None:
            # A symmetric square root instead of Cholesky: Sigma = 0 (noise-free evaluation) is allowed.
            w, v = np.linalg.eigh(self.sigma)
            self._sqrt_sigma = np.einsum("tij,tj,tkj->tik", v, np.sqrt(np.clip(w, 0.0, None)), v)
        return self._sqrt_sigma[t] @ rng.standard_normal(ACTION_DIM)

    def means(self, x: Any) -> FloatArray:
        """Noise-free actions for states x (..., T, 7) aligned with the time steps."""
        return self.k + np.einsum("tij,...tj->...ti", self.K, np.asarray(x, dtype=float) - self.x_hat)

    @property
    def horizon(self) -> int:
        return int(self.k.shape[0])

    @property
    def finished(self) -> bool:
        return self.step >= self.horizon

    def reset(self) -> None:
        self.step = 0

    def output_at(self, x: Any, t: int) -> PolicyOutputTerms:
        """The terms at step ``t`` (does not touch the step counter)."""
        x = _check_state(x)
        if t < 0:
            raise PolicyError(f"step {t} is negative")
        if t >= self.horizon and self.beyond_horizon == "zero_torque":
            zeros = np.zeros(ACTION_DIM)
            return PolicyOutputTerms(zeros, np.zeros((ACTION_DIM, STATE_DIM)), x.copy(), zeros.copy(),
                                     np.zeros((ACTION_DIM, ACTION_DIM)))
        i = min(t, self.horizon - 1)
        k, K, x_hat = self.k[i].copy(), self.K[i].copy(), self.x_hat[i].copy()
        u = K @ (x - x_hat)
        u += k
        return PolicyOutputTerms(k, K, x_hat, self._hold_one(u), self.sigma[i].copy())

    def output(self, x: Any) -> PolicyOutputTerms:
        terms = self.output_at(x, self.step)
        self.step += 1
        return terms

    def outputs(self, states: Any, steps: Any = None) -> PolicyOutputTerms:
        """Terms for states visited at ``steps`` (default 0..N-1); the counter is untouched."""
        x = _check_batch(states)
        t = np.arange(len(x)) if steps is None else np.asarray(steps, dtype=np.int64)
        if t.shape != (len(x),) or np.any(t < 0):
            raise PolicyError(f"steps must be ({len(x)},) non-negative ints")
        i = np.minimum(t, self.horizon - 1)
        k, K, x_hat, sigma = self.k[i], self.K[i], self.x_hat[i], self.sigma[i]
        if self.beyond_horizon == "zero_torque":
            past = t >= self.horizon
            k[past], K[past], sigma[past] = 0.0, 0.0, 0.0
            x_hat[past] = x[past]
        u = k + np.einsum("nij,nj->ni", K, x - x_hat)
        return PolicyOutputTerms(k, K, x_hat, self._hold(u), sigma)

    def tensors(self) -> dict[str, FloatArray]:
        return {"k": self.k, "K": self.K, "x_hat": self.x_hat, "sigma": self.sigma}

    def parameters(self) -> dict[str, Any]:
        return {"horizon": self.horizon, "dt": self.dt, "beyond_horizon": self.beyond_horizon}
