"""The distillation data set of paper Section IV, "Training procedure", built from rollout bags.

For every visited state x_t^i of every rollout the data set holds the iLQR policy's terms
k_t^i, K_t^i, x_hat_t^i and its noise-free command g_t^i = k_t^i + K_t^i (x_t^i - x_hat_t^i)
(``eq:ilqr_policy``): the supervision targets of ``eq:loss_nn_feedback``. Each sample remembers its
rollout so held-out data can be split by rollout, never by sample (neighbouring samples of one
rollout are nearly identical, so a per-sample split would measure interpolation only).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from hopper_common.bag.rollout import Rollout, read_rollout_episodes
from hopper_common.state import ACTION_DIM, STATE_DIM

FloatArray = NDArray[np.float64]

# Recorded u_mean farther than this from k + K (x - x_hat), other than held at the policy's torque
# limit, means the terms were not the ones that produced the command: worth a warning.
U_MEAN_TOLERANCE = 1e-6


class DistillDataError(ValueError):
    """Rollouts that cannot make a distillation data set; the message names the bag."""


@dataclass(frozen=True)
class DistillDataset:
    """M samples of (x, g, k, K, x_hat) with the rollout each came from."""

    states: FloatArray  # (M, 7)
    g: FloatArray  # (M, 2) noise-free command k + K (x - x_hat)
    k: FloatArray  # (M, 2)
    K: FloatArray  # (M, 2, 7)
    x_hat: FloatArray  # (M, 7)
    rollout: NDArray[np.int64]  # (M,) index into sources
    sources: tuple[str, ...] = ()  # one entry per rollout: its bag path (or a label)
    warnings: tuple[str, ...] = field(default=(), compare=False)
    # Per source: the covariance level gamma (Sigma_t = gamma I) the rollout was recorded with, NaN
    # where unknown (a bag not written by distill_rollouts); () for all unknown.
    noise_levels: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        m = len(self.states)
        shapes = {"states": (m, STATE_DIM), "g": (m, ACTION_DIM), "k": (m, ACTION_DIM),
                  "K": (m, ACTION_DIM, STATE_DIM), "x_hat": (m, STATE_DIM), "rollout": (m,)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise DistillDataError(f"{name} has shape {getattr(self, name).shape}, expected {shape}")
        if m and (self.rollout.min() < 0 or self.rollout.max() >= max(len(self.sources), 1)):
            raise DistillDataError(f"rollout ids must index the {len(self.sources)} sources")
        if self.noise_levels and len(self.noise_levels) != len(self.sources):
            raise DistillDataError(f"{len(self.noise_levels)} noise levels for {len(self.sources)} sources")

    def noise_level_of_sources(self) -> NDArray[np.float64]:
        """gamma per source (NaN where unknown)."""
        return np.asarray(self.noise_levels, dtype=float) if self.noise_levels else np.full(len(self.sources), np.nan)

    def __len__(self) -> int:
        return len(self.states)

    @property
    def num_rollouts(self) -> int:
        return len(np.unique(self.rollout))

    def select(self, mask: NDArray[np.bool_]) -> "DistillDataset":
        return DistillDataset(self.states[mask], self.g[mask], self.k[mask], self.K[mask],
                              self.x_hat[mask], self.rollout[mask], self.sources, self.warnings, self.noise_levels)


def u_mean_mismatch(g: FloatArray, u_mean: FloatArray) -> float:
    """How far a recorded action mean (T, 2) is from ``g = k + K (x - x_hat)`` held at a torque
    limit [N m]; 0 when it is that.

    The iLQR rollouts clip their mean to the nominal limit (Section II-C) and policy_node's policies
    hold theirs within ``torque_limit``; the bag records neither limit, so it is taken as the
    largest magnitude of the recorded mean, ``L = max |u_mean|``, and the mean must be
    ``clip(g, -L, L)``. (A mean that never saturates has ``L = max |g|``: it must be ``g``.)
    """
    if u_mean.size == 0:
        return 0.0
    if not np.isfinite(u_mean).all():
        return math.inf
    limit = float(np.abs(u_mean).max())
    return float(np.abs(u_mean - np.clip(g, -limit, limit)).max())


def dataset_from_rollouts(rollouts: Sequence[Rollout], sources: Sequence[str] | None = None) -> DistillDataset:
    """Every commanded state of every rollout, with its iLQR terms and g = k + K (x - x_hat)."""
    if not rollouts:
        raise DistillDataError("no rollouts given")
    names = tuple(sources) if sources is not None else tuple(str(r.path) for r in rollouts)
    if len(names) != len(rollouts):
        raise DistillDataError(f"{len(names)} source names for {len(rollouts)} rollouts")
    parts: dict[str, list[np.ndarray]] = {n: [] for n in ("states", "g", "k", "K", "x_hat", "rollout")}
    warnings: list[str] = []
    levels = [float(r.metadata["gamma"]) if isinstance(r.metadata.get("gamma"), (int, float)) else math.nan
              for r in rollouts]
    for i, (r, name) in enumerate(zip(rollouts, names)):
        if not r.has_policy_terms:
            raise DistillDataError(f"{name}: the rollout has no policy output (k, K, x_hat) to distill")
        x = r.states[:-1]  # the last state has no command
        g = r.k + np.einsum("tij,tj->ti", r.K, x - r.x_desired)
        mismatch = 0.0 if r.u_mean is None else u_mean_mismatch(g, r.u_mean)
        if mismatch > U_MEAN_TOLERANCE:
            warnings.append(f"{name}: recorded u_mean differs from k + K (x - x_hat) by up to {mismatch:.3g} N m")
        warnings.extend(r.warnings)
        parts["states"].append(x)
        parts["g"].append(g)
        parts["k"].append(r.k)
        parts["K"].append(r.K)
        parts["x_hat"].append(r.x_desired)
        parts["rollout"].append(np.full(len(x), i, dtype=np.int64))
    arrays = {n: np.concatenate(v) for n, v in parts.items()}
    return DistillDataset(**arrays, sources=names, warnings=tuple(warnings), noise_levels=tuple(levels))


def dataset_from_bags(paths: Iterable[str | os.PathLike[str]]) -> DistillDataset:
    """Read the episodes of rollout bags and recordings (``hopper_common.bag.rollout.read_rollout_episodes``)
    into one data set."""
    bag_paths = [Path(p) for p in paths]
    if not bag_paths:
        raise DistillDataError("no bags given")
    recordings = [read_rollout_episodes(p) for p in bag_paths]
    rollouts = [r for rec in recordings for r in rec.episodes]
    names = [str(rec.path) if len(rec.episodes) == 1 else f"{rec.path} episode {r.episode}"
             for rec in recordings for r in rec.episodes]
    return dataset_from_rollouts(rollouts, names)


def concatenate(first: DistillDataset, second: DistillDataset) -> DistillDataset:
    """Both data sets as one, the second's rollouts numbered after the first's sources."""
    levels_first = first.noise_levels or (math.nan,) * len(first.sources)
    levels_second = second.noise_levels or (math.nan,) * len(second.sources)
    return DistillDataset(
        np.concatenate([first.states, second.states]), np.concatenate([first.g, second.g]),
        np.concatenate([first.k, second.k]), np.concatenate([first.K, second.K]),
        np.concatenate([first.x_hat, second.x_hat]),
        np.concatenate([first.rollout, second.rollout + len(first.sources)]),
        first.sources + second.sources, first.warnings + second.warnings,
        tuple(levels_first) + tuple(levels_second))


def restrict_noise(data: DistillDataset, max_noise_level: float | None) -> DistillDataset:
    """The rollouts recorded with gamma <= ``max_noise_level`` (None: all); unknown levels are an error."""
    if max_noise_level is None:
        return data
    levels = data.noise_level_of_sources()
    used = np.unique(data.rollout)
    unknown = [data.sources[i] for i in used if not np.isfinite(levels[i])]
    if unknown:
        raise DistillDataError(
            f"max_noise_level {max_noise_level} needs the noise level of every rollout, and {len(unknown)} have "
            f"none (e.g. {unknown[0]}: not written by distill_rollouts); set max_noise_level: null to use all")
    kept = levels[data.rollout] <= max_noise_level + 1e-9
    if not kept.any():
        raise DistillDataError(f"no rollout has gamma <= {max_noise_level} (levels {sorted(set(levels[used].tolist()))})")
    return data.select(kept)


def split_by_rollout(
    data: DistillDataset, holdout_fraction: float, rng: np.random.Generator
) -> tuple[DistillDataset, DistillDataset | None]:
    """(train, held-out) with whole rollouts on each side; held-out is None for a fraction of 0."""
    if not 0.0 <= holdout_fraction < 1.0:
        raise DistillDataError(f"holdout_fraction must be in [0, 1), got {holdout_fraction}")
    ids = np.unique(data.rollout)
    n_held = int(round(holdout_fraction * len(ids)))
    if holdout_fraction > 0 and n_held == 0 and len(ids) > 1:
        n_held = 1
    if n_held == 0:
        return data, None
    if n_held >= len(ids):
        raise DistillDataError(f"cannot hold out {n_held} of {len(ids)} rollouts and still train")
    held = rng.choice(ids, size=n_held, replace=False)
    mask = np.isin(data.rollout, held)
    return data.select(~mask), data.select(mask)
