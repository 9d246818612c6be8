#!/usr/bin/env python3
"""Re-optimise a pipeline run's two iLQR teachers against its feedback net (guided policy search's C-step).

    python scripts/probe_teacher_coupling.py PIPELINE_RUN [--iterations 8] [--kl-epsilon 0.05] [--control]

Each teacher (RUN/ilqr_x0N/policy.npz, with that run's config.yaml) runs more iterations of its own
loop with the trust region centred on the linearisation of RUN/feedback.policy.safetensors along its
nominal (``hopper_learning.loop.gps``); ``--control`` centres it on the old policy instead (the same loop
continued). Prints each iteration's noise-free PHVS and cost and writes RUN/teacher_coupling[_control].json.
The measured outcome is in the README ("Teachers re-optimised against the net").
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import yaml

from hopper_learning.evaluation import load_any_policy
from hopper_learning.loop.gps import reoptimize
from hopper_learning.loop.optimize import config_from_mapping
from hopper_learning.tvlg import load_npz

FIELDS = ("phvs_eval", "cost_eval", "kl", "eta", "step_mult")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a pipeline output folder")
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--kl-epsilon", type=float, default=None, help="per-step KL bound (default: the run's)")
    parser.add_argument("--control", action="store_true", help="no anchor: the teacher's own trust region")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    net = None if args.control else load_any_policy(args.run / "feedback.policy.safetensors")
    report = {}
    for x0 in (1, 2):
        folder = args.run / f"ilqr_x0{x0}"
        config = config_from_mapping(yaml.safe_load((folder / "config.yaml").read_text()), str(folder / "config.yaml"))
        if args.kl_epsilon is not None:
            config = replace(config, ilqr=replace(config.ilqr, kl_epsilon=args.kl_epsilon))
        _, rows = reoptimize(load_npz(folder / "policy.npz"), config, x0, args.iterations, net, args.seed, progress=True)
        report[f"x0{x0}"] = [{k: row.get(k) for k in FIELDS} for row in rows]
        for row in report[f"x0{x0}"]:
            print(f"x0^{x0} " + " ".join(f"{k} {row[k]:.3g}" for k in FIELDS))
    name = "teacher_coupling_control.json" if args.control else "teacher_coupling.json"
    (args.run / name).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
