"""One command for every experiment of the Results section: ``reports/README.md`` with plots and tables.

    report [--quick] [--policies DIR | --policy ROLE=FILE ...] [--ppo-run DIR] [--out reports]
           [--work runs/report] [--workers 2] [--ray-address ADDR|local] [--only NAME,...]

It builds the policies it was not given (iLQR x0^1/x0^2 with learned dynamics, the distilled
torque and feedback nets, PPO; :mod:`hopper_learning.experiments.policies`), runs the
experiments of :data:`hopper_learning.experiments.EXPERIMENTS`, and writes one Markdown page with
every plot and table, the paper's numbers beside ours, a verdict per claim of the paper, the
seeds and counts, the machine and the wall time of each step. ``--quick`` uses the CI counts of
``config/experiments.yaml`` (every path runs, the numbers mean nothing).
"""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from hopper_learning.experiments import EXPERIMENTS, run_experiment
from hopper_learning.experiments.common import (
    LABELS,
    ROLES,
    Context,
    ExperimentOutput,
    load_output,
    portable,
    relative_to_folder,
    save_output,
)

PAPER_TEXT = {
    "dynamics_samples": "PHVS rises with the rollouts per iteration up to 5, then stays; with 5 it is close to the "
                        "ground-truth dynamics; below 3 the spread is large (500 runs per count).",
    "noise_x01": "All policies lose PHVS as beta grows; torque and feedback nets about as good as iLQR; PPO similar, "
                 "usually slightly worse.",
    "noise_x02": "From x0^2 the feedback net is clearly better than iLQR, the torque net better than iLQR too; PPO "
                 "never better than the other nets.",
    "random_starts": "iLQR policies worst from random starts; the nets as good as from the trained starts; PPO "
                     "similar but always slightly worse.",
    "floor_drop": "The nets do very well for larger drops; PPO keeps a similar performance over drops but a lower PHVS.",
    "slope": "On slopes jumps fail by knee/hip collisions; PPO and torque net degrade on steep slopes; the feedback "
             "net is best overall.",
    "marathon": "Feedback net: time until fall about constant over max height, shorter with steeper slopes "
                "(9.4-9.6 s at 15°, 6.0-7.5 s at 60°). PPO: 10.0 s at 15° but 1.7-3.0 s at 45-60°.",
    "nominal_traj": "The robot tracks the desired joint positions with a slight delay; the own-joint gains drop "
                    "quickly at impact (compliant landing), stiffen for the push-off and stay stiff in flight.",
    "sample_efficiency": "About 5000 episodes for PPO to converge against 250 episodes per iLQR policy "
                         "(50 iterations x 5 rollouts); runtimes 5:40 min (PPO) vs 5 min (whole pipeline).",
    "real_transfer": "On the real robot (5 runs x 2 s) the three nets never failed; feedback net 0.182 ± 0.008 on flat "
                     "ground (torque 0.141, PPO 0.213), lower on slopes and the moving slope (0.121 ± 0.020).",
    "seed_sweep": "Not in the paper, which reports one training run: the recipe should give nets about as good as "
                  "their iLQR teachers (torque and feedback net similar to iLQR from x0^1, better from x0^2) on every seed.",
}


# --------------------------------------------------------------------------------------------
# Machine and provenance
# --------------------------------------------------------------------------------------------


def machine_info() -> dict[str, Any]:
    info: dict[str, Any] = {"platform": platform.platform(), "python": platform.python_version(),
                            "cpus": os.cpu_count()}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
        mem = Path("/proc/meminfo").read_text().splitlines()[0].split()
        info["memory_gib"] = round(int(mem[1]) / 2**20, 1)
    except OSError:
        pass
    from importlib.metadata import PackageNotFoundError, version

    versions = {}
    for dist in ("numpy", "torch", "stable-baselines3", "gymnasium", "pybullet", "scikit-learn", "ray"):
        try:
            versions[dist] = version(dist)
        except PackageNotFoundError:
            versions[dist] = "not installed"
    info["versions"] = versions
    from hopper_common.policy.file import git_revision

    rev, dirty = git_revision()
    info["git_revision"], info["git_dirty"] = rev, dirty
    return info


# --------------------------------------------------------------------------------------------
# Verdicts
# --------------------------------------------------------------------------------------------


def _pp(outputs: Mapping[str, ExperimentOutput], name: str) -> dict[str, Any]:
    out = outputs.get(name)
    return out.findings.get("per_policy", {}) if out else {}


def _mean(pp: Mapping[str, Any], role: str) -> float:
    return float(pp[role]["mean_over_x"]) if role in pp else math.nan


def _fmt_means(pp: Mapping[str, Any]) -> str:
    return ", ".join(f"{LABELS.get(r, r)} {v['mean_over_x']:.3f} ({v.get('falls', 0)}/{v.get('n', 0)} fell)"
                     for r, v in pp.items())


def _yes(flag: bool | None) -> str:
    return "n/a" if flag is None else ("yes" if flag else "no")


def verdicts(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """(claim, paper, ours with numbers, reproduced?) for every claim the experiments measured."""
    rows: list[tuple[str, str, str, str]] = []
    for verdict in (_dynamics_samples_verdict, _noise_verdicts, _random_starts_verdict, _floor_drop_verdict,
                    _slope_verdict, _marathon_verdict, _sample_efficiency_verdict, _nominal_traj_verdict,
                    _real_transfer_verdict):
        rows += verdict(outputs)
    return rows


def _dynamics_samples_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """fig:result_dyn_learning: PHVS grows with the rollouts per iteration."""
    rows: list[tuple[str, str, str, str]] = []

    d = outputs.get("dynamics_samples")
    if d and d.findings.get("by_samples"):
        by = d.findings["by_samples"]
        gm = d.findings["ground_truth"][0]
        low = [v[0] for k, v in by.items() if int(k) <= 2]
        high = [v[0] for k, v in by.items() if int(k) >= 5]
        ok = bool(low and high and np.mean(high) > np.mean(low) and (not math.isfinite(gm) or np.mean(high) >= 0.8 * gm))
        ours = ("PHVS by rollouts/iteration: " + ", ".join(f"{k}: {v[0]:.3f}±{v[1]:.3f}" for k, v in by.items())
                + f"; ground truth {gm:.3f}")
        rows.append(("Dynamics samples (fig:result_dyn_learning)", PAPER_TEXT["dynamics_samples"], ours,
                     _yes(ok) if low and high else "n/a (counts too small)"))
    return rows


def _noise_verdicts(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """fig:result_noise a and b: the nets against their teachers over the action noise."""
    rows: list[tuple[str, str, str, str]] = []
    for name, label in (("noise_x01", "Action noise from x0^1 (fig a)"), ("noise_x02", "Action noise from x0^2 (fig b)")):
        pp = _pp(outputs, name)
        if pp:
            il = f"ilqr_x0{1 if name == 'noise_x01' else 2}"
            nets = [_mean(pp, r) for r in ("torque_net", "feedback_net") if r in pp]
            ok = None
            if il in pp and nets:
                ok = min(nets) >= 0.9 * _mean(pp, il)
                if name == "noise_x02" and "feedback_net" in pp:
                    ok = ok and _mean(pp, "feedback_net") > _mean(pp, il)
            rows.append((label, PAPER_TEXT[name], "mean PHVS over beta: " + _fmt_means(pp), _yes(ok)))
    return rows


def _random_starts_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """fig:result_noise c: the nets beat the iLQR teachers from random starts."""
    rows: list[tuple[str, str, str, str]] = []
    pp = _pp(outputs, "random_starts")
    if pp:
        il = [_mean(pp, r) for r in ("ilqr_x01", "ilqr_x02") if r in pp]
        nets = [_mean(pp, r) for r in ("torque_net", "feedback_net", "ppo") if r in pp]
        ok = (max(il) < min(nets)) if il and nets else None
        rows.append(("Random initial states (fig c)", PAPER_TEXT["random_starts"], "mean PHVS over beta: " + _fmt_means(pp), _yes(ok)))
    return rows


def _floor_drop_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """fig:result_noise d: the nets cope with a floor lowered at 0.3 s better than iLQR."""
    rows: list[tuple[str, str, str, str]] = []
    nan = math.nan
    pp = _pp(outputs, "floor_drop")
    if pp:
        big = {r: np.mean([v for k, v in pp[r]["by_x"].items() if float(k) >= 0.6] or [nan]) for r in pp}
        il = [big[r] for r in ("ilqr_x01", "ilqr_x02") if r in big]
        nets = [big[r] for r in ("torque_net", "feedback_net") if r in big]
        ok = (min(nets) > max(il)) if il and nets else None
        if ok is not None and "ppo" in big:
            ok = ok and big["ppo"] <= max(nets)
        rows.append(("Floor lowered at 0.3 s (fig d)", PAPER_TEXT["floor_drop"],
                     "mean PHVS for drops >= 60 % of the leg: " + ", ".join(f"{LABELS.get(r, r)} {v:.3f}" for r, v in big.items()),
                     _yes(ok)))
    return rows


def _slope_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """fig:result_noise e: the feedback net is the best on slopes."""
    rows: list[tuple[str, str, str, str]] = []
    nan = math.nan
    pp = _pp(outputs, "slope")
    if pp:
        steep = {r: np.mean([v for k, v in pp[r]["by_x"].items() if abs(float(k)) >= 45] or [nan]) for r in pp}
        ok = None
        if "feedback_net" in pp:
            others = [_mean(pp, r) for r in pp if r != "feedback_net"]
            ok = bool(others) and _mean(pp, "feedback_net") >= max(others)
        rows.append(("Slopes (fig e)", PAPER_TEXT["slope"],
                     "mean PHVS over all slopes: " + _fmt_means(pp) + "; at |slope| >= 45°: "
                     + ", ".join(f"{LABELS.get(r, r)} {v:.3f}" for r, v in steep.items()), _yes(ok)))
    return rows


def _marathon_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """table:res_marathon: the feedback net outlasts PPO on steep changing floors."""
    rows: list[tuple[str, str, str, str]] = []
    m = outputs.get("marathon")
    if m and m.findings:
        f = m.findings
        parts, ok = [], None
        for role in ("feedback_net", "ppo"):
            if f"{role}_by_slope" in f:
                parts.append(f"{LABELS[role]}: by max slope " + ", ".join(f"{k}°: {v:.1f} s" for k, v in f[f"{role}_by_slope"].items())
                             + "; by max height "
                             + ", ".join(f"{100 * float(k):.0f} %: {v:.1f} s" for k, v in f[f"{role}_by_height"].items())
                             + ("; mean hops per run by max slope "
                                + ", ".join(f"{k}°: {v:.0f}" for k, v in f[f"{role}_hops_by_slope"].items())
                                if f"{role}_hops_by_slope" in f else ""))
        if "feedback_net_by_slope" in f and "ppo_by_slope" in f:
            steep = [k for k in f["ppo_by_slope"] if float(k) >= 30]
            ok = bool(steep) and all(f["feedback_net_by_slope"][k] > f["ppo_by_slope"][k] for k in steep)
        rows.append(("Marathon (table:res_marathon)", PAPER_TEXT["marathon"], "; ".join(parts) or "no data", _yes(ok)))
    return rows


def _sample_efficiency_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """PPO needs an order of magnitude more episodes than iLQR."""
    rows: list[tuple[str, str, str, str]] = []
    s = outputs.get("sample_efficiency")
    if s and s.findings.get("reach"):
        reach = s.findings["reach"]
        ilqr = [v for k, v in reach.items() if k.startswith("iLQR")]
        ppo = [v for k, v in reach.items() if k.startswith("PPO")]
        def when(v: Mapping[str, Any]) -> str:
            if v["episodes"] is None:
                return "never"
            return f"after {v['episodes']:.0f} episodes / {v['wall_time_s']:.0f} s"

        ours = "; ".join(f"{k}: target {v['target']:.3f} reached {when(v)}, 90 % of own final PHVS "
                         f"{v['final_phvs']:.3f} after {v['converged_episodes']} episodes" for k, v in reach.items())
        ok = None
        if ilqr and ppo and all(v["episodes"] is not None for v in ilqr):
            worst_ilqr = max(v["episodes"] for v in ilqr)
            ppo_e = ppo[0]["episodes"]
            ok = ppo_e is None or ppo_e >= 10 * worst_ilqr
        rows.append(("PPO needs an order of magnitude more episodes", PAPER_TEXT["sample_efficiency"], ours, _yes(ok)))
    return rows


def _nominal_traj_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    """fig:result_nominal_traj: the gains fall at touch-down."""
    rows: list[tuple[str, str, str, str]] = []
    nan = math.nan
    n = outputs.get("nominal_traj")
    if n and n.findings and "hip_gain_flight" in n.findings:
        f = n.findings
        drop = [f.get("hip_gain_drop_at_touchdown", nan), f.get("knee_gain_drop_at_touchdown", nan)]
        ok = bool(np.all(np.isfinite(drop)) and min(drop) > 0 and f["hip_gain_flight"] > f["hip_gain_impact"]
                  and f["knee_gain_flight"] > f["knee_gain_impact"])
        ours = (f"|K| hip flight {f['hip_gain_flight']:.2f} / after touch-down {f['hip_gain_impact']:.2f} / rest of "
                f"stance {f['hip_gain_stance_after_impact']:.2f}; knee {f['knee_gain_flight']:.2f} / {f['knee_gain_impact']:.2f}"
                f" / {f['knee_gain_stance_after_impact']:.2f} N m/rad; drop at touch-down hip {drop[0]:.2f}, knee {drop[1]:.2f}; "
                f"tracking RMSE phi_h {f['phi_h_rmse']:.3f}, phi_k {f['phi_k_rmse']:.3f} rad; {f['touchdowns']:.0f} touch-downs")
        rows.append(("Gains at impact (fig:result_nominal_traj)", PAPER_TEXT["nominal_traj"], ours, _yes(ok)))

    return rows


def _real_transfer_verdict(outputs: Mapping[str, ExperimentOutput]) -> list[tuple[str, str, str, str]]:
    r = outputs.get("real_transfer")
    if not (r and r.findings):
        return []
    cells = {k: v for k, v in r.findings.items() if k.count("/") == 2}
    over_can = {k: v for k, v in cells.items() if k.startswith("feedback_net/") and k.endswith("/can")}
    flat = cells.get("feedback_net/flat/can")
    ours = "; ".join(f"{LABELS.get(k.split('/')[0], k)} {k.split('/')[1]} {k.split('/')[2]}: {v['phvs_mean']:.3f} ± "
                     f"{v['phvs_std']:.3f} ({v['falls']}/{v['runs']} fell)" for k, v in cells.items())
    # The bar: over CAN the feedback net never falls and hops at >= 0.15 on flat ground.
    ok = (all(v["falls"] == 0 for v in over_can.values()) and flat["phvs_mean"] >= 0.15) if flat else None
    return [("Transfer to the real robot (table:res_real_policy_phvs)", PAPER_TEXT["real_transfer"], ours, _yes(ok))]


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------


def _provenance(path: Any) -> dict[str, Any]:
    if not path or not str(path).endswith(".policy.safetensors"):
        return {}
    try:
        from hopper_common.policy.file import read_policy_file

        return read_policy_file(path).provenance
    except (ValueError, OSError):
        return {}


def _ppo_training_phvs(progress: Path) -> str:
    if not progress.is_file():
        return ""
    from hopper_learning.baselines.learning_curves import read_progress

    p = read_progress(progress)
    last = p["phvs_train"][-100:]
    return (f"PHVS of its last {len(last)} stochastic training episodes {np.mean(last):.3f} "
            f"(exploration std included), mean return {np.mean(p['return'][-100:]):.1f}")


def section(name: str, o: ExperimentOutput, out: Path, wall_time_s: float) -> list[str]:
    """The report's section of one experiment (Markdown lines, links relative to ``out``)."""
    lines = [f"## {o.title}", "", f"Paper: {PAPER_TEXT.get(name, '')}", "",
             f"Wall time {wall_time_s:.1f} s; {o.rollouts} rollouts/runs; parameters: "
             f"`{json.dumps(o.parameters, default=str)}`", ""]
    for png in o.png:
        lines += [f"![{name}]({relative_to_folder(png, out)})", ""]
    if o.table_md:
        lines += [o.table_md, ""]
    for note in o.notes:
        lines.append(f"- note: {note}")
    lines.append("Data: " + ", ".join(f"[{Path(c).name}]({relative_to_folder(c, out)})" for c in o.csv))
    lines.append("")
    return lines


def write_markdown(out: Path, outputs: Mapping[str, ExperimentOutput], ctx: Context, machine: Mapping[str, Any],
                   timings: Mapping[str, float], build_info: Mapping[str, Any], quick: bool, command: str) -> Path:
    lines = [f"# Results of the paper, measured on this stack{' (QUICK preset: the numbers mean nothing)' if quick else ''}",
             "", f"Generated {dt.datetime.now(dt.timezone.utc).isoformat(timespec='seconds')} by `{command}`.", "",
             "## Claims of the paper and whether this stack reproduces them", "",
             "| claim | paper | ours | reproduced |", "|---|---|---|---|"]
    for claim, paper, ours, ok in verdicts(outputs):
        ok = "not judged (quick preset)" if quick else ok
        lines.append(f"| {claim} | {paper} | {ours.replace('|', '/')} | **{ok}** |")
    lines += ["", "Verdict rules (automatic, from the numbers above): fig a/b nets >= 90 % of the iLQR policy of that "
              "start (b: feedback net above it); c iLQR below every net; d nets above iLQR for drops >= 60 % and PPO "
              "not above the best net; e feedback net best on average; marathon feedback net outlasts PPO at every "
              "max slope >= 30°; PPO needs >= 10x the episodes of the slower iLQR policy to reach 90 % of the iLQR "
              "final PHVS; gains: own-joint gains lower right after touch-down than before it and than in flight; "
              "dynamics: mean PHVS with >= 5 rollouts above that with <= 2 and >= 80 % of ground truth; real robot: over CAN "
              "the feedback net never falls on any ground and reaches PHVS >= 0.15 on flat ground.", ""]
    lines += ["## Setup", "", f"- seed: {ctx.seed} (every rollout's generator is a function of the seed and its "
              "indices; common random numbers across policies)",
              f"- machine: {machine.get('cpu', '?')}, {machine.get('cpus')} CPUs, {machine.get('memory_gib', '?')} GiB, "
              f"{machine.get('platform')}, Python {machine.get('python')}",
              "- versions: " + ", ".join(f"{k} {v}" for k, v in machine.get("versions", {}).items()),
              f"- git revision: {machine.get('git_revision')}{' (dirty)' if machine.get('git_dirty') else ''}",
              f"- workers: {ctx.workers} ({'Ray ' + ctx.ray_address if ctx.ray_address else 'local process pool'})",
              "- policies measured:"]
    for role in ROLES:
        where = ctx.policies.get(role)
        built = " (built by this report)" if role in build_info.get("built", []) else ""
        lines.append(f"  - {LABELS[role]}: `{where}`{built}" if where else f"  - {LABELS[role]}: missing")
    for role in ("torque_net", "feedback_net"):
        held = _provenance(ctx.policies.get(role)).get("metrics", {}).get("held_out") or {}
        if held:
            lines.append(f"- {LABELS[role]} distillation (from its policy file's provenance): held-out loss "
                         f"{held.get('loss', float('nan')):.4g}, torque RMSE {held.get('torque_rmse', float('nan')):.3f} N m "
                         f"on {held.get('samples', 0):.0f} held-out samples")
    ppo = ctx.policies.get("ppo")
    if ppo and (Path(ppo).parent / "summary.json").is_file():
        sm = json.loads((Path(ppo).parent / "summary.json").read_text())
        lines.append(f"- PPO run: {sm['episodes']} episodes, {sm['timesteps']} steps, {sm['wall_time_s']:.0f} s of training, "
                     f"{sm.get('n_envs', 1)} env, seed {sm['seed']}; deterministic (mean-net) PHVS x0^1 "
                     f"{sm['phvs_x01']:.4f}, x0^2 {sm['phvs_x02']:.4f}; " + _ppo_training_phvs(Path(ppo).parent / "progress.csv"))
    if build_info.get("distillation"):
        dd = build_info["distillation"]
        lines.append(f"- distillation set: {dd['rollouts']} rollouts, {dd['samples']} samples; held-out torque RMSE: "
                     + ", ".join(f"{k} {v['torque_rmse']:.3f} N m" for k, v in dd["held_out"].items() if v))
    lines += ["- wall time per step: " + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items()), ""]
    for name in EXPERIMENTS:
        o = outputs.get(name)
        if o is not None:
            lines += section(name, o, out, timings.get(name, o.wall_time_s))
    path = out / "README.md"
    path.write_text(portable("\n".join(lines) + "\n"))
    return path


# --------------------------------------------------------------------------------------------
# Driver
# --------------------------------------------------------------------------------------------


def build_report(ctx: Context, work: Path, only: Sequence[str] | None = None, ppo_run: Path | None = None,
                 command: str = "report", ppo_wait_s: float = 0.0,
                 reuse: Sequence[str] = ()) -> tuple[Path, dict[str, ExperimentOutput]]:
    """Build policies, run (or ``reuse`` the saved output of) each experiment, write the Markdown."""
    from hopper_learning.experiments.policies import build_policies

    out = ctx.out_dir
    out.mkdir(parents=True, exist_ok=True)
    names = [n for n in EXPERIMENTS if not only or n in only]
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    build_info = build_policies(ctx, work, ppo_run, need_curves="sample_efficiency" in names, include_ppo=False)
    timings["policies"] = time.perf_counter() - t0
    outputs: dict[str, ExperimentOutput] = {}
    # The dynamics study needs no policy: it runs while a PPO run given by --ppo-run may still train.
    names = sorted(names, key=lambda n: n != "dynamics_samples")
    for name in names:
        if name != "dynamics_samples" and "ppo" not in ctx.policies:
            t0 = time.perf_counter()
            more = build_policies(ctx, work, ppo_run, include_ppo=True, ppo_wait_s=ppo_wait_s)
            build_info["built"] += [b for b in more["built"] if b not in build_info["built"]]
            for key in ("ppo_runs",):
                if key in more:
                    build_info[key] = more[key]
            build_info["wall_time_s"].update({k: v for k, v in more["wall_time_s"].items() if k == "ppo"})
            timings["ppo"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        if name in reuse:
            outputs[name] = load_output(out, name)
            timings[name] = outputs[name].wall_time_s
            print(f"report: {name} reused from {out / (name + '.output.json')}", file=sys.stderr)
            continue
        if name == "sample_efficiency":
            from hopper_learning.experiments import ppo_progress_files
            from hopper_learning.experiments.learning import sample_efficiency

            outputs[name] = sample_efficiency(ctx, build_info["ilqr_runs"], ppo_progress_files(ctx, build_info), build_info)
        else:
            outputs[name] = run_experiment(name, ctx, work, ppo_run)
        timings[name] = time.perf_counter() - t0
        outputs[name].wall_time_s = outputs[name].wall_time_s or timings[name]
        save_output(outputs[name], out)
        print(f"report: {name} done in {timings[name]:.1f} s", file=sys.stderr)
    # The learning curve of the PPO run that was measured goes into the report too.
    if "ppo" in ctx.policies:
        curve = Path(ctx.policies["ppo"]).parent / "learning_curve.png"
        if curve.is_file() and "sample_efficiency" in outputs:
            shutil.copy(curve, out / "ppo_learning_curve.png")
            outputs["sample_efficiency"].png.append(out / "ppo_learning_curve.png")
    machine = machine_info()
    md = write_markdown(out, outputs, ctx, machine, timings, build_info, ctx.quick, command)
    (out / "report.json").write_text(json.dumps(portable({
        "quick": ctx.quick, "seed": ctx.seed, "counts": ctx.counts, "machine": machine, "timings_s": timings,
        "policies": {k: str(v) for k, v in ctx.policies.items()},
        "findings": {k: o.findings for k, o in outputs.items()},
        "verdicts": [dict(zip(("claim", "paper", "ours", "reproduced"), v)) for v in verdicts(outputs)],
        "build": {k: v for k, v in build_info.items() if k != "ilqr_runs"},
    }), indent=2, default=str))
    return md, outputs
