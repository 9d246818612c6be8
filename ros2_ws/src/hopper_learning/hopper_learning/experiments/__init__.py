"""The experiments of the paper's Results section, one command each (``ros2 run hopper_learning experiment``).

    experiment NAME [--quick] [--policies DIR] [--policy ROLE=FILE ...] [--measure ROLE,...] [--out DIR]
               [--work DIR] [--workers N] [--ray-address ADDR|local] [--set SECTION.KEY=VALUE ...]

NAME is one of :data:`EXPERIMENTS`. Each writes CSV + PNG into ``--out``. Policies come from a
pipeline/policies folder (``--policies``, file names in ``common.PATTERNS``) or ``--policy
ROLE=FILE`` (roles ``ilqr_x01 ilqr_x02 torque_net feedback_net ppo``); the experiments that need
the sample-efficiency runs (``sample_efficiency``) or missing policies build them
(:mod:`.policies`) under ``--work``. ``--measure`` restricts both to the roles named.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from hopper_learning.experiments.common import ROLES, Context, ExperimentOutput

EXPERIMENTS = ("noise_x01", "noise_x02", "random_starts", "floor_drop", "slope", "marathon", "nominal_traj",
               "dynamics_samples", "sample_efficiency", "seed_sweep", "real_transfer")


def ppo_progress_files(ctx: Context, info: Mapping[str, Any]) -> list[Path]:
    """The training curves (progress.csv) of the PPO seeds the sample-efficiency row is taken over.

    Every PPO seed trained here (``info["ppo_runs"]``), or else the measured PPO policy's own run folder
    (when it has a progress.csv: a policy file given alone has none) plus the section's
    ``ppo_extra_runs`` (the other seeds' finished run folders), which must each hold one.
    """
    trained = [Path(r["out"]) / "progress.csv" for r in info.get("ppo_runs", [])]
    measured = Path(ctx.policies["ppo"]).parent / "progress.csv" if "ppo" in ctx.policies else None
    files = trained or ([measured] if measured is not None and measured.is_file() else [])
    for run in ctx.section("sample_efficiency").get("ppo_extra_runs") or []:
        progress = Path(run) / "progress.csv"
        if not progress.is_file():
            raise FileNotFoundError(f"sample_efficiency.ppo_extra_runs: {run} holds no progress.csv (not a finished `ppo` run)")
        files.append(progress)
    return files


def run_experiment(name: str, ctx: Context, work: Path, ppo_run: Path | None = None) -> ExperimentOutput:
    """Run one experiment (building missing policies first when it needs them)."""
    from hopper_learning.experiments import learning, marathon, noise, nominal_traj, policies, real_transfer, seed_sweep

    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; choose one of {EXPERIMENTS}")
    ctx.out_dir.mkdir(parents=True, exist_ok=True)
    if name == "seed_sweep":
        return seed_sweep.seed_sweep(ctx, work / "seed_sweep")
    if name == "real_transfer":  # measures the policies it is given (the feedback net: the bundled one), builds none
        return real_transfer.real_transfer(ctx, work / "real_transfer")
    if name == "dynamics_samples":
        return learning.dynamics_samples(ctx, work / "dynamics_samples")
    if name == "sample_efficiency":
        info = policies.build_policies(ctx, work, ppo_run, need_curves=True)
        return learning.sample_efficiency(ctx, info["ilqr_runs"], ppo_progress_files(ctx, info), info)
    if any(r not in ctx.policies for r in ctx.measure or ROLES):  # a missing role is built (PPO: trained) first
        policies.build_policies(ctx, work, ppo_run, include_ppo=ctx.measure is None or "ppo" in ctx.measure)
    if name in ("noise_x01", "noise_x02"):
        return noise.noise_from_x0(ctx, 1 if name == "noise_x01" else 2)
    return {"random_starts": noise.random_starts, "floor_drop": noise.floor_drop, "slope": noise.slope,
            "marathon": marathon.marathon, "nominal_traj": nominal_traj.nominal_traj}[name](ctx)
