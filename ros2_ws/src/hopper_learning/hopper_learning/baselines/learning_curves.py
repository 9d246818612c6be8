"""Learning curves of the methods compared in "Comparison with Proximal Policy Optimization".

:func:`episodes_to_reach` answers "how many episodes and how much wall time does a method need to
reach a PHVS", for PPO's ``progress.csv`` and the iLQR optimiser's ``metrics.csv`` alike.

:func:`episodes_to_converge` is the paper's "approximately 5000 episodes for PPO to converge": the
episode after which the moving-average training return stays near its final plateau.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

PROGRESS_FIELDS = ("episode", "timesteps", "wall_time_s", "return", "length", "phvs_train",
                   "phvs_eval_x01", "phvs_eval_x02", "phvs_eval")


def read_progress(path: str | Path) -> dict[str, np.ndarray]:
    """``progress.csv`` as float columns (empty cells are NaN); the final summary row is dropped."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    rows = [r for r in rows if r.get("return", "") != ""]
    return {k: np.array([float(r[k]) if r[k] != "" else math.nan for r in rows]) for k in PROGRESS_FIELDS}


def plot_learning_curve(progress_csv: str | Path, path: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = read_progress(progress_csv)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    ep = p["episode"]
    if len(ep):
        ax1.plot(ep, p["return"], ".", ms=2, alpha=0.3, label="episode return")
        w = max(1, min(100, len(ep) // 10))
        ax1.plot(ep[w - 1:], np.convolve(p["return"], np.ones(w) / w, mode="valid"), label=f"mean of {w}")
        ax2.plot(ep, p["phvs_train"], ".", ms=2, alpha=0.3, label="training episode PHVS (noisy)")
        ok = np.isfinite(p["phvs_eval"])
        ax2.plot(ep[ok], p["phvs_eval_x01"][ok], "-o", ms=3, label="deterministic, x0^1")
        ax2.plot(ep[ok], p["phvs_eval_x02"][ok], "-o", ms=3, label="deterministic, x0^2")
        top = ax1.secondary_xaxis("top", functions=(
            lambda e: np.interp(e, ep, p["wall_time_s"]), lambda s: np.interp(s, p["wall_time_s"], ep)))
        top.set_xlabel("wall time [s]")
    ax1.set_ylabel("return")
    ax1.legend(fontsize=8)
    ax2.set_ylabel("PHVS")
    ax2.set_xlabel("episode")
    ax2.legend(fontsize=8)
    fig.suptitle("PPO learning curve")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


# --------------------------------------------------------------------------------------------
# Sample efficiency
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reach:
    """When a learning curve first reached a PHVS target (None: never)."""

    method: str
    target: float
    episodes: float | None
    wall_time_s: float | None
    final_phvs: float
    total_episodes: float
    total_wall_time_s: float


def episodes_to_reach(
    episodes: Sequence[float], wall_time_s: Sequence[float], values: Sequence[float], target: float, method: str = ""
) -> Reach:
    """The first point of a curve (episodes, wall time, PHVS) at or above ``target``; NaNs are skipped."""
    e, w, v = (np.asarray(a, dtype=float) for a in (episodes, wall_time_s, values))
    if not (e.shape == w.shape == v.shape):
        raise ValueError(f"curve columns differ in length: {e.shape}, {w.shape}, {v.shape}")
    ok = np.isfinite(v)
    e, w, v = e[ok], w[ok], v[ok]
    hit = np.flatnonzero(v >= target)
    final = float(v[-1]) if len(v) else math.nan
    total_e = float(e[-1]) if len(e) else 0.0
    total_w = float(w[-1]) if len(w) else 0.0
    if len(hit) == 0:
        return Reach(method, target, None, None, final, total_e, total_w)
    i = int(hit[0])
    return Reach(method, target, float(e[i]), float(w[i]), final, total_e, total_w)


CONVERGENCE_WINDOW = 100  # episodes of the moving average of the training return
CONVERGENCE_PLATEAU_FRACTION = 0.1  # the plateau: mean return of the run's last 10 % of episodes
CONVERGENCE_BAND = 0.1  # converged: within 10 % of the rise (start -> plateau) below the plateau, for good


@dataclass(frozen=True)
class Convergence:
    """When a learning curve converged, by the rule of :func:`episodes_to_converge` (None: never)."""

    episodes: int | None
    timesteps: float | None
    wall_time_s: float | None
    plateau: float
    start: float
    total_episodes: int

    @property
    def robot_seconds(self) -> float | None:
        """The paper's count: episodes x T (1 s each); the steps actually run are ``timesteps``."""
        return None if self.episodes is None else float(self.episodes)


def episodes_to_converge(returns: Sequence[float], timesteps: Sequence[float] | None = None,
                         wall_time_s: Sequence[float] | None = None, window: int = CONVERGENCE_WINDOW,
                         plateau_fraction: float = CONVERGENCE_PLATEAU_FRACTION,
                         band: float = CONVERGENCE_BAND) -> Convergence:
    """The episode after which the moving-average training return stays near its final plateau.

    The moving average is over ``window`` episodes (trailing; episodes in the order they ended over
    all workers). The plateau P is the mean return of the last ``plateau_fraction`` of the episodes
    (at least ``window``), the start S the first full window's average. Converged at the first
    episode E from which the moving average never again falls below P - band * (P - S): with the
    defaults, within 10 % of the whole rise below the plateau. A curve that never rose (P <= S) has
    not converged.
    """
    r = np.asarray(returns, dtype=float)
    n = len(r)
    if n < 2 * window:
        raise ValueError(f"episodes_to_converge needs at least {2 * window} episodes, got {n}")
    ma = np.convolve(r, np.ones(window) / window, mode="valid")  # ma[i]: episodes i .. i + window - 1
    plateau = float(np.mean(r[-max(window, int(round(plateau_fraction * n))):]))
    start = float(ma[0])
    episodes = ts = wall = None
    if plateau > start:
        below = np.flatnonzero(ma < plateau - band * (plateau - start))
        i = 0 if len(below) == 0 else int(below[-1]) + 1
        if i < len(ma):
            last = i + window - 1  # the episode that completes the first good window
            episodes = last + 1
            ts = None if timesteps is None else float(np.asarray(timesteps, dtype=float)[last])
            wall = None if wall_time_s is None else float(np.asarray(wall_time_s, dtype=float)[last])
    return Convergence(episodes, ts, wall, plateau, start, n)


def ppo_convergence(progress_csv: str | Path, **kwargs: Any) -> Convergence:
    """:func:`episodes_to_converge` of a PPO run's ``progress.csv``."""
    p = read_progress(progress_csv)
    return episodes_to_converge(p["return"], p["timesteps"], p["wall_time_s"], **kwargs)


def ppo_curve(progress_csv: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(episodes, wall time, deterministic PHVS mean of x0^1 and x0^2) at PPO's evaluation points."""
    p = read_progress(progress_csv)
    ok = np.isfinite(p["phvs_eval"])
    return p["episode"][ok], p["wall_time_s"][ok], p["phvs_eval"][ok]


def ilqr_curve(metrics_csv: str | Path, samples_per_iteration: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(episodes, wall time, noise-free PHVS) per iteration of an ``optimize`` run's metrics.csv.

    Episodes count the rollouts the dynamics fit used (iterations x samples, the paper's count;
    the noise-free evaluation rollout per iteration is bookkeeping, not learning data).
    """
    with open(metrics_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    it = np.array([float(r["iteration"]) for r in rows])
    wall = np.cumsum([float(r["t_iteration_s"] or 0.0) for r in rows])
    ph = np.array([float(r["phvs_eval"]) if r["phvs_eval"] != "" else math.nan for r in rows])
    return it * samples_per_iteration, wall, ph


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
