"""Training data of the networks (paper Section IV, "Training procedure"), recorded as rollout bags.

The command line of :mod:`hopper_learning.distill.teacher_bags`.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import Sequence

from hopper_learning.distill.teacher_bags import (
    DATASET_FILE,
    DistillRolloutConfig,
    dataset_from_bag_dir,
    record_distill_rollouts,
    save_dataset,
    summarize,
)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="distill_rollouts", description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", nargs=2, action="append", metavar=("X0", "NPZ"), required=True,
                        help="initial state index (1 or 2) and its iLQR policy .npz; repeat per policy")
    parser.add_argument("--out", required=True, help="data folder (bags/ and dataset.npz are created)")
    defaults = DistillRolloutConfig()
    for f in fields(DistillRolloutConfig):
        parser.add_argument("--" + f.name.replace("_", "-"), type=type(getattr(defaults, f.name)), default=None)
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        values = {f.name: getattr(args, f.name) for f in fields(DistillRolloutConfig) if getattr(args, f.name) is not None}
        config = DistillRolloutConfig.from_mapping(values, "command line")
        policies = {int(i): path for i, path in args.policy}
        started = time.perf_counter()
        records = record_distill_rollouts(policies, args.out, config, progress=not args.quiet)
        recorded = time.perf_counter()
        data = dataset_from_bag_dir(Path(args.out) / "bags", config.workers, progress=not args.quiet)
        save_dataset(data, Path(args.out) / DATASET_FILE)
    except (ValueError, OSError) as err:
        print(f"distill_rollouts: {err}", file=sys.stderr)
        return 2
    s = summarize(records, data)
    print(f"{s['rollouts']} rollouts ({s['collapsed_rollouts']} collapsed), {s['samples']} samples; "
          f"recording {recorded - started:.1f} s, reading {time.perf_counter() - recorded:.1f} s; "
          f"{Path(args.out) / DATASET_FILE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
