"""Phase-aligned distillation labels: a state is labelled by the time step whose nominal state it is.

The iLQR policies are time-indexed (``eq:ilqr_policy``): u_t = k_t + K_t (x_t - x_hat_t). The paper
labels every visited state x_t^i with the terms of its own time step t. Under the rollout's noise
(Sigma_t = gamma I) the hop drifts in time: a push-off that comes 30 ms late puts stance states
under the labels of the flight phase, and the time-independent network is asked to output two
different commands for one state. On the paper-settings data the labels of the same state then
contradict each other, and nets trained on all noise levels hopped worse (train.py's module doc).

Here the label of x_t^i is taken from the step t* of the same policy, within ``window`` steps of
t, whose nominal state x_hat_t* is nearest to x_t^i (positions and rates scaled by their spread in
the data; a step whose nominal contact flag differs is taken only if no step in the window has
the same flag), with ties going to the own step t. The command label is recomputed from the
aligned terms, g = k_t* + K_t* (x_t^i - x_hat_t*), so the torque network learns the same command
the feedback network's terms give. A state on its nominal trajectory keeps its own label. This is
our addition, not the paper's; ``align_labels_window: null`` in ``config/train.yaml`` restores the
paper's labels.

Which rollouts share a policy is read from the labels themselves: rollouts of one time-indexed
policy carry the same (k_t, K_t, x_hat_t) at every step they share, whatever their bag names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hopper_common.state import CONTACT

from .distill_data import DistillDataset

FloatArray = NDArray[np.float64]

# A different nominal contact flag weighs more than any distance between states of one phase can.
_CONTACT_MISMATCH_COST = 1e6
# Makes the own step win a tie, and a nearer step win over a farther one at equal distance.
_SHIFT_COST = 1e-3
_CHUNK = 8192  # samples per vectorised block: bounds memory at ~chunk x (2 window + 1) x 7 floats


@dataclass(frozen=True)
class AlignmentStats:
    """What the alignment changed: share of relabelled samples, mean |t* - t|, policies found."""

    window: int
    policies: int
    relabelled_fraction: float
    mean_abs_shift: float

    def to_dict(self) -> dict[str, float | int]:
        return {"window": self.window, "policies": self.policies,
                "relabelled_fraction": self.relabelled_fraction, "mean_abs_shift": self.mean_abs_shift}


@dataclass
class _PolicyTable:
    k: FloatArray  # (T, 2)
    K: FloatArray  # (T, 2, 7)
    x_hat: FloatArray  # (T, 7)

    def agrees_with(self, k: FloatArray, K: FloatArray, x_hat: FloatArray) -> bool:
        n = min(len(k), len(self.k))
        return (np.array_equal(k[:n], self.k[:n]) and np.array_equal(K[:n], self.K[:n])
                and np.array_equal(x_hat[:n], self.x_hat[:n]))

    def extend_with(self, k: FloatArray, K: FloatArray, x_hat: FloatArray) -> None:
        if len(k) > len(self.k):
            self.k, self.K, self.x_hat = k, K, x_hat


def _rollout_indices(data: DistillDataset) -> list[NDArray[np.int64]]:
    """Sample indices of each rollout, in time order (dataset_from_rollouts writes them so)."""
    order = np.argsort(data.rollout, kind="stable")
    ids, starts = np.unique(data.rollout[order], return_index=True)
    return np.split(order, starts[1:]) if len(ids) else []


def align_labels(data: DistillDataset, window: int) -> tuple[DistillDataset, AlignmentStats]:
    """The data set with every state's (k, K, x_hat, g) taken from its nearest nominal step (module doc)."""
    if window < 0:
        raise ValueError(f"the alignment window must be >= 0 steps, got {window}")
    rollouts = _rollout_indices(data)
    tables: list[_PolicyTable] = []
    membership: list[int] = []
    for idx in rollouts:
        k, K, x_hat = data.k[idx], data.K[idx], data.x_hat[idx]
        for p, table in enumerate(tables):
            if table.agrees_with(k, K, x_hat):
                table.extend_with(k, K, x_hat)
                break
        else:
            p = len(tables)
            tables.append(_PolicyTable(k, K, x_hat))
        membership.append(p)

    spread = data.states[:, :CONTACT].std(axis=0) if len(data) else np.ones(CONTACT)
    scale = 1.0 / np.where(spread > 0.0, spread, 1.0)
    k, K, x_hat = data.k.copy(), data.K.copy(), data.x_hat.copy()
    shift = np.zeros(len(data), dtype=np.int64)
    offsets = np.arange(-window, window + 1)
    for idx, p in zip(rollouts, membership):
        table = tables[p]
        for start in range(0, len(idx), _CHUNK):
            rows = idx[start:start + _CHUNK]
            own = np.arange(start, start + len(rows))
            candidates = np.clip(own[:, None] + offsets[None, :], 0, len(table.k) - 1)
            nominal = table.x_hat[candidates]  # (n, 2 window + 1, 7)
            x = data.states[rows]
            cost = (((x[:, None, :CONTACT] - nominal[..., :CONTACT]) * scale) ** 2).sum(axis=-1)
            cost += _CONTACT_MISMATCH_COST * ((x[:, None, CONTACT] > 0.5) != (nominal[..., CONTACT] > 0.5))
            cost += _SHIFT_COST * np.abs(candidates - own[:, None])
            chosen = candidates[np.arange(len(rows)), np.argmin(cost, axis=1)]
            k[rows], K[rows], x_hat[rows] = table.k[chosen], table.K[chosen], table.x_hat[chosen]
            shift[rows] = chosen - own
    g = k + np.einsum("nij,nj->ni", K, data.states - x_hat)
    aligned = DistillDataset(data.states, g, k, K, x_hat, data.rollout, data.sources, data.warnings,
                             data.noise_levels)
    stats = AlignmentStats(window, len(tables), float(np.mean(shift != 0)) if len(data) else 0.0,
                           float(np.mean(np.abs(shift))) if len(data) else 0.0)
    return aligned, stats
