"""fig:result_nominal_traj from a recorded run, plus its PHVS and a GIF.

The command line of :mod:`hopper_learning.experiments.nominal_traj_plot`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Sequence

from hopper_common.bag.read import BagError
from hopper_learning.experiments.nominal_traj_plot import analyze_bag


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="nominal_traj_plot", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", help="rosbag2 directory recorded with the recorder")
    parser.add_argument("-o", "--output", required=True, help="directory for the figures, GIF and summary.json")
    start = parser.add_mutually_exclusive_group()
    start.add_argument("--from-initial-state", type=int, choices=[1, 2],
                       help="start at the last recorded state equal to x0^i (a reset to it)")
    start.add_argument("--start-stamp-ns", type=int, help="start at the state with this header stamp")
    parser.add_argument("--duration", type=float, help="seconds of the episode to keep (default: all answered)")
    parser.add_argument("--robot", default="sim", help="robot parameter set (drawing, torque limit)")
    parser.add_argument("--window", type=float, default=1.0, help="seconds shown in nominal_traj.png (paper: 1 s)")
    parser.add_argument("--no-gif", action="store_true")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        parser.error("--duration must be positive")
    try:
        summary = analyze_bag(args.bag, args.output, robot=args.robot, from_initial_state=args.from_initial_state,
                              start_stamp_ns=args.start_stamp_ns, duration_s=args.duration, window_s=args.window,
                              gif=not args.no_gif)
    except (BagError, ValueError) as exc:
        print(f"nominal_traj_plot: {exc}", file=sys.stderr)
        return 1
    print(json.dumps({k: v for k, v in summary.items() if k != "initial_state"}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
