"""PNG plots of an optimisation run folder (metrics.csv, final_rollout.npz) and of a distillation's loss curves."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hopper_common.robot import SIM
from hopper_common.state import H, foot_height


def _column(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) if r.get(key, "") not in ("", None) else np.nan for r in rows])


def plot_run(run_dir: str | Path, reference_dir: str | Path | None = None) -> Path:
    """Write ``run_dir/run.png``: learning curves (optionally against a reference run) and the final hop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    runs = [("learned" if reference_dir else run_dir.name, run_dir)]
    if reference_dir is not None:
        runs.append(("ground truth", Path(reference_dir)))
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for label, folder in runs:
        rows = list(csv.DictReader(open(folder / "metrics.csv")))
        it = _column(rows, "iteration")
        axes[0, 0].plot(it, _column(rows, "phvs_samples"), label=f"{label}: samples (horizon)")
        ev = _column(rows, "phvs_eval")
        axes[0, 0].plot(it[np.isfinite(ev)], ev[np.isfinite(ev)], "o-", label=f"{label}: mean policy, 1 s")
        cost_eval = _column(rows, "cost_eval")
        axes[0, 1].plot(it[np.isfinite(cost_eval)], cost_eval[np.isfinite(cost_eval)], "o-", ms=3,
                        label=f"{label}: noise-free cost, 1 s")
        axes[0, 1].plot(it, _column(rows, "horizon") / 10.0, ":", label=f"{label}: horizon / 10 steps")
        axes[1, 0].semilogy(it, _column(rows, "eta"), label=f"{label}: eta")
        axes[1, 0].semilogy(it, _column(rows, "kl"), "--", label=f"{label}: KL")
        final = np.load(folder / "final_rollout.npz")["states"]
        t = np.arange(len(final)) * 0.01
        axes[1, 1].plot(t, final[:, H], label=f"{label}: hip height h")
        axes[1, 1].plot(t, foot_height(final, SIM), ":", label=f"{label}: foot height")
    axes[0, 0].set(xlabel="iteration", ylabel="PHVS [m^2/s^2]", title="eq:policy_perf_metric")
    axes[0, 1].set(xlabel="iteration", ylabel="eq:cost_hopper_jump summed", title="cost and adaptive receding horizon")
    axes[1, 0].set(xlabel="iteration", title="trust region")
    axes[1, 1].set(xlabel="t [s]", ylabel="m", title="final policy, noise-free rollout")
    for ax in axes.flat:
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = run_dir / "run.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_loss_curves(results: Mapping[str, Any], path: Path) -> Path:
    """``path``: each trained net's training and held-out losses by batch (``distill.training.TrainedNet``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(6 * len(results), 4), squeeze=False)
    for ax, (kind, result) in zip(axes[0], results.items()):
        h = result.history
        ax.semilogy(h.batches, h.train_loss, label="train loss")
        if h.held_out:
            keys = ["loss_k", "loss_K", "loss_x_hat"] if kind == "feedback_net" else ["loss"]
            for key in keys:
                ax.semilogy(h.batches, [m[key] for m in h.held_out], "--", label=f"held-out {key}")
            ax.semilogy(h.batches, [m["torque_rmse"] ** 2 for m in h.held_out], ":",
                        label="held-out torque MSE per joint")
        ax.set_title(kind)
        ax.set_xlabel("batch")
        ax.set_ylabel("loss (eq:loss_nn_feedback)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
