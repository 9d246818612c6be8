"""The experiments of the paper's Results section, one command each (``ros2 run hopper_learning experiment``).

The command line of :mod:`hopper_learning.experiments`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

from hopper_common.run_lock import RunLock, RunLockError
from hopper_learning.cli.experiment_arguments import add_common_arguments, parse_sets, policies_from_args
from hopper_learning.experiments import EXPERIMENTS, run_experiment
from hopper_learning.experiments.common import ROLES, Context, load_counts, save_output, threads_one


def number_list(text: str, flag: str) -> list[float]:
    """``0.005,0.01`` as numbers; ValueError naming the flag for anything else."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{flag} {text!r}: expected comma-separated numbers, e.g. 0.005,0.01") from None
    if not values:
        raise ValueError(f"{flag} {text!r}: no value given")
    return values


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="experiment", description=__doc__.split("\n\n")[0])
    parser.add_argument("name", choices=EXPERIMENTS)
    parser.add_argument("--out", default="out/experiments")
    parser.add_argument("--seeds", help="seed_sweep: the pipeline seeds, e.g. 0-9 or 0,3,5-7 (default: the config's)")
    parser.add_argument("--measure", metavar="ROLE[,ROLE...]",
                        help=f"measure only these of {','.join(ROLES)} (the others are not built either, PPO not trained)")
    parser.add_argument("--damping", metavar="D[,D...]", help="real_transfer: the emulated robot's true joint "
                        "damping per cell [N m s/rad], e.g. 0.005,0.01,0.02,0.03,0.05 (default: the real set's own)")
    parser.add_argument("--torque-scale", metavar="S[,S...]", help="real_transfer: the motors' true torque constant "
                        "over the driver's kt per cell, e.g. 0.9,1.0,1.1 (default: 1.0)")
    parser.add_argument("--latency-ms", metavar="L", type=int, help="real_transfer: the emulated robot's latency on "
                        "the can path [ms] (driver_node emulator_latency_ms; default: the driver's, 4)")
    parser.add_argument("--oracle-seeds", metavar="S[,S...]", help="real_transfer: compute oracle_phvs with iLQR "
                        "teachers optimised on each true damping, one per seed, e.g. 0-2 (default: not computed)")
    add_common_arguments(parser)
    args = parser.parse_args(argv)
    threads_one()
    try:
        sets = parse_sets(args.set)
        if args.seeds is not None:
            sets["seed_sweep.seeds"] = args.seeds
        for flag, key in ((args.damping, "damping"), (args.torque_scale, "torque_scale")):
            if flag is not None:
                sets[f"real_transfer.{key}"] = number_list(flag, f"--{key.replace('_', '-')}")
        if args.oracle_seeds is not None:
            from hopper_learning.experiments.seed_sweep import parse_seeds

            sets["real_transfer.oracle_seeds"] = parse_seeds(args.oracle_seeds)
        if args.latency_ms is not None:
            sets["real_transfer.latency_ms"] = args.latency_ms
        measure = None
        if args.measure is not None:
            measure = tuple(r.strip() for r in args.measure.split(",") if r.strip())
            unknown = [r for r in measure if r not in ROLES]
            if unknown or not measure:
                raise ValueError(f"--measure {args.measure!r}: roles must be some of {', '.join(ROLES)}")
        ctx = Context(Path(args.out), policies_from_args(args.policies, args.policy),
                      load_counts(args.quick, sets), args.quick, args.workers, args.ray_address,
                      not args.quiet, measure)
        # The --work folder holds the policies and runs built for the experiment: one live run in it.
        with RunLock(args.work, "experiment"):
            result = run_experiment(args.name, ctx, Path(args.work), Path(args.ppo_run) if args.ppo_run else None)
    except (ValueError, FileNotFoundError, RunLockError) as err:
        print(f"experiment: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"experiment: cannot write: {err}", file=sys.stderr)
        return 2
    print(f"{result.title} ({result.wall_time_s:.1f} s, {result.rollouts} rollouts/runs)")
    print(result.table_md)
    for note in result.notes:
        print(f"note: {note}")
    print("files: " + " ".join(str(p) for p in result.csv + result.png))
    save_output(result, ctx.out_dir)  # `report --reuse NAME` takes it from here
    (ctx.out_dir / f"{args.name}.json").write_text(json.dumps(
        {"findings": result.findings, "parameters": result.parameters, "wall_time_s": result.wall_time_s,
         "policies": {k: str(v) for k, v in ctx.policies.items()}}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
