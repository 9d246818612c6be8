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
every kind are read and written by :mod:`hopper_common.policy.file`; the kinds are
:mod:`hopper_common.policy.networks`, :mod:`~hopper_common.policy.tvlg` and :mod:`~hopper_common.policy.pd_hop`,
named in :data:`hopper_common.policy.kinds.POLICY_CLASSES`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ..robot import robot_parameters
from ..state import ACTION_DIM, STATE_DIM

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
