"""The whole training procedure of paper Section IV in one command, resumable stage by stage.

See :mod:`hopper_learning.pipeline` for the stages, the output folder and the resumption rules.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import Any, Sequence

from hopper_common.robot import PARAMETER_SETS, is_parameter_file
from hopper_common.run_lock import RunLock, RunLockError
from hopper_learning.pipeline.config import STAGES, default_config_path, load_pipeline_config
from hopper_learning.pipeline.outputs import bundle_feedback_policy, print_summary
from hopper_learning.pipeline.stages import Pipeline, StageError, expand_force


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pipeline", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="output folder (created; reused to resume)")
    parser.add_argument("--config", default=None, help=f"pipeline YAML (default: {default_config_path()})")
    parser.add_argument("--fast", action="store_true", help="the config's fast preset (demos, CI)")
    parser.add_argument("--force", action="append", default=[], metavar="STAGE",
                        help=f"redo STAGE and its dependents: {', '.join(STAGES)}, ilqr, all")
    parser.add_argument("--workers", type=int, default=None, help="processes (default: the config's)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--robot", default=None,
                        help=f"robot parameter set every stage simulates ({', '.join(sorted(PARAMETER_SETS))}, or a "
                        "parameter file such as identify --out writes; default: the config's, sim)")
    parser.add_argument("--bundle", default=None, metavar="DEST_DIR",
                        help="also write DEST_DIR/default_feedback[_ROBOT].policy.safetensors (+ .provenance.json)")
    parser.add_argument("--domain", default=None, metavar="YAML",
                        help="randomised dynamics of the training rollouts, e.g. "
                        "'{joint_damping: [0.005, 0.03], torque_scale: [0.9, 1.1]}' (default: the config's, none)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    overrides: dict[str, Any] = {}
    if args.workers is not None:
        overrides["workers"] = args.workers
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.robot is not None:
        # A parameter file by its absolute path: every stage and worker reads the same file.
        overrides["robot"] = str(Path(args.robot).resolve()) if is_parameter_file(args.robot) else args.robot
    try:
        if args.domain is not None:
            overrides["domain"] = _domain(args.domain)
        config = load_pipeline_config(args.config, fast=args.fast, overrides=overrides)
        expand_force(args.force)
    except (ValueError, FileNotFoundError) as err:
        print(f"pipeline: {err}", file=sys.stderr)
        return 2
    try:
        # One live run per folder; a finished or killed one leaves no claim, so resuming works.
        with RunLock(args.out, "pipeline"):
            summary = Pipeline(args.out, config, progress=not args.quiet).run(args.force)
    except RunLockError as err:
        print(f"pipeline: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"pipeline: cannot write into {args.out}: {err.strerror or err} (outputs of the finished stages are kept)",
              file=sys.stderr)
        return 2
    except StageError as err:
        print(f"pipeline: {err} (outputs of the finished stages are kept; run again to resume)", file=sys.stderr)
        return 1
    print_summary(summary)
    if args.bundle:
        for path in bundle_feedback_policy(args.out, args.bundle):
            print(f"bundled: {path} ({path.stat().st_size} bytes)")
    return 0


def _domain(text: str) -> Any:
    import yaml

    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ValueError(f"--domain {text!r}: not YAML: {err}") from None
    if value is not None and not isinstance(value, dict):
        raise ValueError(f"--domain {text!r}: expected a mapping such as '{{joint_damping: [0.005, 0.03]}}'")
    return value


if __name__ == "__main__":
    sys.exit(main())
