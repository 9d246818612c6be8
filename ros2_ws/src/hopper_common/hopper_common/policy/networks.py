"""The network policies in pure numpy: ``feedback_net`` (x -> k, K, x_hat) and ``torque_net`` (x -> u).

Both are a normalized-input MLP; ``feedback_net``'s 23 outputs are laid out ``k[2], K[2x7] row-major,
x_hat[7]`` (:data:`~hopper_common.policy.base.FEEDBACK_OUTPUT_DIM` and its slices), so the answer is the
terms of ``eq:ilqr_policy``; ``torque_net`` reports k = u, K = 0, x_hat = x so the identity still holds.
"""

from __future__ import annotations

from typing import Any, ClassVar, Sequence

import numpy as np

from ..robot import robot_parameters
from ..state import ACTION_DIM, STATE_DIM
from .base import (
    ACTIVATIONS,
    FEEDBACK_OUTPUT_DIM,
    GAINS_SLICE,
    K_SLICE,
    X_HAT_SLICE,
    FloatArray,
    Policy,
    PolicyError,
    PolicyOutputTerms,
    _check_batch,
    _check_state,
    _finite,
)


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
