"""The iLQR's policy files: a :class:`hopper_common.policy.tvlg.TvlgPolicy` (``eq:ilqr_policy``) as ``.npz``.

    p(u_t | x_t) = N(k_t + K_t (x_t - x_hat_t), Sigma_t)

``k`` (T, 2) is the feedforward torque, ``K`` (T, 2, 7) the feedback gains, ``x_hat`` (T, 7) the
desired (nominal) state and ``sigma`` (T, 2, 2) the exploration covariance. Stored as ``.npz`` of
plain float arrays (never pickled objects), so ``np.load(..., allow_pickle=False)`` reads it; the
optimisation writes one per iteration. The stack-wide ``*.policy.safetensors`` of the same policy
is :mod:`hopper_common.policy.file`'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hopper_common.policy.base import PolicyError
from hopper_common.policy.file import PolicyFileError
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.state import ACTION_DIM, STATE_DIM
from hopper_learning.npz import read_plain_npz

FloatArray = NDArray[np.float64]

FORMAT_VERSION = 1
_ARRAY_FIELDS = ("k", "K", "x_hat", "sigma")


def save_npz(policy: TvlgPolicy, path: str | Path) -> Path:
    """Write the policy as ``.npz`` (plain arrays; metadata as two string arrays)."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    keys = np.array(sorted(policy.metadata), dtype=np.str_)
    values = np.array([policy.metadata[key] for key in keys], dtype=np.str_)
    np.savez(
        path,
        format_version=np.array(FORMAT_VERSION),
        k=policy.k,
        K=policy.K,
        x_hat=policy.x_hat,
        sigma=policy.sigma,
        metadata_keys=keys,
        metadata_values=values,
    )
    return path


def load_npz(path: str | Path, **policy_options: Any) -> TvlgPolicy:
    """Read a policy written by :func:`save_npz`; errors name the file and the problem.

    ``policy_options`` are :class:`TvlgPolicy`'s keyword arguments (robot, torque_limit, ...); the
    robot defaults to the file's ``robot`` metadata.
    """
    arrays = read_plain_npz(path, "policy", PolicyFileError, FORMAT_VERSION)
    missing = [f"missing array {name!r}" for name in _ARRAY_FIELDS if name not in arrays]
    if missing:
        raise PolicyFileError(f"{path}: " + "; ".join(missing))
    keys = arrays.get("metadata_keys", np.array([], dtype=np.str_))
    values = arrays.get("metadata_values", np.array([], dtype=np.str_))
    if keys.shape != values.shape:
        raise PolicyFileError(f"{path}: metadata_keys and metadata_values differ in length")
    metadata = {str(a): str(b) for a, b in zip(keys, values)}
    if "robot" in metadata:  # the parameter set it was optimised on (older files: sim, the default)
        policy_options.setdefault("robot", metadata["robot"])
    try:
        return TvlgPolicy(*(arrays[name] for name in _ARRAY_FIELDS), metadata=metadata, **policy_options)
    except (PolicyError, ValueError, TypeError) as err:
        raise PolicyFileError(f"{path}: {err}") from None


def pd_hold_policy(
    x_target: FloatArray,
    horizon: int,
    kp: float,
    kd: float,
    sigma: float,
    joint_indices: tuple[tuple[int, int], ...],
    **policy_options: Any,
) -> TvlgPolicy:
    """Zero feedforward with joint PD feedback about ``x_target``: u_j = -kp e_j - kd e_dot_j.

    ``joint_indices`` pairs (angle index, rate index) per actuated joint, in action order;
    ``policy_options`` are :class:`TvlgPolicy`'s keyword arguments (robot, torque_limit, ...).
    """
    K = np.zeros((horizon, ACTION_DIM, STATE_DIM))
    for row, (angle, rate) in enumerate(joint_indices):
        K[:, row, angle] = -kp
        K[:, row, rate] = -kd
    x_hat = np.broadcast_to(np.asarray(x_target, dtype=float), (horizon, STATE_DIM)).copy()
    x_hat[:, [rate for _, rate in joint_indices]] = 0.0
    return TvlgPolicy(
        k=np.zeros((horizon, ACTION_DIM)),
        K=K,
        x_hat=x_hat,
        sigma=sigma * np.broadcast_to(np.eye(ACTION_DIM), (horizon, ACTION_DIM, ACTION_DIM)),
        **policy_options,
    )
