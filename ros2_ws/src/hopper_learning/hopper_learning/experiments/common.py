"""What every experiment of the Results section shares: the policy set, the context, CSV and plots."""

from __future__ import annotations

import csv
import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np

from hopper_common.metrics import mean_std
from hopper_learning.experiments.config import load_experiment_counts

ROLES = ("ilqr_x01", "ilqr_x02", "torque_net", "feedback_net", "ppo")
LABELS = {
    "ilqr_x01": "iLQR (x0^1 policy)", "ilqr_x02": "iLQR (x0^2 policy)", "torque_net": "torque net",
    "feedback_net": "feedback net", "ppo": "PPO", "pd_hop": "scripted PD hop",
}
COLORS = {"ilqr_x01": "tab:gray", "ilqr_x02": "tab:brown", "torque_net": "tab:blue",
          "feedback_net": "tab:red", "ppo": "tab:green", "pd_hop": "tab:purple"}
# File names looked for in a pipeline / policies folder, per role, first match wins.
PATTERNS = {
    "ilqr_x01": ("ilqr_x01*.policy.safetensors", "tvlg_x01*.policy.safetensors", "ilqr_x01*.npz", "tvlg_x01*.npz",
                 "*x01*/policy.npz", "*x0_1*/policy.npz"),
    "ilqr_x02": ("ilqr_x02*.policy.safetensors", "tvlg_x02*.policy.safetensors", "ilqr_x02*.npz", "tvlg_x02*.npz",
                 "*x02*/policy.npz", "*x0_2*/policy.npz"),
    "torque_net": ("torque_net*.policy.safetensors", "torque*.policy.safetensors", "*/torque_net.policy.safetensors"),
    "feedback_net": ("feedback_net*.policy.safetensors", "feedback*.policy.safetensors", "*/feedback_net.policy.safetensors"),
    "ppo": ("ppo*.policy.safetensors", "*/ppo.policy.safetensors", "ppo*/ppo.policy.safetensors"),
}


def load_counts(quick: bool, overrides: Mapping[str, Any] | None = None, path: str | Path | None = None) -> dict[str, Any]:
    """The counts of ``config/experiments.yaml`` (:mod:`hopper_learning.experiments.config`) as plain values."""
    return load_experiment_counts(quick, overrides, path).to_dict()


def discover_policies(folder: str | Path) -> dict[str, Path]:
    """The policy file of each role found in ``folder`` (see ``PATTERNS``)."""
    root = Path(folder)
    found: dict[str, Path] = {}
    for role, patterns in PATTERNS.items():
        for pattern in patterns:
            hits = sorted(root.glob(pattern))
            if hits:
                found[role] = hits[0]
                break
    return found


@dataclass
class Context:
    """Where an experiment writes, which policies it measures, its counts and how it runs."""

    out_dir: Path
    policies: dict[str, Path]
    counts: dict[str, Any]
    quick: bool = False
    workers: int = 2
    ray_address: str | None = None
    progress: bool = True
    # Roles to measure (``experiment --measure``); None: every role. Others are neither run nor built.
    measure: tuple[str, ...] | None = None

    @property
    def seed(self) -> int:
        return int(self.counts.get("seed", 0))

    def section(self, name: str) -> dict[str, Any]:
        return dict(self.counts[name])

    def available(self, roles: Iterable[str]) -> tuple[list[str], list[str]]:
        roles = [r for r in roles if self.measure is None or r in self.measure]
        have = [r for r in roles if r in self.policies]
        return have, [r for r in roles if r not in self.policies]

    def run(self, function: str, tasks: Sequence[Mapping[str, Any]], desc: str) -> list[Any]:
        from hopper_learning.experiments.sweep import run_tasks

        return run_tasks(function, tasks, workers=self.workers, ray_address=self.ray_address,
                         progress=self.progress, desc=desc)


@dataclass
class ExperimentOutput:
    """What the report shows of one experiment."""

    name: str
    title: str
    csv: list[Path] = field(default_factory=list)
    png: list[Path] = field(default_factory=list)
    table_md: str = ""
    findings: dict[str, Any] = field(default_factory=dict)  # numbers the report's verdicts use
    notes: list[str] = field(default_factory=list)
    parameters: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    rollouts: int = 0


# An absolute file path inside a string: starts at a word boundary with "/" and a top-level folder.
_ABSOLUTE = re.compile(r"(?<![\w.:/~-])/[\w.+-]+(?:/[^\s`'\",;)\]}|]*)?")


def portable(value: Any, base: Path | None = None) -> Any:
    """``value`` with every absolute file path made relative to ``base`` (the working directory).

    The report's files are committed: a path of the machine they ran on (a home or run folder)
    would mean nothing in a clone. A run started from the repository root (as the docs do) thus
    writes repository-relative paths. Only strings whose first folder exists on this machine are
    rewritten, so topic names (``/hopper/state``) and units (``m/s``) stay as they are. Walks dicts,
    lists and tuples; other values pass through.
    """
    if isinstance(value, str):
        start = base or Path.cwd()

        def rewrite(match: re.Match[str]) -> str:
            text = match.group(0)
            top = text.split("/")[1]
            return os.path.relpath(text, start) if top and os.path.isdir("/" + top) else text

        return _ABSOLUTE.sub(rewrite, value)
    if isinstance(value, Path):
        return portable(str(value), base)
    if isinstance(value, Mapping):
        return {k: portable(v, base) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [portable(v, base) for v in value]
    return value


def relative_to_folder(path: Path, folder: Path) -> str:
    """``path`` relative to ``folder`` when it lies inside it (so a copied or cloned folder keeps its links)."""
    try:
        return str(Path(path).resolve().relative_to(Path(folder).resolve()))
    except ValueError:
        return str(path)


def _located(saved: str, folder: Path) -> Path:
    """A saved output's file: relative paths are inside ``folder``; an absolute one from a folder this one
    was copied from is taken from here when a file of that name is here (the report links its own copy)."""
    path = Path(saved)
    if not path.is_absolute():
        return folder / path
    here = folder / path.name
    return here if here.is_file() else path


def save_output(output: ExperimentOutput, folder: Path) -> Path:
    """``<name>.output.json``: what the report needs of an experiment, to reuse it without a re-run."""
    import json

    data = {"name": output.name, "title": output.title, "csv": [relative_to_folder(p, folder) for p in output.csv],
            "png": [relative_to_folder(p, folder) for p in output.png], "table_md": portable(output.table_md),
            "findings": portable(output.findings), "notes": portable(output.notes),
            "parameters": portable(output.parameters), "wall_time_s": output.wall_time_s,
            "rollouts": output.rollouts}
    path = folder / f"{output.name}.output.json"
    path.write_text(json.dumps(data, indent=1, default=str))
    return path


def load_output(folder: Path, name: str) -> ExperimentOutput:
    import json

    path = folder / f"{name}.output.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no saved output of experiment {name!r} to reuse")
    d = json.loads(path.read_text())
    return ExperimentOutput(d["name"], d["title"], [_located(p, folder) for p in d["csv"]], [_located(p, folder) for p in d["png"]],
                            d["table_md"], d["findings"], d["notes"], d["parameters"], d["wall_time_s"], d["rollouts"])


def write_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    names: list[str] = []
    for row in rows:
        names.extend(k for k in row if k not in names)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=names)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else portable(v) if isinstance(v, str) else v)
                             for k, v in row.items()})
    return path


def aggregate(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], value: str) -> list[dict[str, Any]]:
    """Mean, std, count and falls of ``value`` per distinct ``keys`` (in first-seen order)."""
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in keys), []).append(row)
    out = []
    for key, members in groups.items():
        m, s = mean_std([float(r[value]) for r in members])
        out.append({**dict(zip(keys, key)), f"{value}_mean": m, f"{value}_std": s, "n": len(members),
                    "falls": sum(1 for r in members if r.get("failure"))})
    return out


def rollout_tasks(
    ctx: Context, roles: Sequence[str], scenarios: Sequence[tuple[Any, dict[str, Any]]], repeats: int,
    random_initial: bool, experiment_key: int,
) -> list[dict[str, Any]]:
    """Tasks for ``evaluate.run_task``: every role x scenario x repeat.

    The keys of a rollout are (repeat, experiment, scenario index): the random start of repeat r
    (drawn from keys[:1]) and its noise are shared by every policy (common random numbers), and the
    start is shared by every scenario of the experiment too.
    """
    tasks = []
    for role in roles:
        for j, (x, scenario) in enumerate(scenarios):
            for r in range(repeats):
                tasks.append({"policy": str(ctx.policies[role]), "scenario": scenario, "seed": ctx.seed,
                              "keys": [r, experiment_key, j], "random_initial": random_initial,
                              "tag": {"policy": role, "x": x, "repeat": r}})
    return tasks


def flatten(results: Sequence[Mapping[str, Any]], x_name: str) -> list[dict[str, Any]]:
    rows = []
    for res in results:
        tag = res["tag"]
        rows.append({"policy": tag["policy"], x_name: tag["x"], "repeat": tag["repeat"],
                     **{k: v for k, v in res.items() if k != "tag"}})
    return rows


def plot_lines(
    agg: Sequence[Mapping[str, Any]], x_name: str, value: str, path: Path, title: str, xlabel: str,
    ylabel: str = "PHVS [m^2/s^2]",
) -> Path:
    """One line per policy with a one-standard-deviation band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for role in dict.fromkeys(r["policy"] for r in agg):
        pts = [r for r in agg if r["policy"] == role]
        x = np.array([float(r[x_name]) for r in pts])
        m = np.array([r[f"{value}_mean"] for r in pts])
        s = np.array([r[f"{value}_std"] for r in pts])
        ax.plot(x, m, "-o", ms=3, color=COLORS.get(role), label=LABELS.get(role, role))
        ax.fill_between(x, m - s, m + s, color=COLORS.get(role), alpha=0.15)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.4g}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def wide_table(agg: Sequence[Mapping[str, Any]], x_name: str, value: str, x_fmt: Callable[[Any], str] = str) -> str:
    """Policies as columns, x as rows: 'mean +- std' cells."""
    roles = list(dict.fromkeys(r["policy"] for r in agg))
    xs = list(dict.fromkeys(r[x_name] for r in agg))
    cells = {(r["policy"], r[x_name]): f"{r[f'{value}_mean']:.3f} ± {r[f'{value}_std']:.3f}" for r in agg}
    return markdown_table([x_name] + [LABELS.get(r, r) for r in roles],
                          [[x_fmt(x)] + [cells.get((r, x), "") for r in roles] for x in xs])


class Timer:
    def __enter__(self) -> "Timer":
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.elapsed = time.perf_counter() - self.start


def threads_one() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
