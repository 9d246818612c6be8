"""The policies the controller runs, in pure numpy (no torch): one interface for all kinds.

Every policy answers a state x with the interpretable terms of ``eq:ilqr_policy``,
``u = k + K (x - x_hat)`` (paper Section IV, "Feedback network and torque network policies"):

- ``feedback_net``: an MLP x -> (k, K, x_hat), 23 outputs laid out ``k[2], K[2x7] row-major, x_hat[7]``.
- ``torque_net``: an MLP x -> u; reported as k = u (held), K = 0, x_hat = x so the identity still holds.
- ``tvlg``: the time-indexed iLQR policy (k_t, K_t, x_hat_t, Sigma_t); a step counter picks t.
- ``pd_hop``: a scripted bring-up hop, a saturated PD law written in the same form.

``u`` is the action mean before exploration noise, held within the policy's ``torque_limit`` (its
file's; by default 90 % of the robot's max torque): "we allow a maximum torque 90 % of the maximum
torque. The remaining 10 % are then available for sampling" (Section II-C). The iLQR policies were
optimised and recorded with their mean clipped there, the networks are trained on those labels and
PPO on actions clipped there, so every policy runs under the limit it learned with; the controller's
clamp at the robot's max torque comes after the noise. The terms ``k``, ``K`` and ``x_hat`` are
reported as the policy computed them, so ``u = k + K (x - x_hat)`` holds inside the limit. Files of
every kind are read and written by :mod:`hopper_common.policy_file`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from .robot import RobotParameters, robot_parameters
from .state import ACTION_DIM, CONTACT, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, STATE_DIM

FloatArray = NDArray[np.float64]

FEEDBACK_OUTPUT_DIM = ACTION_DIM + ACTION_DIM * STATE_DIM + STATE_DIM  # 23
# Slices of the feedback network's output vector: k, K (row-major), x_hat.
K_SLICE = slice(0, ACTION_DIM)
GAINS_SLICE = slice(ACTION_DIM, ACTION_DIM + ACTION_DIM * STATE_DIM)
X_HAT_SLICE = slice(ACTION_DIM + ACTION_DIM * STATE_DIM, FEEDBACK_OUTPUT_DIM)

ACTIVATIONS = ("elu", "relu", "tanh")


class PolicyError(ValueError):
    """Arrays or parameters that do not make a valid policy; the message names the problem."""


@dataclass(frozen=True)
class PolicyOutputTerms:
    """One policy answer (for a batch the arrays gain a leading dimension).

    For single-state calls the arrays are fresh copies the caller may keep.
    """

    k: FloatArray  # (2,) feedforward torque [N m]
    K: FloatArray  # (2, 7) feedback gains
    x_desired: FloatArray  # (7,) x_hat
    u: FloatArray  # (2,) action mean [N m]
    covariance: FloatArray | None = None  # (2, 2) exploration covariance Sigma, when the policy has one


def _check_state(x: Any) -> FloatArray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.shape != (STATE_DIM,):
        raise PolicyError(f"state has shape {arr.shape}, expected ({STATE_DIM},)")
    return arr


def _check_batch(x: Any) -> FloatArray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != STATE_DIM:
        raise PolicyError(f"states have shape {arr.shape}, expected (N, {STATE_DIM})")
    return arr


def _finite(name: str, a: Any, shape: tuple[int, ...] | None = None) -> FloatArray:
    arr = np.ascontiguousarray(a, dtype=np.float64)
    if shape is not None and arr.shape != shape:
        raise PolicyError(f"{name} has shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise PolicyError(f"{name} has a non-finite entry at index {bad}")
    return arr


class Policy(ABC):
    """Common interface: ``output(x)`` for one state, ``outputs(X)`` for a batch, ``reset()``."""

    kind: ClassVar[str]

    def __init__(self, robot: str, torque_limit: float) -> None:
        params = robot_parameters(robot)  # validates the name
        if not (math.isfinite(torque_limit) and 0.0 < torque_limit <= params.max_torque):
            raise PolicyError(
                f"torque_limit {torque_limit} must be in (0, {params.max_torque}] "
                f"(max torque of robot parameter set {robot!r})"
            )
        # The set's name, also for a parameter file (its base): a policy file names the limits it obeys,
        # and a path of the machine it was trained on means nothing on the robot.
        self.robot = params.name
        self.torque_limit = float(torque_limit)
        self.name = self.kind  # the loader sets "<kind>:<file>"

    def _hold_one(self, u: FloatArray) -> FloatArray:
        """``u`` (2,) clipped in place to +-torque_limit (Python floats: np.clip costs ~10x on two numbers)."""
        limit = self.torque_limit
        for i in range(ACTION_DIM):
            if u[i] > limit:
                u[i] = limit
            elif u[i] < -limit:
                u[i] = -limit
        return u

    def _hold(self, u: FloatArray) -> FloatArray:
        """A batch of means (N, 2) clipped in place to +-torque_limit."""
        return np.clip(u, -self.torque_limit, self.torque_limit, out=u)

    @abstractmethod
    def output(self, x: Any) -> PolicyOutputTerms:
        """The terms for one state (7,)."""

    @abstractmethod
    def outputs(self, states: Any) -> PolicyOutputTerms:
        """The terms for a batch (N, 7), as arrays with a leading N."""

    def reset(self) -> None:
        """Start a new episode (only time-indexed policies keep state)."""

    @abstractmethod
    def tensors(self) -> dict[str, FloatArray]:
        """The arrays that define the policy (what the policy file stores)."""

    @abstractmethod
    def parameters(self) -> dict[str, Any]:
        """The JSON-serializable parameters that define the policy besides its tensors."""


# --------------------------------------------------------------------------------------------
# Networks
# --------------------------------------------------------------------------------------------


def _activate_inplace(z: FloatArray, tmp: FloatArray, activation: str) -> None:
    # Outputs passed positionally where numpy allows it (the out= keyword costs ~0.2 us a ufunc call
    # at 1 kHz); np.minimum / np.maximum deprecate a third positional argument.
    if activation == "elu":  # elu(z) = max(z, expm1(min(z, 0))), without temporaries
        # expm1(z) >= z for every z (so the max picks expm1 below 0, z above, where expm1(0) = 0):
        # the values of max(z, 0) + expm1(min(z, 0)) with one ufunc call less
        np.minimum(z, 0.0, out=tmp)
        np.expm1(tmp, tmp)
        np.maximum(z, tmp, out=z)
    elif activation == "relu":
        np.maximum(z, 0.0, out=z)
    else:
        np.tanh(z, z)


def _activate(z: FloatArray, activation: str) -> FloatArray:
    if activation == "elu":
        return np.where(z > 0.0, z, np.expm1(np.minimum(z, 0.0)))
    if activation == "relu":
        return np.maximum(z, 0.0)
    return np.tanh(z)


class MlpPolicy(Policy):
    """A normalized-input MLP: x -> (x - mean) / std -> [Linear, act]* -> Linear."""

    output_dim: ClassVar[int]

    def __init__(
        self,
        weights: Sequence[Any],
        biases: Sequence[Any],
        input_mean: Any,
        input_std: Any,
        *,
        activation: str = "elu",
        robot: str = "sim",
        torque_limit: float | None = None,
    ) -> None:
        super().__init__(robot, robot_parameters(robot).nominal_torque_limit if torque_limit is None else torque_limit)
        if activation not in ACTIVATIONS:
            raise PolicyError(f"activation {activation!r} is not one of {ACTIVATIONS}")
        if len(weights) != len(biases) or len(weights) < 1:
            raise PolicyError(f"{len(weights)} weight matrices for {len(biases)} bias vectors")
        self.activation = activation
        self.input_mean = _finite("input_mean", input_mean, (STATE_DIM,))
        self.input_std = _finite("input_std", input_std, (STATE_DIM,))
        if np.any(self.input_std <= 0.0):
            raise PolicyError(f"input_std must be positive, got {self.input_std.tolist()}")
        self.weights: list[FloatArray] = []
        self.biases: list[FloatArray] = []
        fan_in = STATE_DIM
        for i, (w, b) in enumerate(zip(weights, biases)):
            w = _finite(f"layer {i} weight", w)
            if w.ndim != 2 or w.shape[1] != fan_in:
                raise PolicyError(f"layer {i} weight has shape {w.shape}, expected (n, {fan_in})")
            b = _finite(f"layer {i} bias", b, (w.shape[0],))
            self.weights.append(w)
            self.biases.append(b)
            fan_in = w.shape[0]
        if fan_in != self.output_dim:
            raise PolicyError(f"{self.kind} must have {self.output_dim} outputs, last layer has {fan_in}")
        self._inv_std = 1.0 / self.input_std
        # Preallocated work buffers: a control loop call allocates only its returned copies.
        self._z0 = np.empty(STATE_DIM)
        self._hidden = [(np.empty(w.shape[0]), np.empty(w.shape[0])) for w in self.weights[:-1]]
        self._y = np.empty(self.output_dim)

    @property
    def layer_sizes(self) -> list[int]:
        return [STATE_DIM] + [w.shape[0] for w in self.weights]

    def _forward_one(self, x: FloatArray) -> FloatArray:
        z = self._z0  # outputs positional, as in _activate_inplace (np.dot's out= keyword costs ~0.8 us)
        np.subtract(x, self.input_mean, z)
        np.multiply(z, self._inv_std, z)
        for (w, b, (h, tmp)) in zip(self.weights, self.biases, self._hidden):
            np.dot(w, z, h)
            np.add(h, b, h)
            _activate_inplace(h, tmp, self.activation)
            z = h
        np.dot(self.weights[-1], z, self._y)
        np.add(self._y, self.biases[-1], self._y)
        return self._y

    def forward(self, states: Any) -> FloatArray:
        """Raw network outputs for a batch (N, 7) -> (N, output_dim)."""
        z = (_check_batch(states) - self.input_mean) * self._inv_std
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            z = _activate(z @ w.T + b, self.activation)
        return z @ self.weights[-1].T + self.biases[-1]

    def tensors(self) -> dict[str, FloatArray]:
        out = {"input_mean": self.input_mean, "input_std": self.input_std}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            out[f"layers.{i}.weight"] = w
            out[f"layers.{i}.bias"] = b
        return out

    def parameters(self) -> dict[str, Any]:
        return {"activation": self.activation, "layer_sizes": self.layer_sizes}


class FeedbackNetPolicy(MlpPolicy):
    """The feedback network: u = k_theta(x) + K_theta(x) (x - x_hat_theta(x)) (Section IV)."""

    kind = "feedback_net"
    output_dim = FEEDBACK_OUTPUT_DIM

    def output(self, x: Any) -> PolicyOutputTerms:
        x = _check_state(x)
        y = self._forward_one(x).copy()  # one copy of the work buffer, the terms are views of it
        k = y[K_SLICE]
        K = y[GAINS_SLICE].reshape(ACTION_DIM, STATE_DIM)
        x_hat = y[X_HAT_SLICE]
        u = K @ (x - x_hat)
        u += k
        return PolicyOutputTerms(k, K, x_hat, self._hold_one(u))

    def outputs(self, states: Any) -> PolicyOutputTerms:
        x = _check_batch(states)
        y = self.forward(x)
        k = y[:, K_SLICE]
        K = y[:, GAINS_SLICE].reshape(-1, ACTION_DIM, STATE_DIM)
        x_hat = y[:, X_HAT_SLICE]
        u = k + np.einsum("nij,nj->ni", K, x - x_hat)
        return PolicyOutputTerms(k, K, x_hat, self._hold(u))


class TorqueNetPolicy(MlpPolicy):
    """The torque network: u = g_theta(x) directly (Section IV)."""

    kind = "torque_net"
    output_dim = ACTION_DIM

    def output(self, x: Any) -> PolicyOutputTerms:
        x = _check_state(x)
        u = self._hold_one(self._forward_one(x).copy())
        return PolicyOutputTerms(u.copy(), np.zeros((ACTION_DIM, STATE_DIM)), x.copy(), u)

    def outputs(self, states: Any) -> PolicyOutputTerms:
        x = _check_batch(states)
        u = self._hold(self.forward(x))
        return PolicyOutputTerms(u.copy(), np.zeros((len(x), ACTION_DIM, STATE_DIM)), x.copy(), u)


# --------------------------------------------------------------------------------------------
# Time-varying linear-Gaussian (iLQR) policy
# --------------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------------
# Scripted bring-up hop
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PdHopParameters:
    """Joint targets and PD gains of the scripted hop, per phase, as (hip, knee) pairs.

    The targets are those of the paper's cost ``eq:cost_hopper_jump``: in the air ``l_land``
    (hip 1.3, knee 2.3: crouched, ready to land), on the ground ``l_jump`` (hip 0, knee 0: leg
    stretched, which pushes the base up).
    """

    flight_target: tuple[float, float] = (1.3, 2.3)
    stance_target: tuple[float, float] = (0.0, 0.0)
    flight_kp: tuple[float, float] = (2.0, 2.0)  # N m / rad
    flight_kd: tuple[float, float] = (0.05, 0.05)  # N m s / rad
    stance_kp: tuple[float, float] = (5.0, 5.0)
    stance_kd: tuple[float, float] = (0.0, 0.0)

    def to_dict(self) -> dict[str, list[float]]:
        return {name: list(getattr(self, name)) for name in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "PdHopParameters":
        known = set(cls.__dataclass_fields__)
        unknown = set(values) - known
        if unknown:
            raise PolicyError(f"unknown pd_hop parameter(s) {sorted(unknown)}; known: {sorted(known)}")
        parsed: dict[str, tuple[float, float]] = {}
        for name, value in values.items():
            try:
                pair = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                pair = np.full(0, np.nan)  # not numbers: refused below
            if pair.shape != (2,) or not np.all(np.isfinite(pair)):
                raise PolicyError(f"pd_hop parameter {name} must be a finite (hip, knee) pair, got {value!r}")
            if name.endswith(("_kp", "_kd")) and np.any(pair < 0):
                raise PolicyError(f"pd_hop gain {name} must be non-negative, got {pair.tolist()}")
            parsed[name] = (float(pair[0]), float(pair[1]))
        return cls(**parsed)


class PdHopPolicy(Policy):
    """Scripted PD hop for bring-up: crouch in the air, stretch on contact, saturated torques.

    In the structured form u = clip(K (x - x_hat), +-torque_limit) with k = 0, K holding -kp on the
    joint angles and -kd on their rates, and x_hat the phase's joint targets (zero rates; the other
    entries equal x, where K is zero).
    """

    kind = "pd_hop"

    def __init__(
        self,
        params: PdHopParameters | None = None,
        *,
        robot: str = "sim",
        torque_limit: float | None = None,
    ) -> None:
        super().__init__(robot, robot_parameters(robot).nominal_torque_limit if torque_limit is None else torque_limit)
        self.params = params or PdHopParameters()
        p = self.params
        self._K = {}
        self._target = {}
        for phase, kp, kd, target in (("flight", p.flight_kp, p.flight_kd, p.flight_target),
                                      ("stance", p.stance_kp, p.stance_kd, p.stance_target)):
            K = np.zeros((ACTION_DIM, STATE_DIM))
            K[0, PHI_H], K[0, PHI_H_DOT] = -kp[0], -kd[0]
            K[1, PHI_K], K[1, PHI_K_DOT] = -kp[1], -kd[1]
            self._K[phase] = K
            self._target[phase] = np.asarray(target, dtype=float)

    @classmethod
    def for_robot(cls, robot: RobotParameters, params: PdHopParameters | None = None) -> "PdHopPolicy":
        return cls(params, robot=robot.name, torque_limit=robot.nominal_torque_limit)

    def output(self, x: Any) -> PolicyOutputTerms:
        x = _check_state(x)
        phase = "stance" if x[CONTACT] > 0.5 else "flight"
        K = self._K[phase].copy()
        x_hat = x.copy()
        x_hat[PHI_H], x_hat[PHI_K] = self._target[phase]
        x_hat[PHI_H_DOT] = x_hat[PHI_K_DOT] = 0.0
        u = np.clip(K @ (x - x_hat), -self.torque_limit, self.torque_limit)
        return PolicyOutputTerms(np.zeros(ACTION_DIM), K, x_hat, u)

    def outputs(self, states: Any) -> PolicyOutputTerms:
        x = _check_batch(states)
        stance = x[:, CONTACT] > 0.5
        K = np.where(stance[:, None, None], self._K["stance"], self._K["flight"])
        target = np.where(stance[:, None], self._target["stance"], self._target["flight"])
        x_hat = x.copy()
        x_hat[:, PHI_H], x_hat[:, PHI_K] = target[:, 0], target[:, 1]
        x_hat[:, PHI_H_DOT] = x_hat[:, PHI_K_DOT] = 0.0
        u = np.clip(np.einsum("nij,nj->ni", K, x - x_hat), -self.torque_limit, self.torque_limit)
        return PolicyOutputTerms(np.zeros((len(x), ACTION_DIM)), K, x_hat, u)

    def tensors(self) -> dict[str, FloatArray]:
        return {}

    def parameters(self) -> dict[str, Any]:
        return self.params.to_dict()


POLICY_CLASSES: dict[str, type[Policy]] = {
    cls.kind: cls for cls in (FeedbackNetPolicy, TorqueNetPolicy, TvlgPolicy, PdHopPolicy)
}
