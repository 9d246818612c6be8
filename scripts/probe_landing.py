#!/usr/bin/env python3
"""Probe: how each policy lands, and which single floor change makes it fall (issue #17's marathon).

For every policy file: 10 s from x0^1 on flat ground and on a fixed 15 deg slope (how deep the hip
sinks in each stance), then 3 s runs with one floor change at 0.3 s (the floor moved by a fraction of
the leg length, positive = lower, as ``experiment floor_drop``), on flat ground and at 15 deg. The
marathon re-draws the floor at every apex; this separates the two things it changes.

    python scripts/probe_landing.py POLICY_FILE [POLICY_FILE ...] [--fractions ...]

Run with the workspace sourced (``source scripts/env.sh``). Noise-free, so one rollout per cell.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from hopper_common.robot import robot_parameters
from hopper_learning.evaluation import Scenario, load_any_policy, rollout


def stance_minima(states: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """The lowest hip height above the floor in each stance (contact flag runs)."""
    height = states[:, 0] - floor
    contact = states[:, 6] > 0.5
    edges = np.flatnonzero(np.diff(np.r_[0, contact.astype(int), 0]))
    return np.array([height[a:b].min() for a, b in zip(edges[::2], edges[1::2])])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", type=Path)
    parser.add_argument("--fractions", type=float, nargs="+", default=[-0.5, -0.25, 0.1, 0.25, 0.5, 0.75, 1.0],
                        help="floor changes at 0.3 s, as fractions of the leg length (positive: lower)")
    args = parser.parse_args()
    leg = robot_parameters("sim").leg_length
    for path in args.policies:
        policy = load_any_policy(path)
        print(f"\n{path}")
        for slope in (0.0, 15.0):
            r = rollout(policy, Scenario(initial=1, duration_s=10.0, slope=math.radians(slope)), np.random.default_rng(0))
            mins = stance_minima(r.states, r.terrain[:, 0])
            apex = float((r.states[:, 0] - r.terrain[:, 0]).max())
            print(f"  {slope:4.0f} deg, 10 s: PHVS {r.phvs:.3f}, {r.hops} hops, {r.failure or 'no fall'}; "
                  f"hip height in stance: median minimum {np.median(mins):.3f} m, lowest {mins.min():.3f} m; apex {apex:.3f} m")
        for slope in (0.0, 15.0):
            cells = []
            for fraction in args.fractions:
                r = rollout(policy, Scenario(initial=1, duration_s=3.0, floor_drop=fraction * leg, floor_drop_time_s=0.3,
                                             slope=math.radians(slope)), np.random.default_rng(0))
                cells.append(f"{fraction:+.2f}: " + (f"{r.failure} at {r.time_until_fall:.2f} s" if r.failure else "ok"))
            print(f"  {slope:4.0f} deg, floor moved at 0.3 s by a fraction of the leg: " + "; ".join(cells))


if __name__ == "__main__":
    main()
