"""The figures of ``real_transfer`` (:mod:`hopper_learning.experiments.real_transfer`): the table's bars per
ground, and the true-state PHVS against the unknown damping with the oracle."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from hopper_learning.experiments.common import COLORS, LABELS


def plot(agg: Sequence[Mapping[str, Any]], path: Path, runs: int, duration_s: float) -> Path:
    """Bars per ground: each policy's CAN and physics rows (hatched), the paper's robot numbers as black marks,
    the CAN runs judged on the emulator's true states as white diamonds; "n fell" from the measured states."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ground_names = list(dict.fromkeys(a["ground"] for a in agg))
    bars = list(dict.fromkeys((a["policy"], a["path"]) for a in agg))
    width = 0.8 / max(len(bars), 1)
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, (role, route) in enumerate(bars):
        cells = {a["ground"]: a for a in agg if a["policy"] == role and a["path"] == route}
        x = np.array([g for g, name in enumerate(ground_names) if name in cells]) + (i - (len(bars) - 1) / 2) * width
        got = [cells[name] for name in ground_names if name in cells]
        ax.bar(x, [a["phvs_mean"] for a in got], width, yerr=[a["phvs_std"] for a in got], color=COLORS.get(role),
               hatch="//" if route == "physics" else None, alpha=0.6 if route == "physics" else 0.9,
               label=f"{LABELS.get(role, role)} ({route})", capsize=2)
        if route == "can":  # what the emulator's true states say of the same runs
            ax.plot(x, [a["phvs_true_mean"] for a in got], "D", ms=4, mfc="white", mec="k", ls="none")
        falls = [(xx, a) for xx, a in zip(x, got) if a["falls"]]
        for xx, a in falls:
            ax.annotate(f"{a['falls']} fell", (xx, a["phvs_mean"]), ha="center", va="bottom", fontsize=7)
        if route == bars[[b[0] for b in bars].index(role)][1]:  # the paper once per policy
            paper = [(xx, a["paper_phvs_mean"]) for xx, a in zip(x, got) if not math.isnan(a["paper_phvs_mean"])]
            if paper:
                ax.plot([q[0] for q in paper], [q[1] for q in paper], "k_", ms=14, mew=2)
    ax.plot([], [], "k_", ms=14, mew=2, label="paper (real robot)")
    ax.plot([], [], "D", ms=4, mfc="white", mec="k", ls="none", label="can: true state")
    ax.set_xticks(range(len(ground_names)), ground_names)
    ax.set_ylabel("PHVS [m^2/s^2]")
    ax.set_title(f"Transfer to the emulated real robot: {runs} runs x {duration_s:g} s per cell")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_damping(agg: Sequence[Mapping[str, Any]], path: Path, runs: int, duration_s: float) -> Path:
    """PHVS by the true states against the joint damping, one panel per ground, a line per policy x path
    x torque scale; a hollow marker where a run of the cell fell (by the true states); the oracle dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ground_names = list(dict.fromkeys(a["ground"] for a in agg))
    fig, axes = plt.subplots(1, len(ground_names), figsize=(max(5.5, 3.2 * len(ground_names)), 3.8), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], ground_names):
        cells = [a for a in agg if a["ground"] == name and isinstance(a["damping"], float)]
        for role, route, scale in dict.fromkeys((a["policy"], a["path"], a["torque_scale"]) for a in cells):
            line = sorted((a for a in cells if (a["policy"], a["path"], a["torque_scale"]) == (role, route, scale)),
                          key=lambda a: a["damping"])
            x = [a["damping"] for a in line]
            y = [a["phvs_true_mean"] for a in line]
            label = f"{LABELS.get(role, role)} ({route}{'' if scale == 1.0 else f', k_t x{scale:g}'})"
            drawn = ax.errorbar(x, y, yerr=[a["phvs_true_std"] for a in line], color=COLORS.get(role), capsize=2,
                                ls="--" if route == "physics" else "-", marker="o" if scale == 1.0 else ("v" if scale < 1.0 else "^"),
                                ms=4, alpha=1.0 if scale == 1.0 else 0.6, label=label)
            fell = [(xx, yy) for xx, yy, a in zip(x, y, line) if a["falls_true"]]
            if fell:
                ax.plot(*zip(*fell), "o", ms=8, mfc="none", mec=drawn[0].get_color())
        known = sorted({(a["damping"], a["oracle_phvs"]) for a in cells if not math.isnan(a["oracle_phvs"])})
        if known:  # the reference: iLQR told the damping
            ax.plot(*zip(*known), "k:", marker="*", ms=7, label="oracle (iLQR told the damping)")
        ax.set_title(name)
        ax.set_xlabel("joint damping [N m s/rad]")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("PHVS by the true states [m^2/s^2]")
    axes[0][0].legend(fontsize=6)  # the first panel: flat, where the oracle is
    fig.suptitle(f"Transfer against the unknown damping\n{runs} runs x {duration_s:g} s per point; ring: a run fell",
                 fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
