"""Time-varying linear-Gaussian (TVLG) policy of the paper's ``eq:ilqr_policy``.

    p(u_t | x_t) = N(k_t + K_t (x_t - x_hat_t), Sigma_t)

``k`` (T, 2) is the feedforward torque, ``K`` (T, 2, 7) the feedback gains, ``x_hat`` (T, 7) the
desired (nominal) state and ``sigma`` (T, 2, 2) the exploration covariance. Stored as ``.npz`` of
plain float arrays (never pickled objects), so ``np.load(..., allow_pickle=False)`` reads it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np
from numpy.typing import NDArray

from hopper_common.state import ACTION_DIM, STATE_DIM

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1
_ARRAY_FIELDS = ("k", "K", "x_hat", "sigma")


class PolicyFileError(ValueError):
    """A policy file or array set that is not a valid TVLG policy; the message names the problem."""


def _expected_shapes(horizon: int) -> dict[str, tuple[int, ...]]:
    return {
        "k": (horizon, ACTION_DIM),
        "K": (horizon, ACTION_DIM, STATE_DIM),
        "x_hat": (horizon, STATE_DIM),
        "sigma": (horizon, ACTION_DIM, ACTION_DIM),
    }


def validation_problems(arrays: Mapping[str, np.ndarray]) -> list[str]:
    """Why ``arrays`` are not a TVLG policy: empty when they are one."""
    problems = [f"missing array {name!r}" for name in _ARRAY_FIELDS if name not in arrays]
    if problems:
        return problems
    k = np.asarray(arrays["k"])
    if k.ndim != 2 or k.shape[0] < 1:
        return [f"k has shape {k.shape}, expected (T, {ACTION_DIM}) with T >= 1"]
    for name, shape in _expected_shapes(k.shape[0]).items():
        a = np.asarray(arrays[name])
        if a.shape != shape:
            problems.append(f"{name} has shape {a.shape}, expected {shape}")
        elif not np.issubdtype(a.dtype, np.number):
            problems.append(f"{name} has dtype {a.dtype}, expected a float array")
        elif not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0]
            problems.append(f"{name} has a non-finite entry at index {tuple(int(i) for i in bad)}")
    if problems:
        return problems
    sigma = np.asarray(arrays["sigma"], dtype=float)
    asym = np.max(np.abs(sigma - np.swapaxes(sigma, 1, 2)), axis=(1, 2))
    if np.any(asym > 1e-9 * (1.0 + np.max(np.abs(sigma)))):
        problems.append(f"sigma is not symmetric at step {int(np.argmax(asym))}")
    else:
        eig_min = np.linalg.eigvalsh(sigma).min(axis=1)
        if np.any(eig_min < 0.0):
            problems.append(
                f"sigma is not positive semi-definite at step {int(np.argmin(eig_min))} "
                f"(smallest eigenvalue {eig_min.min():.3g})"
            )
    return problems


@dataclass
class TVLGPolicy:
    """The iLQR policy ``eq:ilqr_policy``; arrays are indexed by the control step t."""

    k: FloatArray
    K: FloatArray
    x_hat: FloatArray
    sigma: FloatArray
    metadata: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        arrays = {name: np.asarray(getattr(self, name), dtype=float) for name in _ARRAY_FIELDS}
        problems = validation_problems(arrays)
        if problems:
            raise PolicyFileError("invalid TVLG policy: " + "; ".join(problems))
        self.k, self.K, self.x_hat, self.sigma = (arrays[n].copy() for n in _ARRAY_FIELDS)
        self.metadata = {str(a): str(b) for a, b in self.metadata.items()}
        # A symmetric square root instead of Cholesky: Sigma = 0 (noise-free evaluation) is allowed.
        w, v = np.linalg.eigh(self.sigma)
        self._sqrt_sigma = np.einsum("tij,tj,tkj->tik", v, np.sqrt(np.clip(w, 0.0, None)), v)

    @property
    def horizon(self) -> int:
        return int(self.k.shape[0])

    # -- acting -------------------------------------------------------------------------------
    def mean(self, t: int, x: FloatArray) -> FloatArray:
        """Noise-free action k_t + K_t (x - x_hat_t) for one state."""
        self._check_step(t)
        return self.k[t] + self.K[t] @ (np.asarray(x, dtype=float) - self.x_hat[t])

    def act(self, t: int, x: FloatArray, rng: np.random.Generator | None = None) -> FloatArray:
        """A sample of p(u_t | x); with ``rng=None`` the mean (deterministic evaluation)."""
        u = self.mean(t, x)
        if rng is None:
            return u
        return u + self._sqrt_sigma[t] @ rng.standard_normal(ACTION_DIM)

    def means(self, x: FloatArray) -> FloatArray:
        """Noise-free actions for a batch of states x (..., T, 7) aligned with the time steps."""
        x = np.asarray(x, dtype=float)
        return self.k + np.einsum("tij,...tj->...ti", self.K, x - self.x_hat)

    def absolute_gains(self) -> tuple[FloatArray, FloatArray]:
        """(K, k0) with mean action u = K x + k0, the form the backward pass works in."""
        return self.K.copy(), self.k - np.einsum("tij,tj->ti", self.K, self.x_hat)

    def _check_step(self, t: int) -> None:
        if not 0 <= t < self.horizon:
            raise IndexError(f"time step {t} outside the policy's horizon [0, {self.horizon})")

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_absolute(
        cls, K: FloatArray, k0: FloatArray, x_hat: FloatArray, sigma: FloatArray, **kw
    ) -> "TVLGPolicy":
        """The policy u = K x + k0 written about the nominal states ``x_hat``."""
        k = k0 + np.einsum("tij,tj->ti", K, x_hat)
        return cls(k=k, K=K, x_hat=x_hat, sigma=sigma, **kw)

    def with_sigma(self, sigma: FloatArray | float) -> "TVLGPolicy":
        """A copy with covariance ``sigma`` (a scalar gamma means gamma * I at every step)."""
        if np.isscalar(sigma):
            sigma = float(sigma) * np.broadcast_to(np.eye(ACTION_DIM), self.sigma.shape)
        return TVLGPolicy(self.k, self.K, self.x_hat, np.asarray(sigma), dict(self.metadata))

    def to_common(self, robot: str = "sim", beyond_horizon: str = "hold_last"):
        """The stack-wide ``hopper_common.policies.TvlgPolicy`` (for ``*.policy.safetensors``)."""
        from hopper_common.policies import TvlgPolicy

        return TvlgPolicy(self.k, self.K, self.x_hat, self.sigma, beyond_horizon=beyond_horizon, robot=robot)

    def copy(self) -> "TVLGPolicy":
        return TVLGPolicy(self.k, self.K, self.x_hat, self.sigma, dict(self.metadata))

    # -- files --------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the policy as ``.npz`` (plain arrays; metadata as two string arrays)."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(".npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        keys = np.array(sorted(self.metadata), dtype=np.str_)
        values = np.array([self.metadata[key] for key in keys], dtype=np.str_)
        np.savez(
            path,
            format_version=np.array(FORMAT_VERSION),
            k=self.k,
            K=self.K,
            x_hat=self.x_hat,
            sigma=self.sigma,
            metadata_keys=keys,
            metadata_values=values,
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> "TVLGPolicy":
        """Read a policy written by :meth:`save`; errors name the file and the problem."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except FileNotFoundError:
            raise PolicyFileError(f"{path}: no such policy file") from None
        except ValueError as err:  # pickled object arrays or a corrupt archive
            raise PolicyFileError(f"{path}: not a plain-array npz policy ({err})") from None
        except OSError as err:
            raise PolicyFileError(f"{path}: cannot read as npz ({err})") from None
        version = int(arrays.get("format_version", np.array(-1)))
        if version != FORMAT_VERSION:
            raise PolicyFileError(f"{path}: format_version {version}, expected {FORMAT_VERSION}")
        problems = validation_problems(arrays)
        if problems:
            raise PolicyFileError(f"{path}: " + "; ".join(problems))
        keys = arrays.get("metadata_keys", np.array([], dtype=np.str_))
        values = arrays.get("metadata_values", np.array([], dtype=np.str_))
        if keys.shape != values.shape:
            raise PolicyFileError(f"{path}: metadata_keys and metadata_values differ in length")
        return cls(
            k=arrays["k"],
            K=arrays["K"],
            x_hat=arrays["x_hat"],
            sigma=arrays["sigma"],
            metadata={str(a): str(b) for a, b in zip(keys, values)},
        )


def pd_hold_policy(
    x_target: FloatArray,
    horizon: int,
    kp: float,
    kd: float,
    sigma: float,
    joint_indices: tuple[tuple[int, int], ...],
) -> TVLGPolicy:
    """Zero feedforward with joint PD feedback about ``x_target``: u_j = -kp e_j - kd e_dot_j.

    ``joint_indices`` pairs (angle index, rate index) per actuated joint, in action order.
    """
    K = np.zeros((horizon, ACTION_DIM, STATE_DIM))
    for row, (angle, rate) in enumerate(joint_indices):
        K[:, row, angle] = -kp
        K[:, row, rate] = -kd
    x_hat = np.broadcast_to(np.asarray(x_target, dtype=float), (horizon, STATE_DIM)).copy()
    x_hat[:, [rate for _, rate in joint_indices]] = 0.0
    return TVLGPolicy(
        k=np.zeros((horizon, ACTION_DIM)),
        K=K,
        x_hat=x_hat,
        sigma=sigma * np.broadcast_to(np.eye(ACTION_DIM), (horizon, ACTION_DIM, ACTION_DIM)),
    )
