"""The PPO baseline of "Comparison with Proximal Policy Optimization", with stable-baselines3.

The command line of :mod:`hopper_learning.baselines.ppo`.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Sequence

from hopper_learning.baselines.ppo import load_ppo_config, train_ppo


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ppo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", required=True, help="run folder (created; never overwritten)")
    parser.add_argument("--config", help="PPO YAML (default: config/ppo.yaml)")
    parser.add_argument("--n-envs", type=int, help="parallel environments (default from the config)")
    parser.add_argument("--schedule-timesteps", type=int,
                        help="the learning rate decays to 0 over this many steps (default: --timesteps); "
                             "a shorter run is then the beginning of that longer one")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        overrides = {k: v for k, v in (("n_envs", args.n_envs), ("schedule_timesteps", args.schedule_timesteps)) if v}
        config = load_ppo_config(args.config, overrides or None)
        result = train_ppo(config, args.timesteps, args.seed, args.out, progress=not args.quiet)
    except (ValueError, FileExistsError) as err:
        print(f"ppo: {err}", file=sys.stderr)
        return 2
    s = result.summary
    print(f"PPO seed {s['seed']}: {s['episodes']} episodes, {s['timesteps']} steps, {s['wall_time_s']:.1f} s; "
          f"deterministic PHVS x0^1 {s['phvs_x01']:.4f}, x0^2 {s['phvs_x02']:.4f}; policy {result.policy_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
