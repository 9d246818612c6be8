"""iLQR policy optimisation with learned dynamics (paper Sections II-III, "Training procedure").

Usage: ``optimize --x0 1 --iterations 50 --samples 5 --out runs/x01 [--config file.yaml]``; see
:mod:`hopper_learning.loop.optimize` for what the run folder holds.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from typing import Any

from hopper_learning.loop.optimize import load_config, optimize


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="optimize", description=__doc__.split("\n\n")[0])
    parser.add_argument("--x0", type=int, choices=(1, 2, 3),
                        help="initial state: the paper's x0^1 or x0^2, or 3: standing at rest (ours)")
    parser.add_argument("--iterations", type=int)
    parser.add_argument("--samples", type=int, help="rollouts per iteration")
    parser.add_argument("--out", required=True, help="run folder (created)")
    parser.add_argument("--config", help="YAML config overriding the packaged config/optimize.yaml key by key")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--dynamics", choices=("learned", "ground_truth"), help="learned fit or simulator FD reference")
    parser.add_argument("--no-bags", action="store_true", help="keep rollouts in memory (benchmarks only)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    overrides: dict[str, Any] = {}
    for key, value in (("x0", args.x0), ("iterations", args.iterations), ("samples", args.samples),
                       ("seed", args.seed), ("dynamics_source", args.dynamics)):
        if value is not None:
            overrides[key] = value
    if args.no_bags:
        overrides["write_bags"] = False
    try:
        config = load_config(args.config, {"run": overrides})
    except (ValueError, FileNotFoundError) as err:
        print(f"optimize: {err}", file=sys.stderr)
        return 2
    try:
        result = optimize(config, args.out, progress=not args.quiet)
    except FileExistsError as err:
        print(f"optimize: {err}", file=sys.stderr)
        return 2
    except RuntimeError as err:  # e.g. too few usable rollout bags in an iteration
        print(f"optimize: stopped: {err}", file=sys.stderr)
        return 1
    s = result.summary
    print(f"x0^{s['x0']}: {s['liftoffs']} lift-offs in 1 s, PHVS {s['phvs']:.4f}, final horizon {s['final_horizon']}, "
          f"{s['wall_time_s']:.1f} s; run folder {result.out_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
