#!/usr/bin/env python3
"""Would averaging the feedback net's ensemble members beat keeping the one that hops best?

    python scripts/probe_member_average.py PIPELINE_RUN [--seed S] [--config PIPELINE_YAML]

Retrains the run's feedback-net members exactly as the pipeline's networks stage does (the packaged
``pipeline.yaml`` / ``train.yaml`` at the run's seed, the same split and member seeds) and scores,
over the pipeline's eight evaluation cells with the evaluation's own noise draws (so the kept member
scores what the run's ``evaluation/phvs_table.csv`` says, a check printed first):

- each member, and the member the closed-loop selection keeps;
- ``mean_terms``: the members' k, K and x_hat averaged, u = k + K (x - x_hat): one structured policy
  (it equals a single feedback net of 4x the width with block-diagonal hidden layers);
- ``mean_torque``: the members' torques averaged.

Also the 10 s noise-free PHVS and hops from x0^1 and x0^2. Writes RUN/member_average.json. Only for
runs of the configuration given (``--config``, the packaged one by default; a seed sweep's runs are of
its ``seed_sweep.pipeline_config``); the check says when it is not the run's.
The measured outcome is in the README (seed sweep section).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
import yaml

from hopper_common.policies import PolicyOutputTerms
from hopper_learning.distill.data import restrict_noise, split_by_rollout
from hopper_learning.distill.label_alignment import align_labels
from hopper_learning.distill.networks import to_policy
from hopper_learning.distill.teacher_bags import DATASET_FILE, load_dataset
from hopper_learning.distill.training import train_net
from hopper_learning.evaluation import Scenario, rollout, rollout_rng, simulator_for
from hopper_learning.pipeline.config import load_pipeline_config


class MemberAverage:
    """The members' answers averaged: their terms (``mean_terms``) or their torques (``mean_torque``)."""

    def __init__(self, members: Sequence[Any], mode: str, torque_limit: float) -> None:
        self.members, self.mode, self.limit, self.name = list(members), mode, torque_limit, mode

    def reset(self) -> None:
        pass

    def output(self, x: np.ndarray) -> PolicyOutputTerms:
        answers = [m.output(x) for m in self.members]
        k = np.mean([a.k for a in answers], axis=0)
        K = np.mean([a.K for a in answers], axis=0)
        x_hat = np.mean([a.x_desired for a in answers], axis=0)
        u = (np.mean([a.u for a in answers], axis=0) if self.mode == "mean_torque"
             else np.clip(k + K @ (x - x_hat), -self.limit, self.limit))
        return PolicyOutputTerms(k, K, x_hat, u)


def pipeline_phvs(run: Path, policy: str) -> float:
    """Mean PHVS of ``policy`` over the run's evaluation cells (its ``phvs_table.csv``)."""
    with (run / "evaluation" / "phvs_table.csv").open() as f:
        return float(np.mean([float(r["phvs_mean"]) for r in csv.DictReader(f) if r["policy"] == policy]))


def training_split(run: Path, config: Any) -> tuple[Any, Any]:
    """The run's feedback-net training and held-out sets, as its networks stage made them."""
    train_config = config.train
    data = load_dataset(run / "data" / DATASET_FILE)
    torch.set_num_threads(train_config.threads)
    if train_config.align_labels is not None:
        data, _ = align_labels(data, train_config.align_labels)
    return split_by_rollout(restrict_noise(data, train_config.max_noise_level),
                            train_config.holdout_fraction, np.random.default_rng(train_config.seed))


def evaluation_cells(policy: Any, config: Any, seed_offset: int = 0, rollouts: int | None = None) -> list[float]:
    """Mean PHVS of ``policy`` in each of the evaluation stage's cells, with its noise draws.

    ``seed_offset`` > 0 draws other noise (the evaluation's seed + offset) and ``rollouts`` sets the
    rollouts per noisy cell (default the evaluation's); a noise-free cell is one rollout either way.
    """
    e, sim = config.evaluation, simulator_for(config.robot)
    evaluation_seed = config.stage_config("evaluation")["seed"] + seed_offset
    cells = []
    for x0 in (1, 2):
        for b, beta in enumerate(e.betas):
            scenario = Scenario(initial=x0, duration_s=e.duration_s, beta=beta)
            count = 1 if beta == 0.0 and rollouts is not None else (rollouts or e.rollouts)
            # the evaluation stage's generator keys (pipeline/stages.py), so the kept member
            # meets the noise it met there
            cells.append(float(np.mean([rollout(policy, scenario, rollout_rng(evaluation_seed, x0, b, r, 1), sim).phvs
                                        for r in range(count)])))
    return cells


def run_config(run: Path, seed: int | None, config_file: Path | None) -> tuple[int, Any]:
    """The run's seed and its pipeline config (``config_file`` or the packaged one) at that seed."""
    seed = seed if seed is not None else int(yaml.safe_load((run / "pipeline.yaml").read_text())["seed"])
    return seed, load_pipeline_config(config_file, overrides={"seed": seed})


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a pipeline output folder")
    parser.add_argument("--seed", type=int, default=None, help="default: the run's pipeline.yaml seed")
    parser.add_argument("--config", type=Path, default=None,
                        help="the pipeline config the run was made with (default: the packaged one)")
    args = parser.parse_args()
    seed, config = run_config(args.run, args.seed, args.config)
    train_config = config.train
    train, held_out = training_split(args.run, config)
    trained = train_net("feedback_net", train, held_out, train_config, progress=True)
    limit = train_config.resolved_torque_limit
    members = [to_policy(m.net, train_config.robot, limit) for m in trained.members]
    candidates: dict[str, Any] = {"kept": members[trained.chosen]}
    candidates |= {f"member_{i}": m for i, m in enumerate(members)}
    candidates |= {mode: MemberAverage(members, mode, limit) for mode in ("mean_terms", "mean_torque")}

    sim = simulator_for(config.robot)
    teachers = pipeline_phvs(args.run, "ilqr")
    report: dict[str, Any] = {"seed": seed, "chosen_member": trained.chosen, "ilqr_phvs": teachers,
                              "run_feedback_phvs": pipeline_phvs(args.run, "feedback_net")}
    for name, policy in candidates.items():
        cells = evaluation_cells(policy, config)
        long = {f"x0{x0}": rollout(policy, Scenario(initial=x0, duration_s=10.0, beta=0.0), rollout_rng(0, 0), sim)
                for x0 in (1, 2)}
        report[name] = {"phvs": float(np.mean(cells)), "ratio": float(np.mean(cells)) / teachers, "cells": cells,
                        "phvs_10s": {k: r.phvs for k, r in long.items()}, "hops_10s": {k: r.hops for k, r in long.items()}}
        if name == "kept":
            same = abs(report["kept"]["phvs"] - report["run_feedback_phvs"]) < 1e-6
            print(f"check: kept member {report['kept']['phvs']:.4f} vs the run's feedback net "
                  f"{report['run_feedback_phvs']:.4f}: {'same' if same else 'DIFFERENT (not the packaged config?)'}")
        print(f"{name:12s} PHVS {report[name]['phvs']:.4f}  / iLQR {report[name]['ratio']:.3f}  10 s from x0^1 "
              f"{report[name]['phvs_10s']['x01']:.3f} ({report[name]['hops_10s']['x01']} hops)", flush=True)
    (args.run / "member_average.json").write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
