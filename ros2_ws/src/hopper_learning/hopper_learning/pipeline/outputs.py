"""What the pipeline writes besides the policies: the PHVS table, the summaries, the bundled default policy."""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import yaml

from hopper_common.policy.file import SUFFIX
from hopper_common.robot import is_parameter_file, robot_parameters
from hopper_common.state import REST_INDEX
from hopper_learning.pipeline.config import FEEDBACK_FILE, X0_INDICES

LOG = logging.getLogger("hopper_learning.pipeline")


def phvs_table(results: Sequence[Mapping[str, Any]], policies: Sequence[str]) -> list[dict[str, Any]]:
    """One row per (x0, beta, policy): PHVS mean/std, hops, falls over the rollouts."""
    groups: dict[tuple[int, float, str], list[Mapping[str, Any]]] = {}
    for r in results:
        tag = r["tag"]
        groups.setdefault((int(tag["x0"]), float(tag["beta"]), str(tag["policy"])), []).append(r)
    order = {p: i for i, p in enumerate(policies)}
    rows = []
    for (x0, beta, policy), rs in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], order[kv[0][2]])):
        values = np.array([r["phvs"] for r in rs])
        rows.append({"x0": x0, "beta": beta, "policy": policy, "rollouts": len(rs),
                     "phvs_mean": float(values.mean()), "phvs_std": float(values.std()),
                     "hops_mean": float(np.mean([r["hops"] for r in rs])),
                     "falls": int(sum(bool(r["failure"]) for r in rs))})
    return rows


def write_evaluation(folder: Path, results: Sequence[Mapping[str, Any]], rows: Sequence[Mapping[str, Any]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    with open(folder / "phvs_table.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    with open(folder / "rollouts.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["policy", "x0", "beta", "rollout", "phvs", "hops", "failure", "time_until_fall"])
        for r in results:
            t = r["tag"]
            writer.writerow([t["policy"], t["x0"], t["beta"], t["rollout"], r["phvs"], r["hops"], r["failure"],
                             r["time_until_fall"]])
    (folder / "phvs_table.md").write_text(phvs_markdown(rows))
    try:
        plot_phvs(rows, folder / "phvs_vs_noise.png")
    except ImportError as err:  # matplotlib missing: the numbers are written anyway
        LOG.warning("no phvs_vs_noise.png: %s", err)


def phvs_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """PHVS mean +- std (hops, falls) per x0 and beta, one column per policy."""
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    lines = ["| x0 | beta | " + " | ".join(policies) + " |", "|---|---|" + "---|" * len(policies)]
    keys = sorted({(r["x0"], r["beta"]) for r in rows})
    by = {(r["x0"], r["beta"], r["policy"]): r for r in rows}
    for x0, beta in keys:
        cells = []
        for p in policies:
            r = by.get((x0, beta, p))
            cells.append("" if r is None else
                         f"{r['phvs_mean']:.4f} ± {r['phvs_std']:.4f} ({r['hops_mean']:.1f} hops, {r['falls']} falls)")
        lines.append(f"| x0^{x0} | {beta:g} | " + " | ".join(cells) + " |")
    n = rows[0]["rollouts"] if rows else 0
    return ("PHVS (eq:policy_perf_metric) [m^2/s^2], mean ± std over "
            f"{n} seeded 1 s rollouts per cell under action noise Sigma = beta I; "
            "ilqr = the TVLG policy optimised from that x0.\n\n" + "\n".join(lines) + "\n")


def plot_phvs(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x0s = sorted({r["x0"] for r in rows})
    fig, axes = plt.subplots(1, len(x0s), figsize=(5.5 * len(x0s), 4), squeeze=False)
    for ax, x0 in zip(axes[0], x0s):
        for policy in dict.fromkeys(r["policy"] for r in rows):
            rs = [r for r in rows if r["x0"] == x0 and r["policy"] == policy]
            ax.errorbar([r["beta"] for r in rs], [r["phvs_mean"] for r in rs], yerr=[r["phvs_std"] for r in rs],
                        marker="o", capsize=3, label=policy)
        ax.set(title=f"from x0^{x0}", xlabel="action noise beta", ylabel="PHVS [m^2/s^2]")
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def summary_markdown(summary: Mapping[str, Any]) -> str:
    lines = ["# Training pipeline (paper Section IV)", "", "| stage | wall time [s] | ran now |", "|---|---|---|"]
    for stage, s in summary["stages"].items():
        lines.append(f"| {stage} | {s['wall_s']:.1f} | {'yes (' + s['reason'] + ')' if s['ran'] else 'no (done before)'} |")
    lines += ["", f"All stages (the iLQR runs in parallel): {summary['wall_s_all_stages']:.1f} s "
              f"(this invocation: {summary['wall_s_this_run']:.1f} s).", ""]
    for stage, info in summary.get("ilqr", {}).items():
        if info:
            lines.append(f"- {stage}: PHVS {info.get('phvs', float('nan')):.4f}, {info.get('liftoffs')} lift-offs "
                         f"in 1 s (noise-free)")
    data = summary.get("data") or {}
    if data:
        lines.append(f"- data: {data.get('rollouts')} rollouts ({data.get('collapsed_rollouts')} collapsed), "
                     f"{data.get('samples')} samples")
    for kind, h in summary.get("held_out", {}).items():
        if h:
            parts = ", ".join(f"{k} {v:.4g}" for k, v in h.items())
            lines.append(f"- {kind} held-out: {parts}")
    for kind, sel in summary.get("selection", {}).items():
        if sel:
            lines.append(f"- {kind}: {selection_line(sel)}")
    if summary.get("phvs_table"):
        lines += ["", phvs_markdown(summary["phvs_table"])]
    return "\n".join(lines) + "\n"


def selection_line(selection: Mapping[str, Any]) -> str:
    scores = selection["validation_scores"]
    if len(scores) < 2:
        return f"one member (seed {selection['chosen_seed']})"
    listed = ", ".join(f"{seed}: {score:.4f}" for seed, score in zip(selection["seeds"], scores))
    return f"kept seed {selection['chosen_seed']} of {len(scores)} (validation PHVS by seed: {listed})"


def print_summary(summary: Mapping[str, Any], file: Any = sys.stdout) -> None:
    print("stage        wall [s]  ran", file=file)
    for stage, s in summary["stages"].items():
        print(f"{stage:<12} {s['wall_s']:8.1f}  {'yes: ' + s['reason'] if s['ran'] else 'skipped (done)'}", file=file)
    print(f"{'total':<12} {summary['wall_s_all_stages']:8.1f}  (iLQR runs in parallel; this invocation "
          f"{summary['wall_s_this_run']:.1f} s)", file=file)
    for kind, h in summary.get("held_out", {}).items():
        if h:
            print(f"{kind} held-out: " + ", ".join(f"{k} {v:.4g}" for k, v in h.items()), file=file)
    for kind, sel in summary.get("selection", {}).items():
        if sel:
            print(f"{kind}: {selection_line(sel)}", file=file)
    if summary.get("phvs_table"):
        print(phvs_markdown(summary["phvs_table"]), file=file)
    print(f"feedback policy: {summary['feedback_policy']}", file=file)


# --------------------------------------------------------------------------------------------
# The bundled default policy
# --------------------------------------------------------------------------------------------


def portable_path(path: str) -> str:
    """``path`` as ``package://PKG/REST`` when it lies in an ament package's share folder, else its file
    name: a bundled file must not carry the folders of the machine it was made on."""
    parts = Path(path).parts
    for i in range(len(parts) - 2, -1, -1):
        if parts[i] == "share":
            return "package://" + "/".join(parts[i + 1:])
    return Path(path).name


def _with_portable_robot(robot: str) -> Callable[[Any], Any]:
    """A copy of a JSON-able value with every mention of the robot parameter file ``robot`` made portable
    (:func:`portable_path`); the value itself when ``robot`` names a set."""
    if not is_parameter_file(robot):
        return lambda value: value
    escaped = json.dumps(robot)[1:-1]
    return lambda value: json.loads(json.dumps(value, default=str).replace(escaped, portable_path(robot)))


def bundle_feedback_policy(out: str | os.PathLike[str], dest_dir: str | os.PathLike[str]) -> tuple[Path, Path]:
    """Copy OUT's feedback policy to ``dest_dir/default_feedback.policy.safetensors`` (trained on
    ``real``: ``default_feedback_real.*``, what policy_node runs for that robot) with a compact
    provenance (a manifest hash of the training bags instead of the list) and the pipeline's numbers
    in ``default_feedback[_real].provenance.json`` next to it."""
    from hopper_common.policy.file import git_revision, load_policy, read_policy_file, save_policy
    from hopper_controller.policy_source import bundled_policy_name

    out = Path(out)
    source = out / FEEDBACK_FILE
    full = read_policy_file(source).provenance
    bags = full.get("training_bags", [])
    manifest = hashlib.sha256("\n".join(f"{Path(b['path']).name} {b['sha256']}" for b in bags).encode()).hexdigest()
    summary = json.loads((out / "summary.json").read_text())
    config = yaml.safe_load((out / "pipeline.yaml").read_text())
    ilqr = {}
    for i in X0_INDICES + ((REST_INDEX,) if config.get("rest_teacher") else ()):
        run = out / f"ilqr_x0{i}"
        ilqr[f"x0{i}"] = {"policy_npz_sha256": hashlib.sha256((run / "policy.npz").read_bytes()).hexdigest(),
                          **json.loads((run / "summary.json").read_text())}
    rev, dirty = git_revision()
    provenance = {
        "producer": "hopper_learning.pipeline", "kind": "feedback_net",
        "config": config,
        "training_bags": [],
        "training_data": {"bags": len(bags), "manifest_sha256": manifest,
                          "manifest": "sha256 of the lines '<bag name> <bag sha256>' in name order"},
        "ilqr_policies": {k: v["policy_npz_sha256"] for k, v in ilqr.items()},
        "held_out": summary.get("held_out", {}).get("feedback_net", {}),
        "trained_at_git_revision": full.get("git_revision"), "trained_with_dirty_tree": full.get("git_dirty"),
        "bundled_at_git_revision": rev, "created_utc": full.get("created_utc"),
    }
    robot = str(config.get("robot", "sim"))
    if is_parameter_file(robot):  # the file by a name that holds on any machine, and its numbers
        provenance["robot_parameters"] = robot_parameters(robot).to_dict()
    portable = _with_portable_robot(robot)
    provenance = portable(provenance)
    dest = Path(dest_dir)
    dest.mkdir(parents=True, exist_ok=True)
    policy = load_policy(source)
    name = bundled_policy_name(policy.robot).removesuffix(SUFFIX)
    policy_path = save_policy(dest / f"{name}{SUFFIX}", policy, provenance)
    record = {"provenance": provenance, "ilqr": ilqr, "data": summary.get("data", {}),
              "stages_wall_s": {s: v["wall_s"] for s, v in summary["stages"].items()},
              "held_out": summary.get("held_out", {}), "phvs_table": summary.get("phvs_table", [])}
    json_path = dest / f"{name}.provenance.json"
    json_path.write_text(json.dumps(portable(record), indent=1, default=str) + "\n")
    return policy_path, json_path
