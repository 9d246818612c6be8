"""Sample counts: fig:result_dyn_learning (dynamics samples) and PPO vs iLQR episodes.

Dynamics samples: iLQR from x0^1 for 0.5 s, 30 iterations, with 1..10 sampled rollouts per
iteration for the dynamics fit (GMM prior, 5 components), several seeds each, plus the ground-truth
reference (the simulator linearised by finite differences). PHVS of the final noise-free policy.

Sample efficiency: the episodes and wall time each method needs to reach a PHVS target. iLQR
episodes are iterations x rollouts per iteration of one policy (the paper's "250 episodes to
compute an iLQR policy"); PPO's are its training episodes (both starts). Curves are the
noise-free PHVS over 1 s: per iteration for iLQR (from its own start), every
``eval_every_episodes`` for PPO (mean of x0^1 and x0^2). The target is ``target_fraction`` of the
iLQR policies' final PHVS.

Convergence, the paper's "approximately 5000 episodes for PPO to converge" against "250 episodes"
per iLQR policy: per PPO seed, :func:`hopper_learning.baselines.learning_curves.episodes_to_converge` (the
episode after which the 100-episode moving average of the training return stays within 10 % of the
rise below its plateau, the mean return of the run's last 10 % of episodes); robot seconds are
episodes x T = 1 s as in the paper (the steps actually simulated are given too, early episodes end
sooner). The row ``PPO over seeds`` gives the median and range over the seeds and the ratio of the
median to iLQR's ``ilqr_iterations x ilqr_samples`` episodes per policy.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hopper_common.metrics import mean_std
from hopper_learning.baselines.learning_curves import episodes_to_reach, ilqr_curve, ppo_convergence, ppo_curve
from hopper_learning.experiments.common import Context, ExperimentOutput, Timer, markdown_table, write_csv


def dynamics_samples(ctx: Context, work: Path) -> ExperimentOutput:
    p = ctx.section("dynamics_samples")
    # The GMM prior's buffer: the optimiser's (None) or the last k iterations' rollouts at every count.
    buffer = p.get("prior_buffer_iterations")
    common = {"iterations": int(p["iterations"]), "steps": int(p["steps"]), "dynamics_source": "learned",
              "prior_buffer_iterations": None if buffer is None else int(buffer)}
    tasks = []
    for samples in p["samples"]:
        for s in range(int(p["seeds"])):
            tasks.append({"seed": ctx.seed + s, "samples": int(samples), **common,
                          "out": str(work / f"dyn_n{int(samples):02d}_s{ctx.seed + s}")})
    # The ablation: the same fits without the ridge prior (the paper: no usable model at any count).
    for samples in p.get("no_ridge_samples", []):
        for s in range(int(p["seeds"])):
            tasks.append({"seed": ctx.seed + s, "samples": int(samples), **common, "ridge": False,
                          "out": str(work / f"dyn_noridge_n{int(samples):02d}_s{ctx.seed + s}")})
    for s in range(int(p["ground_truth_seeds"])):
        tasks.append({"seed": ctx.seed + s, "samples": 1, "iterations": int(p["iterations"]), "steps": int(p["steps"]),
                      "dynamics_source": "ground_truth", "out": str(work / f"dyn_gt_s{ctx.seed + s}")})
    with Timer() as t:
        results = ctx.run("hopper_learning.experiments.sweep:dynamics_task", tasks, "dynamics samples")
    rows = [{k: v for k, v in r.items() if k != "out"} for r in results]
    return summarize_dynamics_samples(ctx, rows, t.elapsed)


def summarize_dynamics_samples(ctx: Context, rows: list[dict[str, Any]], elapsed: float) -> ExperimentOutput:
    """Tables and plot of the dynamics study from its per-run rows (``dynamics_samples_runs.csv``)."""
    p = ctx.section("dynamics_samples")
    raw = write_csv(rows, ctx.out_dir / "dynamics_samples_runs.csv")
    learned = [r for r in rows if r["dynamics_source"] == "learned" and r.get("ridge", True) in (True, "True")]
    unregularized = [r for r in rows if r["dynamics_source"] == "learned" and r.get("ridge", True) in (False, "False")]
    gt = [r["phvs"] for r in rows if r["dynamics_source"] == "ground_truth"]
    agg = []
    for samples in p["samples"]:
        vals = [r["phvs"] for r in learned if r["samples"] == int(samples)]
        m, sd = mean_std(vals)
        agg.append({"samples": int(samples), "phvs_mean": m, "phvs_std": sd, "runs": len(vals),
                    "liftoffs_mean": float(np.mean([r["liftoffs"] for r in learned if r["samples"] == int(samples)])),
                    **_prediction_errors([r for r in learned if r["samples"] == int(samples)])})
    no_ridge = []
    for samples in sorted({int(r["samples"]) for r in unregularized}):
        vals = [r for r in unregularized if int(r["samples"]) == samples]
        m, sd = mean_std([r["phvs"] for r in vals])
        no_ridge.append({"samples": samples, "phvs_mean": m, "phvs_std": sd, "runs": len(vals),
                         "liftoffs_mean": float(np.mean([r["liftoffs"] for r in vals])), **_prediction_errors(vals)})
    gm, gs = mean_std(gt)
    agg_csv = write_csv(agg + [{**a, "samples": f"{a['samples']} (no ridge)"} for a in no_ridge]
                        + [{"samples": "ground_truth", "phvs_mean": gm, "phvs_std": gs, "runs": len(gt)}],
                        ctx.out_dir / "dynamics_samples.csv")
    png = _plot_dyn(agg, gm, gs, ctx.out_dir / "dynamics_samples.png", no_ridge)
    table = markdown_table(["rollouts per iteration", "PHVS mean", "PHVS std", "runs", "lift-offs (mean)",
                            "one-step error (median)", "finite differences (median)"],
                           [[a["samples"], a["phvs_mean"], a["phvs_std"], a["runs"], a["liftoffs_mean"],
                             a["prediction_error_median"], a["prediction_error_fd_median"]] for a in agg]
                           + [[f"{a['samples']}, without the ridge prior", a["phvs_mean"], a["phvs_std"], a["runs"],
                               a["liftoffs_mean"], a["prediction_error_median"], a["prediction_error_fd_median"]]
                              for a in no_ridge]
                           + [["ground truth dynamics", gm, gs, len(gt), "", "", ""]])
    findings = {"by_samples": {a["samples"]: (a["phvs_mean"], a["phvs_std"]) for a in agg}, "ground_truth": (gm, gs),
                "without_ridge": {a["samples"]: (a["phvs_mean"], a["phvs_std"]) for a in no_ridge},
                "prediction_error": {a["samples"]: a["prediction_error_median"] for a in agg},
                "prediction_error_without_ridge": {a["samples"]: a["prediction_error_median"] for a in no_ridge}}
    return ExperimentOutput("dynamics_samples", "fig:result_dyn_learning: dynamics samples per iteration",
                            [agg_csv, raw], [png], table, findings, [], p, elapsed, len(rows))


def _prediction_errors(runs: list[dict[str, Any]]) -> dict[str, float]:
    """Median held-out one-step errors (``dynamics.prediction_error``) of the runs' last models."""
    out = {}
    for key in ("prediction_error", "prediction_error_fd"):
        values = [float(r[key]) for r in runs if r.get(key, "") not in ("", None) and math.isfinite(float(r[key]))]
        out[f"{key}_median"] = float(np.median(values)) if values else float("nan")
    return out


def _plot_dyn(agg, gm, gs, path, no_ridge=()):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax_err) = plt.subplots(1, 2, figsize=(11, 4))
    x = [a["samples"] for a in agg]
    ax_err.semilogy(x, [a["prediction_error_median"] for a in agg], "-o", label="learned (GMM prior + ridge)")
    ax_err.semilogy(x, [a["prediction_error_fd_median"] for a in agg], ":", color="k",
                    label="simulator finite differences, same nominal")
    if no_ridge:
        ax_err.semilogy([a["samples"] for a in no_ridge], [a["prediction_error_median"] for a in no_ridge], "s",
                        color="tab:red", label="GMM prior, no ridge prior")
    ax_err.set(xlabel="sampled rollouts per iteration", ylabel="unexplained share of the state change",
               title="held-out one-step prediction error (median)")
    ax_err.grid(alpha=0.3)
    ax_err.legend(fontsize=8)
    m = np.array([a["phvs_mean"] for a in agg])
    s = np.array([a["phvs_std"] for a in agg])
    ax.errorbar(x, m, yerr=s, fmt="-o", capsize=3, label="learned dynamics (GMM prior + ridge)")
    if no_ridge:
        ax.errorbar([a["samples"] for a in no_ridge], [a["phvs_mean"] for a in no_ridge],
                    yerr=[a["phvs_std"] for a in no_ridge], fmt="s", color="tab:red", capsize=3,
                    label="GMM prior, no ridge prior")
    if math.isfinite(gm):
        ax.axhline(gm, color="k", ls="--", label="ground-truth dynamics")
        ax.axhspan(gm - gs, gm + gs, color="k", alpha=0.1)
    ax.set_xlabel("sampled rollouts per iteration")
    ax.set_ylabel("PHVS of the final policy [m^2/s^2]")
    ax.set_title("fig:result_dyn_learning")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sample_efficiency(ctx: Context, ilqr_runs: Mapping[int, Mapping[str, Any]], ppo_progress: list[Path],
                      build_info: Mapping[str, Any] | None = None) -> ExperimentOutput:
    p = ctx.section("sample_efficiency")
    frac = float(p["target_fraction"])
    samples = int(p["ilqr_samples"])
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for x0, run in sorted(ilqr_runs.items()):
        curves[f"iLQR x0^{x0}"] = ilqr_curve(Path(run["out"]) / "metrics.csv", samples)
    for i, prog in enumerate(ppo_progress):
        curves[f"PPO seed {i}" if len(ppo_progress) > 1 else "PPO"] = ppo_curve(prog)
    ilqr_final = [float(c[2][np.isfinite(c[2])][-1]) for k, c in curves.items() if k.startswith("iLQR") and np.isfinite(c[2]).any()]
    target = frac * float(np.mean(ilqr_final)) if ilqr_final else math.nan
    rows, reach = [], {}
    for name, (e, w, v) in curves.items():
        rows += [{"method": name, "episodes": float(a), "wall_time_s": float(b), "phvs": float(c)} for a, b, c in zip(e, w, v)]
        r = episodes_to_reach(e, w, v, target, name)
        own = episodes_to_reach(e, w, v, frac * r.final_phvs, name) if math.isfinite(r.final_phvs) else r
        reach[name] = {"target": target, "episodes": r.episodes, "wall_time_s": r.wall_time_s, "final_phvs": r.final_phvs,
                       "total_episodes": r.total_episodes, "total_wall_time_s": r.total_wall_time_s,
                       "converged_episodes": own.episodes, "converged_wall_time_s": own.wall_time_s}
    csv_path = write_csv(rows, ctx.out_dir / "sample_efficiency.csv")
    png = _plot_curves(curves, target, ctx.out_dir / "sample_efficiency.png")

    def fmt(v, unit=""):
        return "never" if v is None else f"{v:.0f}{unit}" if unit == "" else f"{v:.1f}{unit}"

    table = markdown_table(
        ["method", f"episodes to PHVS {target:.3f}", "wall time to it", f"episodes to {frac:.0%} of own final",
         "final PHVS", "episodes run", "wall time run"],
        [[n, fmt(r["episodes"]), fmt(r["wall_time_s"], " s"), fmt(r["converged_episodes"]), r["final_phvs"],
          fmt(r["total_episodes"]), fmt(r["total_wall_time_s"], " s")] for n, r in reach.items()])
    convergence = ppo_convergence_rows(ppo_progress, int(p["ilqr_iterations"]) * samples)
    if convergence["seeds"]:
        table += "\n\n" + markdown_table(
            ["PPO run", "episodes to converge", "robot seconds (episodes x 1 s)", "steps simulated to it",
             "wall time to it", "plateau return", "episodes run", "ratio to iLQR episodes per policy"],
            [[r["run"], fmt(r["episodes"]), fmt(r["robot_seconds"], " s"), fmt(r["timesteps"]), fmt(r["wall_time_s"], " s"),
              f"{r['plateau']:.1f}", fmt(r["total_episodes"]), "" if r["ratio"] is None else f"{r['ratio']:.1f}x"]
             for r in convergence["seeds"] + ([convergence["summary"]] if convergence["summary"] else [])])
    notes = []
    built = {k: v for k, v in (build_info or {}).get("wall_time_s", {}).items() if v >= 1.0}
    if built:
        notes.append("wall time to build the policies here: " + ", ".join(f"{k} {v:.0f} s" for k, v in built.items()))
    notes.append("iLQR episodes: iterations x rollouts per iteration of one policy; its wall time is the optimiser's "
                 "(rollouts, fits, iLQR). PPO: training episodes over both starts, wall time without its evaluations.")
    return ExperimentOutput("sample_efficiency", "PPO vs iLQR: episodes to reach a PHVS", [csv_path], [png], table,
                            {"reach": reach, "target": target, "convergence": convergence}, notes, p, 0.0, 0)


def ppo_convergence_rows(ppo_progress: list[Path], ilqr_episodes: int) -> dict[str, Any]:
    """Episodes to convergence per PPO run and, over the runs, the median, range and ratio to iLQR."""
    seeds = []
    for i, prog in enumerate(ppo_progress):
        try:
            c = ppo_convergence(prog)
        except ValueError:  # too short a run (the quick preset) has no plateau to judge
            continue
        seeds.append({"run": f"PPO seed {i}" if len(ppo_progress) > 1 else "PPO", "progress_csv": str(prog),
                      "episodes": c.episodes, "robot_seconds": c.robot_seconds, "timesteps": c.timesteps,
                      "wall_time_s": c.wall_time_s, "plateau": c.plateau, "total_episodes": c.total_episodes,
                      "ratio": None if c.episodes is None else c.episodes / ilqr_episodes})
    done = [r["episodes"] for r in seeds if r["episodes"] is not None]
    summary = None
    if done:
        med = float(np.median(done))
        ok = [r for r in seeds if r["episodes"] is not None]

        def median(key: str, rows: list[dict[str, Any]]) -> float:
            return float(np.median([r[key] for r in rows]))

        summary = {"run": f"PPO over {len(seeds)} seeds (median; min-max {min(done)}-{max(done)}; "
                          f"{len(seeds) - len(done)} never)",
                   "episodes": med, "robot_seconds": med, "timesteps": median("timesteps", ok),
                   "wall_time_s": median("wall_time_s", ok), "plateau": median("plateau", seeds),
                   "total_episodes": median("total_episodes", seeds),
                   "ratio": med / ilqr_episodes, "min": min(done), "max": max(done)}
    return {"ilqr_episodes_per_policy": ilqr_episodes, "seeds": seeds, "summary": summary}


def _plot_curves(curves, target, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    for name, (e, w, v) in curves.items():
        ok = np.isfinite(v)  # the optimiser evaluates every few iterations only
        e, w, v = e[ok], w[ok], v[ok]
        ax1.plot(e, v, "-o" if len(e) < 60 else "-", ms=2, label=name)
        ax2.plot(w, v, "-o" if len(e) < 60 else "-", ms=2, label=name)
    for ax, xl in ((ax1, "episodes"), (ax2, "wall time [s]")):
        if math.isfinite(target):
            ax.axhline(target, color="k", ls=":", label=f"target {target:.3f}")
        ax.set_xscale("log")
        ax.set_xlabel(xl)
        ax.set_ylabel("noise-free PHVS over 1 s")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.suptitle("Sample efficiency: iLQR (per policy) vs PPO")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
