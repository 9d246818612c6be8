"""Phase-aligned distillation labels: a state is labelled by the time step whose nominal state it is.

The iLQR policies are time-indexed (``eq:ilqr_policy``): u_t = k_t + K_t (x_t - x_hat_t). The paper
labels every visited state x_t^i with the terms of its own time step t. Under the rollout's noise
(Sigma_t = gamma I) the hop drifts in time: a rollout that is ahead of its clock (an early
touch-down) puts its stance states under the labels of the flight phase, and the time-independent
network is asked to output two different commands for one state.

Here the label of x_t^i is taken from the step t* of the same policy, from ``behind_steps``
before t to ``ahead_steps`` after it, whose nominal state x_hat_t* is nearest to x_t^i; ties go to
the own step t, and a step whose nominal contact flag differs is taken only if no step in the
window has the same flag. The command label is recomputed from the aligned terms,
g = k_t* + K_t* (x_t^i - x_hat_t*), so the torque network learns the command the feedback
network's terms give. A state on its nominal trajectory keeps its own label.

Two choices (numbers: ``train.py`` module doc, seed-0 pipeline data):

- The window is asymmetric. A state that is behind its clock mostly keeps the clock's label,
  which drives it on into the next phase (the iLQR push comes on time). With a symmetric window
  (+-15) nets learnt to wait: on slopes re-drawn at every apex (up to 15 deg) they hopped 2-9 times
  in 5 s (4 of 4 seeds; ~18 on flat ground), with the paper's labels 8-21 times.
- The base height h is not part of the distance: it is measured in the world frame (the rail
  sensor), so a changed floor shifts it by centimetres at the same leg motion, and a phase read
  from h would be wrong on any other floor. Joint angles and rates, h_dot and the contact flag
  describe the phase. This one is argued, not measured: with and without h the nets of the
  symmetric window scored alike (0.192 / 0.187 mean PHVS, 2-9 / 4-7 hops on slopes).

Distances scale each coordinate by its spread in the data. This is our addition, not the paper's;
``align_labels: null`` in ``config/train.yaml`` restores the paper's labels.

Which rollouts share a policy is read from the labels themselves: rollouts of one time-indexed
policy carry the same (k_t, K_t, x_hat_t) at every step they share, whatever their bag names.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

from hopper_common.state import CONTACT, H
from hopper_learning.distill.data import DistillDataset

FloatArray = NDArray[np.float64]

# The coordinates the phase is read from: all but the contact flag and the world-frame base height.
PHASE_COORDINATES = tuple(i for i in range(CONTACT) if i != H)

# A different nominal contact flag weighs more than any distance between states of one phase can.
_CONTACT_MISMATCH_COST = 1e6
# Makes the own step win a tie, and a nearer step win over a farther one at equal distance.
_SHIFT_COST = 1e-3
_CHUNK = 8192  # samples per vectorised block: bounds memory at ~chunk x window x 7 floats


@dataclass(frozen=True)
class AlignmentConfig:
    """How far from its own step a state's label may come: ``behind_steps`` before, ``ahead_steps`` after."""

    ahead_steps: int = 15
    behind_steps: int = 5

    def __post_init__(self) -> None:
        for name in ("ahead_steps", "behind_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise ValueError(f"align_labels.{name} must be a whole number of steps >= 0, got {value!r}")


@dataclass(frozen=True)
class AlignmentStats:
    """What the alignment changed: share of relabelled samples, mean |t* - t|, policies found."""

    ahead_steps: int
    behind_steps: int
    policies: int
    relabelled_fraction: float
    mean_abs_shift: float

    def to_dict(self) -> dict[str, float | int]:
        return asdict(self)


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


def _policy_tables(data: DistillDataset) -> tuple[list[NDArray[np.int64]], list[_PolicyTable], list[int]]:
    """Each rollout's sample indices, the time-indexed policies found, and the policy of each rollout."""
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
    return rollouts, tables, membership


@dataclass(frozen=True)
class TeacherTerms:
    """One time-indexed policy of a data set: its start state and its terms per step (``eq:ilqr_policy``)."""

    start: FloatArray  # (7,) the first state of its first rollout
    k: FloatArray  # (T, 2)
    K: FloatArray  # (T, 2, 7)
    x_hat: FloatArray  # (T, 7)


def teacher_terms(data: DistillDataset) -> list[TeacherTerms]:
    """The time-indexed policies whose rollouts make up ``data`` (read from the labels, module doc)."""
    rollouts, tables, membership = _policy_tables(data)
    starts: dict[int, FloatArray] = {}
    for idx, p in zip(rollouts, membership):
        starts.setdefault(p, data.states[idx[0]].copy())
    return [TeacherTerms(starts[p], t.k, t.K, t.x_hat) for p, t in enumerate(tables)]


def align_labels(
    data: DistillDataset, config: AlignmentConfig = AlignmentConfig()
) -> tuple[DistillDataset, AlignmentStats]:
    """The data set with every state's (k, K, x_hat, g) taken from its nearest nominal step (module doc)."""
    rollouts, tables, membership = _policy_tables(data)
    phase = list(PHASE_COORDINATES)
    spread = data.states[:, phase].std(axis=0) if len(data) else np.ones(len(phase))
    scale = 1.0 / np.where(spread > 0.0, spread, 1.0)
    k, K, x_hat = data.k.copy(), data.K.copy(), data.x_hat.copy()
    shift = np.zeros(len(data), dtype=np.int64)
    offsets = np.arange(-config.behind_steps, config.ahead_steps + 1)
    for idx, p in zip(rollouts, membership):
        table = tables[p]
        for start in range(0, len(idx), _CHUNK):
            rows = idx[start:start + _CHUNK]
            own = np.arange(start, start + len(rows))
            candidates = np.clip(own[:, None] + offsets[None, :], 0, len(table.k) - 1)
            nominal = table.x_hat[candidates]  # (n, window, 7)
            x = data.states[rows]
            cost = (((x[:, None, phase] - nominal[..., phase]) * scale) ** 2).sum(axis=-1)
            cost += _CONTACT_MISMATCH_COST * ((x[:, None, CONTACT] > 0.5) != (nominal[..., CONTACT] > 0.5))
            cost += _SHIFT_COST * np.abs(candidates - own[:, None])
            chosen = candidates[np.arange(len(rows)), np.argmin(cost, axis=1)]
            k[rows], K[rows], x_hat[rows] = table.k[chosen], table.K[chosen], table.x_hat[chosen]
            shift[rows] = chosen - own
    g = k + np.einsum("nij,nj->ni", K, data.states - x_hat)
    aligned = DistillDataset(data.states, g, k, K, x_hat, data.rollout, data.sources, data.warnings,
                             data.noise_levels)
    moved = float(np.mean(shift != 0)) if len(data) else 0.0
    mean_shift = float(np.mean(np.abs(shift))) if len(data) else 0.0
    stats = AlignmentStats(config.ahead_steps, config.behind_steps, len(tables), moved, mean_shift)
    return aligned, stats
