"""PPO baseline speed: bare env steps vs SB3 PPO training steps on this machine (one thread).

    python benchmarks/bench_ppo.py [--repeats 3] [--updates 2]

Prints medians of: HopperEnv (PPO reward) steps per second with random torques; PPO training
timesteps per second with config/ppo.yaml's 4 workers (rollouts of 2048 steps per worker + 10
epochs of minibatches of 256 per update, the paper's network and learning rate), once with the
workers in their own processes (SB3 SubprocVecEnv, the default) and once in this process
(DummyVecEnv; the same numbers, test_ppo checks it); the share of training time spent outside the
simulator; and what that means for the paper's ~5000 episodes of 100 steps.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
for pkg in ("hopper_common", "hopper_sim", "hopper_learning"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))

import numpy as np  # noqa: E402


def env_steps_per_s(steps: int) -> float:
    from hopper_learning.baselines.ppo import PPOConfig, make_env

    env = make_env(PPOConfig(), seed=0)()
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(rng.uniform(-1.3, 1.3, 2).astype(np.float32))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def ppo_steps_per_s(updates: int, seed: int, vec_env: str) -> tuple[float, int]:
    from hopper_learning.baselines.ppo import load_ppo_config, train_ppo

    config = load_ppo_config(overrides={"eval_every_episodes": 10**9, "vec_env": vec_env})
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = train_ppo(config, updates * config.n_steps * config.n_envs, seed, Path(tmp) / "run", progress=False)
        wall = time.perf_counter() - t0
    return result.summary["timesteps"] / wall, result.summary["episodes"]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--updates", type=int, default=1, help="PPO updates (4 x 2048 steps each) per repeat")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    env_rates = [env_steps_per_s(2000) for _ in range(args.repeats)]
    rates: dict[str, list[float]] = {"subproc": [], "dummy": []}
    for s in range(args.repeats):  # interleaved: both runners see the same load
        for mode in rates:
            rates[mode].append(ppo_steps_per_s(args.updates, s, mode)[0])
    env_med = statistics.median(env_rates)
    ppo_med, dummy_med = statistics.median(rates["subproc"]), statistics.median(rates["dummy"])
    print(f"env steps/s (random torques, resets on termination): median {env_med:.0f} over {args.repeats}")
    print(f"PPO training timesteps/s, 4 workers in SubprocVecEnv: median {ppo_med:.0f} over {args.repeats}")
    print(f"PPO training timesteps/s, the same 4 envs in DummyVecEnv: median {dummy_med:.0f} "
          f"(dummy / subproc {dummy_med / ppo_med:.2f}x)")
    print(f"ratio env / PPO: {env_med / ppo_med:.2f}x (share of PPO wall time outside the simulator: "
          f"{1 - ppo_med / env_med:.0%})")
    print(f"paper's ~5000 episodes x 100 steps = 500k steps: {500_000 / ppo_med / 60:.1f} min of 4-worker PPO here "
          f"(paper: 5:40 min to converge on a 2.9 GHz i7)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
