"""One command for every experiment of the Results section: ``reports/README.md`` with plots and tables.

The command line of :mod:`hopper_learning.experiments.report`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from hopper_common.run_lock import RunLock, RunLockError
from hopper_learning.cli.experiment_arguments import add_common_arguments, parse_sets, policies_from_args
from hopper_learning.experiments import EXPERIMENTS
from hopper_learning.experiments.common import Context, load_counts, threads_one
from hopper_learning.experiments.report import build_report


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="report", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="reports")
    parser.add_argument("--only", help=f"comma-separated subset of {','.join(EXPERIMENTS)}")
    add_common_arguments(parser)
    parser.add_argument("--reuse", default="", help="comma-separated experiments whose saved <out>/<name>.output.json "
                        "is taken instead of running them again")
    parser.add_argument("--ppo-wait", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for the --ppo-run folder's policy (a run still training)")
    parser.set_defaults(work="runs/report")
    args = parser.parse_args(argv)
    threads_one()
    only = [s.strip() for s in args.only.split(",")] if args.only else None
    if only and set(only) - set(EXPERIMENTS):
        print(f"report: unknown experiment(s) {sorted(set(only) - set(EXPERIMENTS))}", file=sys.stderr)
        return 2
    try:
        ctx = Context(Path(args.out), policies_from_args(args.policies, args.policy),
                      load_counts(args.quick, parse_sets(args.set)), args.quick, args.workers, args.ray_address,
                      not args.quiet)
        with RunLock(args.work, "report"):  # reusing a --work folder no live run holds
            md, _ = build_report(ctx, Path(args.work), only, Path(args.ppo_run) if args.ppo_run else None,
                                 "report " + " ".join(argv if argv is not None else sys.argv[1:]), args.ppo_wait,
                                 [s.strip() for s in args.reuse.split(",") if s.strip()])
    except (ValueError, FileNotFoundError, RunLockError) as err:
        print(f"report: {err}", file=sys.stderr)
        return 2
    print(f"report: {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
