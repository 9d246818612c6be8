#!/usr/bin/env python3
"""How far does one feedback-net member's closed-loop score move between its late iterates?

    python scripts/probe_late_iterates.py PIPELINE_RUN [--batches 15000,...] [--ema 0.999] [--retest-rollouts 30] [--config FILE]

Retrains the run's four feedback-net members exactly as its networks stage does
(``probe_member_average.py``'s split and config) and keeps every member's weights at each of
``--batches`` (by default six, 1000 apart, up to the written net's 20 000) and an
exponential moving average of them over all batches (Polyak averaging, decay ``--ema``). Each of these
candidates is scored:

- its mean PHVS over the evaluation's eight cells with the evaluation's noise draws, over the run's
  teachers (the seed sweep's ``feedback_ratio``);
- the closed-loop selection's own validation score (``selection.validate``, its own noise stream):
  what choosing among more candidates, e.g. late checkpoints, would pick by;
- with ``--retest-rollouts N``, the evaluation's cells again on fresh noise draws (its seed + 1000,
  N rollouts per noisy cell): whether the candidates' order is theirs or the evaluation noise's.

Prints a table per batch, the correlation of the first two scores over the candidates, and what the
selection keeps among the last iterates alone (today's rule) and among all iterates. Writes
RUN/late_iterates.json. The measured outcome is in the README (distillation section).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from probe_member_average import evaluation_cells, pipeline_phvs, run_config, training_split

from hopper_learning.distill.ensemble import NetEnsemble
from hopper_learning.distill.networks import to_policy
from hopper_learning.distill.selection import validate
from hopper_learning.distill.training import train_net

RETEST_OFFSET = 1000  # added to the evaluation's seed: noise draws no pipeline stage used


def _batches(text: str) -> list[int]:
    values = sorted({int(v) for v in text.split(",") if v.strip()})
    if not values or values[0] < 1:
        raise argparse.ArgumentTypeError(f"--batches must list positive batch numbers, got {text!r}")
    return values


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a pipeline output folder")
    parser.add_argument("--batches", type=_batches, default=_batches("15000,16000,17000,18000,19000,20000"))
    parser.add_argument("--ema", type=float, default=0.999, help="decay of the weight average per batch")
    parser.add_argument("--retest-rollouts", type=int, default=0,
                        help="also score every candidate on fresh noise draws with this many rollouts per noisy cell")
    parser.add_argument("--seed", type=int, default=None, help="default: the run's pipeline.yaml seed")
    parser.add_argument("--config", type=Path, default=None,
                        help="the pipeline config the run was made with (default: the packaged one)")
    args = parser.parse_args()
    if not 0.0 < args.ema < 1.0:
        parser.error(f"--ema must be in (0, 1), got {args.ema}")
    if args.retest_rollouts < 0:
        parser.error(f"--retest-rollouts must be >= 0, got {args.retest_rollouts}")
    seed, config = run_config(args.run, args.seed, args.config)
    train_config = config.train
    if args.batches[-1] > train_config.feedback_net.batches:
        parser.error(f"--batches go beyond the {train_config.feedback_net.batches} the run trains")
    train, held_out = training_split(args.run, config)

    snapshots: dict[str, torch.Tensor] = {}
    kept: dict[str, Any] = {}

    def keep(batch: int, ensemble: NetEnsemble) -> None:
        flat = ensemble.flat.detach()
        if "ensemble" not in kept:
            kept["ensemble"], kept["average"] = ensemble, flat.clone()
        kept["average"].lerp_(flat, 1.0 - args.ema)
        if batch in args.batches:
            snapshots[f"batch {batch}"] = flat.clone()

    trained = train_net("feedback_net", train, held_out, train_config, progress=True, on_step=keep)
    snapshots[f"average {args.ema:g}"] = kept["average"]
    ensemble: NetEnsemble = kept["ensemble"]
    limit = train_config.resolved_torque_limit
    teachers = pipeline_phvs(args.run, "ilqr")
    report: dict[str, Any] = {"seed": seed, "chosen_member": trained.chosen, "ilqr_phvs": teachers,
                              "run_feedback_phvs": pipeline_phvs(args.run, "feedback_net"), "candidates": {}}
    for name, flat in snapshots.items():
        with torch.no_grad():
            ensemble.flat.copy_(flat)
        policies = [to_policy(net, train_config.robot, limit) for net in ensemble.members(torch.float64)]
        ratios = [float(np.mean(evaluation_cells(p, config))) / teachers for p in policies]
        scores = [r["score"] for r in validate(policies, train_config.selection, train_config.seed, train_config.robot)]
        report["candidates"][name] = {"ratio": ratios, "validation": scores}
        line = f"{name:14s} ratio " + " ".join(f"{r:.3f}" for r in ratios) + "   validation " + " ".join(f"{s:.4f}" for s in scores)
        if args.retest_rollouts:
            retest = [float(np.mean(evaluation_cells(p, config, RETEST_OFFSET, args.retest_rollouts))) / teachers
                      for p in policies]
            report["candidates"][name]["ratio_fresh_draws"] = retest
            line += "   fresh draws " + " ".join(f"{r:.3f}" for r in retest)
        print(line, flush=True)

    last = report["candidates"][f"batch {args.batches[-1]}"]
    iterates = [c for n, c in report["candidates"].items() if n.startswith("batch")]
    pairs = [(s, r) for c in iterates for s, r in zip(c["validation"], c["ratio"])]
    scores, ratios = np.array(pairs).T
    report["kept_last"] = float(last["ratio"][int(np.argmax(last["validation"]))])
    report["kept_any_iterate"] = float(ratios[int(np.argmax(scores))])
    report["correlation"] = float(np.corrcoef(scores, ratios)[0, 1])
    if args.retest_rollouts:
        fresh = np.array([r for c in iterates for r in c["ratio_fresh_draws"]])
        report["correlation_fresh_draws"] = float(np.corrcoef(ratios, fresh)[0, 1])
        print(f"the iterates' ratio against the same on fresh draws: correlation {report['correlation_fresh_draws']:.2f}, "
              f"std {ratios.std():.3f} / {fresh.std():.3f}, mean |difference| {np.abs(ratios - fresh).mean():.3f}")
    print(f"selection among the last iterates {report['kept_last']:.3f}, among all iterates "
          f"{report['kept_any_iterate']:.3f}; iterates' ratio mean {ratios.mean():.3f}, range "
          f"{ratios.min():.3f}-{ratios.max():.3f}; correlation validation / ratio {report['correlation']:.2f}")
    if abs(report["kept_last"] * teachers - report["run_feedback_phvs"]) > 1e-6:
        print("note: the kept last iterate differs from the run's feedback net (not the run's config?)")
    (args.run / "late_iterates.json").write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
