"""fig:result_nominal_traj from a recorded run, plus its PHVS and a GIF.

Paper, "Interpreting the learned control structure": top, snapshots of the robot over time;
middle, the desired trajectories x_hat_theta(x_t) the feedback network outputs next to the
simulated ones (base height, hip and knee angle); bottom, the diagonal elements of the gain matrix
K_theta(x_t): the gain from the hip (knee) position error to the hip (knee) torque of
``u = k + K (x - x_hat)``. PHVS is ``eq:policy_perf_metric``.

CLI (``ros2 run hopper_learning nominal_traj_plot``, :mod:`hopper_learning.cli.nominal_traj_plot`)::

    nominal_traj_plot BAG -o OUT [--from-initial-state 1 | --start-stamp-ns N] [--duration 10]
                      [--robot sim] [--window 1.0] [--no-gif]

writes ``OUT/nominal_traj.png`` (the first ``--window`` seconds, the paper's 1 s),
``OUT/nominal_traj_full.png`` (the whole episode), ``OUT/hop.gif`` and ``OUT/summary.json``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from hopper_common.bag.read import BagError
from hopper_common.metrics import apex_indices, hop_count, phvs
from hopper_common.robot import RobotParameters, robot_parameters
from hopper_common.state import CONTACT, CONTROL_PERIOD_S, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, H
from hopper_controller.episode import Episode, episode_from_bag

# The hopper "falls" when its hip is less than this above the floor (paper, PPO comparison).
FALL_HIP_HEIGHT_M = 0.1


def summarize(episode: Episode, robot: RobotParameters) -> dict[str, Any]:
    """The run's numbers: PHVS (eq:policy_perf_metric), hops, apexes, torque use."""
    x = episode.states
    clearance = x[:, H] - episode.terrain[:, 0]
    low = np.flatnonzero(clearance < FALL_HIP_HEIGHT_M)
    apexes = apex_indices(x)
    apex_clearance = clearance[apexes]
    saturated = np.abs(episode.commands) >= robot.max_torque - 1e-12
    summary: dict[str, Any] = {
        "bag": str(episode.path),
        "policy": episode.policy,
        "robot": robot.name,
        "steps": episode.num_steps,
        "duration_s": episode.num_steps * CONTROL_PERIOD_S,
        "start_stamp_ns": int(episode.stamps_ns[0]),
        "initial_state": x[0].tolist(),
        "phvs": float(phvs(x)),
        "hops": hop_count(x),
        "apex_count": int(len(apexes)),
        "apex_clearance_mean_m": float(np.mean(apex_clearance)) if len(apexes) else None,
        "apex_clearance_max_m": float(np.max(apex_clearance)) if len(apexes) else None,
        "min_hip_clearance_m": float(np.min(clearance)),
        "first_low_hip_s": float(low[0] * CONTROL_PERIOD_S) if len(low) else None,
        "contact_fraction": float(np.mean(x[:, CONTACT] > 0.5)),
        "torque_saturated_fraction": float(np.mean(np.any(saturated, axis=1))),
        "warnings": list(episode.warnings),
    }
    return summary


def _snapshots(ax: Any, episode: Episode, robot: RobotParameters, t_end: float, count: int = 11) -> None:
    from hopper_sim.geometry import leg_points

    times = episode.times_s
    idx = np.unique(np.searchsorted(times, np.linspace(0.0, t_end, count)).clip(0, len(times) - 1))
    spacing = 2.2 * robot.thigh_length  # stick figures side by side, one per snapshot time
    for n, i in enumerate(idx):
        points = leg_points(episode.states[i], robot)
        offset = n * spacing
        floor = episode.terrain[i, 0]
        ax.plot([offset - spacing / 2, offset + spacing / 2], [floor, floor], color="0.55", lw=2)
        ax.plot(points[:, 0] + offset, points[:, 1], "-", color="tab:blue", lw=2)
        ax.plot(points[0, 0] + offset, points[0, 1], "o", color="k", ms=5)
        foot = "tab:red" if episode.states[i, CONTACT] > 0.5 else "tab:green"
        ax.plot(points[2, 0] + offset, points[2, 1], "o", color=foot, ms=4)
        ax.text(offset, floor - 0.035, f"{times[i]:.2f} s", ha="center", va="top", fontsize=7)
    ax.set_aspect("equal")
    ax.axis("off")


def plot_nominal_trajectory(
    run: Episode | Any,
    path: str | os.PathLike[str],
    robot: RobotParameters | str = "sim",
    window_s: float | None = None,
    title: str | None = None,
) -> Path:
    """Write fig:result_nominal_traj for the first ``window_s`` seconds (all when None).

    ``run`` is an :class:`~hopper_controller.episode.Episode` or a ``hopper_common.bag.rollout.Rollout``.
    """
    episode = run if isinstance(run, Episode) else Episode.from_rollout(run)
    if isinstance(robot, str):
        robot = robot_parameters(robot)
    if not episode.has_policy_terms:
        raise BagError(f"{episode.path}: no /hopper/policy_output in the episode, so no x_hat or K to plot")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_all = episode.times_s
    t_end = float(t_all[-1]) if window_s is None else min(float(window_s), float(t_all[-1]))
    n = int(np.searchsorted(t_all, t_end, side="right"))  # states in the window
    steps = max(1, min(n, episode.num_steps))
    t, x = t_all[:n], episode.states[:n]
    ts = t_all[:steps]
    assert episode.x_desired is not None and episode.K is not None
    x_hat, K = episode.x_desired[:steps], episode.K[:steps]
    contact = episode.states[:steps, CONTACT] > 0.5

    fig = plt.figure(figsize=(8.0, 9.5), constrained_layout=True)
    grid = fig.add_gridspec(5, 1, height_ratios=[1.2, 1, 1, 1, 1.2])
    _snapshots(fig.add_subplot(grid[0]), episode, robot, t_end)
    rows = [(H, "base height h [m]"), (PHI_H, "hip angle $\\phi_h$ [rad]"), (PHI_K, "knee angle $\\phi_k$ [rad]")]
    axes = []
    for r, (j, label) in enumerate(rows, start=1):
        ax = fig.add_subplot(grid[r], sharex=axes[0] if axes else None)
        ax.plot(t, x[:, j], color="tab:blue", lw=1.4, label="simulated")
        ax.plot(ts, x_hat[:, j], "--", color="tab:orange", lw=1.4, label="desired $\\hat{x}_\\theta(x_t)$")
        if j == H:
            ax.plot(t, episode.terrain[:n, 0], color="0.55", lw=1, label="floor")
        ax.set_ylabel(label)
        axes.append(ax)
    ax = fig.add_subplot(grid[4], sharex=axes[0])
    ax.plot(ts, K[:, 0, PHI_H], color="tab:purple", lw=1.4, label="$K_{h,\\phi_h}$ (hip torque / hip error)")
    ax.plot(ts, K[:, 1, PHI_K], color="tab:green", lw=1.4, label="$K_{k,\\phi_k}$ (knee torque / knee error)")
    ax.plot(ts, K[:, 0, PHI_H_DOT], ":", color="tab:purple", lw=1, label="$K_{h,\\dot\\phi_h}$")
    ax.plot(ts, K[:, 1, PHI_K_DOT], ":", color="tab:green", lw=1, label="$K_{k,\\dot\\phi_k}$")
    ax.set_ylabel("gain [N m / rad]")
    ax.set_xlabel("time [s]")
    axes.append(ax)
    for a in axes:  # stance phases shaded
        starts = np.flatnonzero(np.diff(np.concatenate([[0], contact.astype(int), [0]])) == 1)
        ends = np.flatnonzero(np.diff(np.concatenate([[0], contact.astype(int), [0]])) == -1)
        for s, e in zip(starts, ends):
            a.axvspan(ts[s], ts[min(e, steps - 1)] + CONTROL_PERIOD_S, color="0.9", zorder=0)
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    fig.suptitle(title or f"{episode.policy}: desired vs simulated, gain diagonal (shaded: stance)", fontsize=10)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def analyze_bag(
    bag: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    robot: str = "sim",
    from_initial_state: int | None = None,
    start_stamp_ns: int | None = None,
    duration_s: float | None = None,
    window_s: float = 1.0,
    gif: bool = True,
) -> dict[str, Any]:
    """Everything the main job shows for a run: figures, GIF, summary.json; returns the summary."""
    params = robot_parameters(robot)
    episode = episode_from_bag(bag, start_stamp_ns=start_stamp_ns, from_initial_state=from_initial_state,
                               duration_s=duration_s)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(episode, params)
    files = {}
    if episode.has_policy_terms:
        files["nominal_traj"] = str(plot_nominal_trajectory(episode, out / "nominal_traj.png", params, window_s))
        files["nominal_traj_full"] = str(plot_nominal_trajectory(episode, out / "nominal_traj_full.png", params))
    else:
        summary["warnings"].append("no policy outputs recorded: no nominal trajectory figure")
    if gif:
        from hopper_sim.render import write_gif

        files["gif"] = str(write_gif(episode.states, out / "hop.gif", params, terrain=episode.terrain, every=2))
    summary["files"] = files
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    return summary
