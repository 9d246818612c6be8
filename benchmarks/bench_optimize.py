"""Wall time of one iLQR optimisation (50 iterations x 5 rollouts, x0^1, the packaged defaults).

Target (issue): <= 20 s per optimisation on this 2-core machine. Prints, per variant, the wall time
of the iterations and the per-stage totals from metrics.csv, plus the load average (the machine is
shared: numbers taken under load are marked as such), and a micro-benchmark of one backward pass.

    OMP_NUM_THREADS=1 HOPPER_MSGS_MSG_DIR=ros2_ws/src/hopper_msgs/msg \
    PYTHONPATH=ros2_ws/src/hopper_common:ros2_ws/src/hopper_learning:ros2_ws/src/hopper_sim \
    python benchmarks/bench_optimize.py [--variants bags_worker,bags_inline,memory] [--repeats 1]
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from hopper_learning.loop.optimize import load_config, optimize  # noqa: E402

VARIANTS = {
    "bags_worker": {"write_bags": True, "bag_workers": 1},
    "bags_inline": {"write_bags": True, "bag_workers": 0},
    "memory": {"write_bags": False},
}
STAGES = ("t_rollouts_s", "t_fit_s", "t_ilqr_s", "t_eval_s", "t_iteration_s")


def bench_variant(name: str, x0: int, repeats: int) -> None:
    walls, stage_sums, summaries = [], [], []
    for r in range(repeats):
        config = load_config(overrides={"run": {"x0": x0, "eval_samples": 0, **VARIANTS[name]}})
        with tempfile.TemporaryDirectory() as tmp:
            load_before = os.getloadavg()[0]
            start = time.perf_counter()
            result = optimize(config, Path(tmp) / "run", progress=False)
            walls.append(time.perf_counter() - start)
            rows = list(csv.DictReader(open(Path(tmp) / "run" / "metrics.csv")))
            stage_sums.append({k: sum(float(row[k]) for row in rows) for k in STAGES})
            summaries.append((result.summary["liftoffs"], result.summary["phvs"], load_before, os.getloadavg()[0]))
    med = {k: statistics.median(s[k] for s in stage_sums) for k in STAGES}
    wall = statistics.median(walls)
    lifts, phvs, l0, l1 = summaries[-1]
    print(f"{name:12s} wall {wall:6.2f} s (iterations {med['t_iteration_s']:.2f} s; rollouts+bags {med['t_rollouts_s']:.2f}, "
          f"fit {med['t_fit_s']:.2f}, ilqr {med['t_ilqr_s']:.2f}, eval {med['t_eval_s']:.2f}) "
          f"target ratio {wall / 20.0:.2f}  | {lifts} lift-offs, PHVS {phvs:.4f} | load avg {l0:.2f}->{l1:.2f}")


def bench_backward_pass() -> None:
    from hopper_learning.dynamics.linear_gaussian import LinearGaussianDynamics
    from hopper_learning.traj_opt.riccati import QuadraticTerms, backward_pass

    rng = np.random.default_rng(0)
    T = 100
    A = np.eye(7) + 0.05 * rng.normal(size=(T, 7, 7))
    B = 0.3 * rng.normal(size=(T, 7, 2))
    dyn = LinearGaussianDynamics(np.concatenate([A, B], 2), np.zeros((T, 7)), np.tile(1e-4 * np.eye(7), (T, 1, 1)),
                                 np.zeros(7), 1e-6 * np.eye(7))
    C = np.tile(np.eye(9), (T, 1, 1))
    terms = QuadraticTerms(C, rng.normal(size=(T, 9)))
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        backward_pass(dyn, np.zeros((T + 1, 7)), np.zeros((T, 2)), terms, None, 1.17)
        times.append(time.perf_counter() - t0)
    print(f"backward pass T=100 (box QP active): median {1e3 * statistics.median(times):.2f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variants", default="bags_worker,bags_inline,memory")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--x0", type=int, default=1)
    args = parser.parse_args()
    print(f"cores {os.cpu_count()}, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, target 20 s per optimisation")
    bench_backward_pass()
    for name in args.variants.split(","):
        bench_variant(name, args.x0, args.repeats)


if __name__ == "__main__":
    main()
