"""Does the recipe hold across seeds? The whole pipeline once per seed, and what its nets do.

Per seed ``S``: ``pipeline --out WORK/seed_S --seed S`` (resumable: a finished run folder is reused),
then

- the mean PHVS (``eq:policy_perf_metric``) over the pipeline's own evaluation cells (x0^1, x0^2 x
  beta 0, 0.1, 0.2, 0.3) of the iLQR teachers, the feedback net and the torque net, and each net's
  ratio to the teachers: the distillation's score on that seed; the same ratio per start state
  (``*_ratio_x01``, ``*_ratio_x02``) and over the noisy cells alone (``*_ratio_noisy``, beta > 0:
  their draws come from the evaluation's noise stream, which the member selection never sees, while
  a noise-free cell is one deterministic rollout that a selection scoring the first second from x0
  (``selection.start_window_s``) has already run);
- the nets' falls in those cells;
- each net for ``duration_s`` (10 s) without noise from x0^1 and x0^2: PHVS and hops (a net that
  chatters makes many tiny hops at a low PHVS) and whether it fell; the same from standing at rest
  (x0^3, ``*_x03_*``: whether the net starts hopping by itself, where a net that only learnt the
  paper's airborne starts may stand for ever);
- the feedback net's desired base height x_hat_h (min, max) along its first second from x0^1;
- the teachers' own-joint stiffness -K_hip,phi_h and -K_knee,phi_k (N m/rad; a PD hold of kp has
  K = -kp) over the optimised horizon: min, median, max over both teachers;
- the share of the teachers' stance steps (nominal in contact, per joint) whose nominal torque k_t is
  at the policy's limit: those rows of K_t are zero by the box QP (Tassa et al., Section II-C), so this
  share says how much of the stance can have no feedback at all;
- the pipeline's wall time.

Seeds run as tasks of the experiments' process pool or Ray (one pipeline per task, its stages
in-process), so a cluster runs them side by side.
"""

from __future__ import annotations

import csv
import re
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from hopper_common.state import CONTACT, PHI_H, PHI_K, REST_INDEX
from hopper_learning.experiments.common import Context, ExperimentOutput, Timer, markdown_table, write_csv

NETS = ("feedback_net", "torque_net")
X0S = (1, 2)
LONG_RUN_STARTS = (*X0S, REST_INDEX)
COLUMNS = ("seed", "ilqr_phvs", "feedback_phvs", "torque_phvs", "feedback_ratio", "torque_ratio",
           "feedback_falls", "torque_falls", "ilqr_falls", "noise_rollouts")


def parse_seeds(spec: str | int | Sequence[int]) -> list[int]:
    """``"0-9"``, ``"0,3,5-7"``, an int or a list -> sorted distinct seeds."""
    if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        return [int(spec)]
    if isinstance(spec, (list, tuple)):
        seeds = [int(s) for s in spec]
    else:
        seeds = []
        for part in str(spec).split(","):
            m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
            if not m:
                raise ValueError(f"seeds {spec!r}: expected e.g. 0-9 or 0,2,5-7")
            lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
            if hi < lo:
                raise ValueError(f"seeds {spec!r}: range {lo}-{hi} is empty")
            seeds.extend(range(lo, hi + 1))
    if not seeds or any(s < 0 for s in seeds):
        raise ValueError(f"seeds {spec!r}: need at least one seed, all >= 0")
    return sorted(set(seeds))


def own_joint_stiffness(policy: Any) -> np.ndarray:
    """-K_hip,phi_h and -K_knee,phi_k per step (T, 2) of an optimised TVLG policy."""
    return np.stack([-policy.K[:, 0, PHI_H], -policy.K[:, 1, PHI_K]], axis=1)


def clamped_steps(policy: Any) -> np.ndarray:
    """(T, 2): where an optimised TVLG policy's nominal torque k_t is at its torque limit.

    The box QP clamps these controls and zeroes their rows of K_t, so the teacher has no feedback on
    that joint there (eq:ilqr_policy with Tassa et al.'s rule)."""
    return np.abs(policy.k) >= policy.torque_limit * (1.0 - 1e-9)


def stance_clamped_share(policy: Any) -> float:
    """Share of the (stance step, joint) pairs of a teacher whose nominal torque is clamped."""
    stance = policy.x_hat[:, CONTACT] >= 0.5
    return float(clamped_steps(policy)[stance].mean()) if stance.any() else 0.0


def noise_cell_scores(table_csv: Path) -> dict[str, Any]:
    """Mean PHVS and falls per policy over the pipeline's evaluation cells (phvs_table.csv)."""
    with open(table_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{table_csv}: empty evaluation table")
    out: dict[str, Any] = {}
    for policy in ("ilqr",) + NETS:
        mine = [r for r in rows if r["policy"] == policy]
        if not mine:
            raise ValueError(f"{table_csv}: no rows of policy {policy!r}")
        short = policy.split("_")[0]
        out[f"{short}_phvs"] = float(np.mean([float(r["phvs_mean"]) for r in mine]))
        out[f"{short}_falls"] = int(sum(int(r["falls"]) for r in mine))
    out["noise_rollouts"] = int(sum(int(r["rollouts"]) for r in rows if r["policy"] == "ilqr"))
    out["feedback_ratio"] = out["feedback_phvs"] / out["ilqr_phvs"]
    out["torque_ratio"] = out["torque_phvs"] / out["ilqr_phvs"]
    subsets = {"x01": lambda r: int(r["x0"]) == 1, "x02": lambda r: int(r["x0"]) == 2,
               "noisy": lambda r: float(r["beta"]) > 0.0}
    for name, keep in subsets.items():
        teacher = sum(float(r["phvs_mean"]) for r in rows if r["policy"] == "ilqr" and keep(r))
        for net in NETS:
            mine = sum(float(r["phvs_mean"]) for r in rows if r["policy"] == net and keep(r))
            # cells the table does not hold (no noisy cell, or one start only) give no ratio
            out[f"{net.split('_')[0]}_ratio_{name}"] = mine / teacher if teacher > 0.0 else float("nan")
    return out


def seed_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """One seed: its pipeline (reused when done) and the measurements of the module doc."""
    from hopper_common.state import CONTROL_PERIOD_S, H
    from hopper_learning.evaluation import Scenario, load_any_policy, rollout, rollout_rng
    from hopper_learning.pipeline.config import FEEDBACK_FILE, TORQUE_FILE, load_pipeline_config
    from hopper_learning.pipeline.stages import Pipeline
    from hopper_learning.tvlg import load_npz

    seed, out = int(task["seed"]), Path(task["out"])
    config = load_pipeline_config(task.get("pipeline_config"), fast=bool(task.get("fast")),
                                  overrides={"seed": seed, "workers": 1, **(task.get("overrides") or {})})
    start = time.perf_counter()
    summary = Pipeline(out, config, progress=False).run()
    row: dict[str, Any] = {"seed": seed, **noise_cell_scores(out / "evaluation" / "phvs_table.csv")}
    files = {"feedback_net": out / FEEDBACK_FILE, "torque_net": out / TORQUE_FILE}
    duration = float(task["duration_s"])
    for net in NETS:
        policy = load_any_policy(files[net])
        short = net.split("_")[0]
        for x0 in LONG_RUN_STARTS:
            scenario = Scenario(initial=x0, duration_s=duration, record_terms=net == "feedback_net")
            result = rollout(policy, scenario, rollout_rng(seed, 90, x0))
            tag = f"{short}_x0{x0}"
            row[f"{tag}_phvs_10s"] = result.phvs
            row[f"{tag}_hops_10s"] = result.hops
            row[f"{tag}_fell_10s"] = result.failure or ""
            if net == "feedback_net" and x0 == 1:
                # its desired base height along the first second (the rail: 0-0.5 m)
                x_hat_h = result.terms["x_hat"][:round(1.0 / CONTROL_PERIOD_S), H]
                row["feedback_x_hat_h_min"], row["feedback_x_hat_h_max"] = float(x_hat_h.min()), float(x_hat_h.max())
    # Short names: x0^1, the start of the main job.
    row["feedback_phvs_10s"] = row["feedback_x01_phvs_10s"]
    row["feedback_hops_10s"] = row["feedback_x01_hops_10s"]
    teachers = [load_npz(out / f"ilqr_x0{x0}" / "policy.npz") for x0 in X0S]
    stiffness = np.concatenate([own_joint_stiffness(teacher) for teacher in teachers])
    row["teacher_kp_min"] = float(stiffness.min())
    row["teacher_kp_median"] = float(np.median(stiffness))
    row["teacher_kp_max"] = float(stiffness.max())
    row["teacher_stance_clamped_share"] = float(np.mean([stance_clamped_share(teacher) for teacher in teachers]))
    row["pipeline_wall_s"] = float(summary.get("wall_s_all_stages", 0.0))
    row["sweep_task_s"] = time.perf_counter() - start
    return row


def plot(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seeds = [r["seed"] for r in rows]
    x = np.arange(len(seeds))
    fig, (ax, ax_r) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, (key, label) in enumerate((("ilqr_phvs", "iLQR teachers"), ("feedback_phvs", "feedback net"),
                                      ("torque_phvs", "torque net"))):
        ax.bar(x + (i - 1) * 0.27, [r[key] for r in rows], 0.27, label=label)
    ax.set_ylabel("mean PHVS, 8 noise cells")
    ax.legend(fontsize=8)
    ax.set_title("seed sweep: the whole pipeline per seed")
    ax_r.plot(x, [r["feedback_ratio"] for r in rows], "o-", label="feedback net / iLQR")
    ax_r.plot(x, [r["torque_ratio"] for r in rows], "s--", label="torque net / iLQR")
    ax_r.axhline(0.95, color="grey", lw=0.8, ls=":")
    ax_r.axhline(0.85, color="grey", lw=0.8, ls="--")
    ax_r.set_ylabel("ratio to teachers")
    ax_r.set_xticks(x, [str(s) for s in seeds])
    ax_r.set_xlabel("seed")
    ax_r.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_teacher_gains(runs: Sequence[tuple[int, Path]], path: Path) -> Path:
    """Own-joint stiffness of each seed's x0^1 teacher over the hop, contact steps shaded, and a tick
    below the axis where a joint's nominal torque is at the limit (its gains zeroed by the box QP)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hopper_learning.tvlg import load_npz

    fig, axes = plt.subplots(len(runs), 1, figsize=(8, 1.4 * len(runs) + 0.6), sharex=True, squeeze=False)
    for ax, (seed, run) in zip(axes[:, 0], runs):
        policy = load_npz(run / "ilqr_x01" / "policy.npz")
        t = np.arange(policy.horizon) * 0.01
        stiffness = own_joint_stiffness(policy)
        contact = policy.x_hat[:, CONTACT] >= 0.5
        ax.fill_between(t, 0, 1, where=contact, transform=ax.get_xaxis_transform(), color="0.85", step="mid",
                        label="nominal in contact")
        ax.step(t, stiffness[:, 0], where="mid", label="hip -K(phi_h)")
        ax.step(t, stiffness[:, 1], where="mid", label="knee -K(phi_k)")
        clamped = clamped_steps(policy)
        top = float(max(stiffness.max(), 1.0))
        for joint, (color, label) in enumerate((("C0", "hip torque at limit"), ("C1", "knee torque at limit"))):
            ax.plot(t[clamped[:, joint]], np.full(int(clamped[:, joint].sum()), -0.08 * (joint + 1) * top), "|",
                    color=color, ms=4, label=label)
        ax.set_ylabel(f"seed {seed}\nN m/rad", fontsize=8)
    axes[0, 0].legend(fontsize=7, ncol=5, loc="upper right")
    axes[0, 0].set_title("the iLQR teachers' own-joint stiffness along their hop (x0^1)")
    axes[-1, 0].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def seed_sweep(ctx: Context, work: Path) -> ExperimentOutput:
    p = ctx.section("seed_sweep")
    seeds = parse_seeds(p["seeds"])
    tasks = [{"seed": s, "out": str(work / f"seed_{s}"), "duration_s": float(p["duration_s"]),
              "fast": bool(p.get("fast", False)), "pipeline_config": p.get("pipeline_config"),
              "overrides": p.get("pipeline_overrides") or {}} for s in seeds]
    with Timer() as t:
        rows = ctx.run("hopper_learning.experiments.seed_sweep:seed_task", tasks, "seed sweep")
    rows = sorted(rows, key=lambda r: r["seed"])
    csv_path = write_csv([{k: r[k] for k in COLUMNS} | r for r in rows], ctx.out_dir / "seed_sweep.csv")
    png = plot(rows, ctx.out_dir / "seed_sweep.png")
    gains_png = plot_teacher_gains([(r["seed"], work / f"seed_{r['seed']}") for r in rows],
                                   ctx.out_dir / "seed_sweep_teacher_gains.png")
    ratios = np.array([r["feedback_ratio"] for r in rows])
    torque_ratios = np.array([r["torque_ratio"] for r in rows])
    table = markdown_table(
        ["seed", "iLQR", "feedback", "torque", "fb/iLQR", "tq/iLQR", f"fb {p['duration_s']:g} s PHVS (hops) x0¹ / x0² / rest",
         "falls fb/tq/iLQR", "teacher kp min/med/max", "wall s"],
        [[r["seed"], f"{r['ilqr_phvs']:.3f}", f"{r['feedback_phvs']:.3f}", f"{r['torque_phvs']:.3f}",
          f"{r['feedback_ratio']:.2f}", f"{r['torque_ratio']:.2f}",
          f"{r['feedback_x01_phvs_10s']:.3f} ({r['feedback_x01_hops_10s']}{' fell' if r['feedback_x01_fell_10s'] else ''})"
          f" / {r['feedback_x02_phvs_10s']:.3f} ({r['feedback_x02_hops_10s']}{' fell' if r['feedback_x02_fell_10s'] else ''})"
          f" / {r['feedback_x03_phvs_10s']:.3f} ({r['feedback_x03_hops_10s']}{' fell' if r['feedback_x03_fell_10s'] else ''})",
          f"{r['feedback_falls']}/{r['torque_falls']}/{r['ilqr_falls']}",
          f"{r['teacher_kp_min']:.1f}/{r['teacher_kp_median']:.1f}/{r['teacher_kp_max']:.1f}",
          f"{r['pipeline_wall_s']:.0f}"] for r in rows])
    findings = {
        "seeds": seeds,
        "feedback_ratio_median": float(np.median(ratios)), "feedback_ratio_min": float(ratios.min()),
        "feedback_ratio_worst_seed": int(rows[int(ratios.argmin())]["seed"]),
        "torque_ratio_median": float(np.median(torque_ratios)), "torque_ratio_min": float(torque_ratios.min()),
        "feedback_phvs_10s_min": float(min(r["feedback_x01_phvs_10s"] for r in rows)),
        "feedback_fell_10s": [r["seed"] for r in rows if r["feedback_x01_fell_10s"]],
        # nets that do not hop from standing at rest: fewer than one hop per second over the long run
        "feedback_stands_at_rest": [r["seed"] for r in rows if r["feedback_x03_hops_10s"] < float(p["duration_s"])],
        "teacher_stance_clamped_share_median": float(np.median([r["teacher_stance_clamped_share"] for r in rows])),
    }
    for part in ("x01", "x02", "noisy"):
        values = np.array([r[f"feedback_ratio_{part}"] for r in rows])
        findings[f"feedback_ratio_{part}_median"] = float(np.median(values))
        findings[f"feedback_ratio_{part}_min"] = float(values.min())
    notes = [f"feedback net / iLQR over seeds: median {findings['feedback_ratio_median']:.2f}, worst "
             f"{findings['feedback_ratio_min']:.2f} (seed {findings['feedback_ratio_worst_seed']}); torque net median "
             f"{findings['torque_ratio_median']:.2f}, worst {findings['torque_ratio_min']:.2f}",
             "the same ratio, median / worst: from x0¹ {:.2f} / {:.2f}, from x0² {:.2f} / {:.2f}, over the noisy cells "
             "alone {:.2f} / {:.2f}".format(*(findings[f"feedback_ratio_{part}_{stat}"]
                                             for part in ("x01", "x02", "noisy") for stat in ("median", "min"))),
             f"teachers' stance steps with a joint's nominal torque at the limit (its gains zeroed by the box QP): "
             f"median {100 * findings['teacher_stance_clamped_share_median']:.0f} % over seeds"]
    return ExperimentOutput("seed_sweep", "Seed sweep: the pipeline on every seed", [csv_path], [png, gains_png], table,
                            findings, notes, {"seeds": seeds, "duration_s": float(p["duration_s"]),
                                              "fast": bool(p.get("fast", False))},
                            t.elapsed, len(rows))
