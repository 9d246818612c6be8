"""Train the same members with the fused and the eager training step and compare their held-out losses.

The fused step (``TrainConfig.step: fused``) computes each Adam step in another order than the
reference, so its nets differ from the eager ones by float rounding carried through 20 000 steps.
This trains, from one data set of the pipeline (``DIR/data/dataset.npz``) split as
``train_policies`` splits it, both networks' members (seeds ``--seed`` .. ``--seed`` + members - 1)
with each step and prints every member's held-out loss, the fused - eager differences paired by seed
against the spread between seeds, and a paired t-test. Closed-loop selection is off (the seed sweep
judges hopping: ``experiment seed_sweep``).

    source scripts/env.sh
    python scripts/compare_training_steps.py --dataset RUN/data/dataset.npz [--seed 0] [--members 4] [--batches 20000]
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy import stats

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> int:
    from hopper_learning.distill import train_config, training
    from hopper_learning.distill.data import restrict_noise, split_by_rollout
    from hopper_learning.distill.label_alignment import align_labels
    from hopper_learning.distill.teacher_bags import load_dataset

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dataset", type=Path, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--members", type=int, default=4)
    parser.add_argument("--batches", type=int, default=None, help="default: train.yaml's")
    parser.add_argument("--nets", default="feedback_net,torque_net")
    args = parser.parse_args()
    if not args.dataset.is_file():
        print(f"compare_training_steps: no data set at {args.dataset}", file=sys.stderr)
        return 2
    config = replace(train_config.load_train_config(), seed=args.seed)
    data = load_dataset(args.dataset)
    if config.align_labels is not None:
        data = align_labels(data, config.align_labels)[0]
    used = restrict_noise(data, config.max_noise_level)
    train, held = split_by_rollout(used, config.holdout_fraction, np.random.default_rng(config.seed))
    training.validate = lambda policies, *a, **k: [{"score": 0.0} for _ in policies]  # held-out losses only
    print(f"{len(train)} training / {len(held)} held-out samples; load average {os.getloadavg()[0]:.2f}")
    for kind in args.nets.split(","):
        schedule = getattr(config, kind)
        schedule = replace(schedule, members=args.members, batches=args.batches or schedule.batches)
        losses = {}
        for step in ("fused", "eager"):
            result = training.train_net(kind, train, held, replace(config, step=step, **{kind: schedule}), progress=False)
            losses[step] = np.array([m.held_out_metrics["loss"] for m in result.members])
        diff = losses["fused"] - losses["eager"]
        t = stats.ttest_rel(losses["fused"], losses["eager"]) if args.members > 1 else None
        print(f"{kind}: held-out loss per seed {list(range(args.seed, args.seed + args.members))}")
        for step, values in losses.items():
            print(f"  {step:<6}" + " ".join(f"{v:10.5g}" for v in values) + f"   mean {values.mean():.5g}, "
                  f"sd between seeds {values.std(ddof=1) if len(values) > 1 else 0.0:.3g}")
        print(f"  fused - eager: mean {diff.mean():+.3g} (relative {np.mean(diff / losses['eager']):+.2%}), "
              f"|max| {np.abs(diff).max():.3g}" + (f"; paired t-test p = {t.pvalue:.2f}" if t is not None else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
