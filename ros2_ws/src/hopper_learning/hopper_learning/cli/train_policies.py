"""Distill rollout data into the torque and feedback networks (paper Section IV, "Training procedure").

The command line of :mod:`hopper_learning.distill.training`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

from hopper_common.bag.read import BagError
from hopper_common.run_lock import LOCK_NAME, RunLock, RunLockError
from hopper_learning.distill.data import DistillDataError, dataset_from_bags
from hopper_learning.distill.train_config import load_train_config
from hopper_learning.distill.training import train_policies


def _expand_bags(args: Sequence[str]) -> list[Path]:
    """Each argument is a bag (dir with metadata.yaml or .mcap) or a directory of bags."""
    bags: list[Path] = []
    for arg in args:
        p = Path(arg)
        if (p / "metadata.yaml").exists() or p.suffix == ".mcap" or any(p.glob("*.mcap")):
            bags.append(p)
        elif p.is_dir():
            found = sorted(d for d in p.iterdir() if d.is_dir() and ((d / "metadata.yaml").exists() or any(d.glob("*.mcap"))))
            if not found:
                raise DistillDataError(f"{p}: neither a bag nor a directory of bags")
            bags.extend(found)
        else:
            raise DistillDataError(f"{p}: no such bag or directory")
    return bags


def _occupied(out: Path) -> bool:
    """A file or a non-empty folder that is not just a live or abandoned run's lock."""
    return out.exists() and (not out.is_dir() or any(p.name != LOCK_NAME for p in out.iterdir()))


def _refuse_occupied(out: Path) -> int:
    # A second run into the same folder would leave one run's net beside another's metrics.
    print(f"train_policies: {out} exists and is not empty (runs are never overwritten; choose another --out)",
          file=sys.stderr)
    return 2


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bags", nargs="+", required=True, help="rollout bags or directories of bags")
    parser.add_argument("--out", required=True, help="output directory (created; never overwritten)")
    parser.add_argument("--config", default=None, help="training YAML (default: config/train.yaml)")
    parser.add_argument("--batches", type=int, default=None, help="override the batches of both nets")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--only", choices=["torque_net", "feedback_net"], default=None)
    parser.add_argument("--max-noise-level", default=None, metavar="GAMMA|all",
                        help="train on rollouts recorded with gamma <= GAMMA; all: every rollout "
                             "(default: the config's max_noise_level)")
    args = parser.parse_args(argv)

    overrides: dict[str, Any] = {}
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.max_noise_level is not None:
        try:
            overrides["max_noise_level"] = None if args.max_noise_level == "all" else float(args.max_noise_level)
        except ValueError:
            parser.error(f"--max-noise-level: {args.max_noise_level!r} is neither a number nor 'all'")
    if args.batches is not None:
        overrides.update({kind: {"batches": args.batches} for kind in ("torque_net", "feedback_net")})
    config = load_train_config(args.config, overrides)
    out = Path(args.out)
    if _occupied(out):
        return _refuse_occupied(out)
    created = not out.exists()
    try:
        bags = _expand_bags(args.bags)
        with RunLock(out, "train_policies"):
            if _occupied(out):  # a run that held the folder a moment ago and has finished
                return _refuse_occupied(out)
            report = _train(bags, args.only, config, out)
    except RunLockError as err:
        print(f"train_policies: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # unwritable --out (/proc/..., read-only) or a full disk
        kept = out.is_dir() and any(out.iterdir())
        print(f"train_policies: cannot write into {out}: {err.strerror or err}"
              f"{'; the files written so far stay there' if kept else ''}", file=sys.stderr)
        return 2
    except (BagError, DistillDataError) as err:  # a missing, damaged or unusable bag: one line
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # nothing was trained: leave no folder behind
        print(f"train_policies: {err}", file=sys.stderr)
        return 2
    kinds = (args.only,) if args.only else ("torque_net", "feedback_net")
    for kind in kinds:
        held = report.metrics[kind]["held_out"] or report.metrics[kind]["train"]
        print(f"{kind}: loss {held['loss']:.4g}, torque RMSE {held['torque_rmse']:.4g} N m "
              f"({'held-out' if report.metrics[kind]['held_out'] else 'train'})")
    for name, path in report.files.items():
        print(f"{name}: {path}")
    return 0


def _train(bags: list[Path], only: str | None, config: Any, out: Path) -> Any:
    data = dataset_from_bags(bags)
    print(f"{len(data)} samples from {data.num_rollouts} rollouts")
    for w in data.warnings:
        print(f"warning: {w}")
    return train_policies(data, config, str(out), kinds=(only,) if only else ("torque_net", "feedback_net"))


if __name__ == "__main__":
    sys.exit(main())
