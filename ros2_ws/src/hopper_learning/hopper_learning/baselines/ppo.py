"""The PPO baseline of "Comparison with Proximal Policy Optimization", with stable-baselines3.

Setting (``config/ppo.yaml``): hopper_sim's :class:`~hopper_sim.env.HopperEnv` with the paper's
reward ``r_t = -(phi_h - 1.3)^2 - (phi_k - 2.3)^2 + max(0, h_dot)^2`` (pose terms off above
0.2 m/s), termination when the hip is less than 0.1 m above the floor (or at any other failure:
see hopper_sim.env), T = 100 steps, end penalty ``-(T - t)``, resets alternating x0^1 / x0^2,
torques within the nominal 1.17 N m; policy and value nets of two hidden layers of 16 ELU units,
learning rate 0.003; four workers (the paper's "four cores in parallel": SB3 ``SubprocVecEnv``);
the rest as the PPO1 baselines (2048 steps per worker and update, 10 epochs of minibatches of 64
per worker, i.e. 256 over the four whose gradients PPO1 averages, clip 0.2, GAE 0.95, linear
learning-rate decay, running observation normalisation). One departure (``terrain``, by default on):
the training episodes' floor is re-drawn at every apex (:mod:`~hopper_learning.baselines.changing_floor`);
``terrain: null`` is the paper's flat floor.

Every episode is logged to ``progress.csv`` (episode, timesteps, wall time, return, length, the
episode's PHVS ``eq:policy_perf_metric`` over T) and, every ``eval_every_episodes``, the
deterministic policy's PHVS from x0^1 and x0^2 (1 s, no noise, :mod:`hopper_learning.evaluation`).
``learning_curve.png`` plots both. The deterministic policy, the mean network with the
observation normalisation, is exported as a ``torque_net`` policy file (7-16-16-2, ELU; the
normalisation is the file's ``input_mean``/``input_std``), which evaluation.py and policy_node run.
No SB3 ``.zip`` is written: it pickles parts of the model.

Reading and judging the learning curves (episodes to reach a PHVS, to converge) is
:mod:`hopper_learning.baselines.learning_curves`.

CLI (``ros2 run hopper_learning ppo``): ``ppo --timesteps N --seed S --out runs/ppo
[--schedule-timesteps M] [--n-envs K] [--config YAML]``.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from hopper_common.state import H_DOT
from hopper_learning.baselines.learning_curves import PROGRESS_FIELDS, plot_learning_curve
from hopper_learning.config import load_yaml_config
from hopper_learning.evaluation import GroundRange


@dataclass(frozen=True)
class PPOConfig:
    learning_rate: float = 0.003
    lr_schedule: str = "linear"  # linear | constant
    # linear: the learning rate reaches 0 after this many steps (None: the run's own length). A run
    # stopped earlier is then the exact beginning of the longer run (its seed-for-seed prefix).
    schedule_timesteps: int | None = None
    n_steps: int = 2048
    batch_size: int = 256  # PPO1: 64 per worker, gradients averaged over the 4 workers
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 1.0
    max_grad_norm: float = 1e6
    hidden: tuple[int, ...] = (16, 16)
    activation: str = "elu"
    normalize_observations: bool = True
    log_std_init: float = 0.0  # PPO1's initial exploration: std 1 N m per joint
    n_envs: int = 4
    vec_env: str = "subproc"  # subproc: one process per worker (SB3 SubprocVecEnv); dummy: all in this one
    horizon: int = 100
    eval_every_episodes: int = 100
    # Training floors re-drawn at every apex within these bounds (changing_floor.py, docs/learning.md "The PPO baseline"): a
    # departure from the paper, whose flat floor (None) left PPO falling in the marathon on 6 of 7 runs
    terrain: GroundRange | None = GroundRange(max_height_fraction=1.0, max_slope_deg=15.0)

    def __post_init__(self) -> None:
        if self.lr_schedule not in ("linear", "constant"):
            raise ValueError(f"lr_schedule must be 'linear' or 'constant', got {self.lr_schedule!r}")
        if self.vec_env not in ("subproc", "dummy"):
            raise ValueError(f"vec_env must be 'subproc' or 'dummy', got {self.vec_env!r}")
        if self.activation not in ("elu", "relu", "tanh"):
            raise ValueError(f"activation must be elu, relu or tanh, got {self.activation!r}")
        for name in ("learning_rate", "n_steps", "batch_size", "n_epochs", "n_envs", "horizon", "eval_every_episodes"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PPOConfig.{name} must be positive, got {getattr(self, name)!r}")
        if self.schedule_timesteps is not None and not self.schedule_timesteps > 0:
            raise ValueError(f"PPOConfig.schedule_timesteps must be positive or null, got {self.schedule_timesteps!r}")
        if not self.hidden or any(int(h) <= 0 for h in self.hidden):
            raise ValueError(f"PPOConfig.hidden must be positive layer sizes, got {self.hidden!r}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d


def load_ppo_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> PPOConfig:
    """``config/ppo.yaml`` with ``path``'s keys and then ``overrides`` merged over it."""
    return load_yaml_config(PPOConfig, "ppo.yaml", path, overrides, "PPO config")


# --------------------------------------------------------------------------------------------
# Environment with per-episode statistics
# --------------------------------------------------------------------------------------------


class EnvFactory:
    """Builds worker ``rank``'s env (a plain object: SubprocVecEnv sends it to the worker process)."""

    def __init__(self, horizon: int, seed: int, rank: int, terrain: GroundRange | None = None) -> None:
        self.horizon, self.seed, self.rank, self.terrain = horizon, seed, rank, terrain

    def __call__(self):
        import gymnasium as gym

        from hopper_sim.env import HopperEnv

        class EpisodeStats(gym.Wrapper):
            """Adds ``info["episode_stats"]`` at the end of an episode: return, length, PHVS over T."""

            def __init__(self, env: gym.Env, horizon: int) -> None:
                super().__init__(env)
                self._horizon = horizon
                self._ret = self._up2 = 0.0
                self._len = 0

            def reset(self, **kwargs: Any):
                self._ret = self._up2 = 0.0
                self._len = 0
                return self.env.reset(**kwargs)

            def step(self, action):
                obs, reward, terminated, truncated, info = self.env.step(action)
                self._ret += reward
                self._len += 1
                self._up2 += max(0.0, float(obs[H_DOT])) ** 2
                if terminated or truncated:
                    info = dict(info)
                    info["episode_stats"] = {"return": self._ret, "length": self._len,
                                             "phvs": self._up2 / self._horizon}
                return obs, reward, terminated, truncated, info

        # HopperEnv's defaults: the nominal torque limit and termination on the first failure.
        env: gym.Env = HopperEnv(reward="ppo", horizon=self.horizon)
        if self.terrain is not None:
            from hopper_learning.baselines.changing_floor import ChangingFloor

            env = ChangingFloor(env, self.terrain, seed=self.seed * 1000 + self.rank)
        env = EpisodeStats(env, self.horizon)
        env.reset(seed=self.seed * 1000 + self.rank)
        env.action_space.seed(self.seed * 1000 + self.rank)
        return env


def make_env(config: PPOConfig, seed: int, rank: int = 0) -> EnvFactory:
    """A HopperEnv with the paper's PPO reward (on ``config.terrain``'s changing floor, if set),
    wrapped to report each episode's PHVS."""
    return EnvFactory(config.horizon, seed, rank, config.terrain)


# --------------------------------------------------------------------------------------------
# Export of the deterministic policy
# --------------------------------------------------------------------------------------------


def mean_network_arrays(model: Any, obs_rms: Any | None, epsilon: float = 1e-8) -> dict[str, Any]:
    """The mean network of an SB3 ActorCriticPolicy as weight/bias lists and input normalisation."""
    import torch.nn as nn

    policy = model.policy
    linears = [m for m in policy.mlp_extractor.policy_net if isinstance(m, nn.Linear)] + [policy.action_net]
    weights = [m.weight.detach().cpu().double().numpy().copy() for m in linears]
    biases = [m.bias.detach().cpu().double().numpy().copy() for m in linears]
    if obs_rms is not None:
        mean = np.asarray(obs_rms.mean, dtype=float).copy()
        std = np.sqrt(np.asarray(obs_rms.var, dtype=float) + epsilon)
    else:
        mean, std = np.zeros(weights[0].shape[1]), np.ones(weights[0].shape[1])
    return {"weights": weights, "biases": biases, "input_mean": mean, "input_std": std}


def export_ppo_policy(model: Any, obs_rms: Any | None, path: str | Path, activation: str,
                      provenance: Mapping[str, Any] | None = None, epsilon: float = 1e-8) -> Path:
    """Write the deterministic PPO policy as a ``torque_net`` policy file (u = mean net(x))."""
    from hopper_common.policy.file import save_policy
    from hopper_common.policy.networks import TorqueNetPolicy
    from hopper_common.robot import SIM

    a = mean_network_arrays(model, obs_rms, epsilon)
    # The env clips actions to the nominal limit (90 % of the max torque), as for every other policy.
    policy = TorqueNetPolicy(a["weights"], a["biases"], a["input_mean"], a["input_std"],
                             activation=activation, robot="sim", torque_limit=SIM.nominal_torque_limit)
    return save_policy(path, policy, provenance)


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


@dataclass
class PPOResult:
    out_dir: Path
    policy_path: Path
    progress_csv: Path
    curve_png: Path
    summary: dict[str, Any]


def deterministic_phvs(policy: Any, duration_s: float = 1.0) -> tuple[float, float]:
    """PHVS of the noise-free policy from x0^1 and x0^2 over ``duration_s``."""
    from hopper_learning.evaluation import Scenario, rollout, rollout_rng

    return tuple(rollout(policy, Scenario(initial=i, duration_s=duration_s), rollout_rng(0)).phvs for i in (1, 2))  # type: ignore[return-value]


def train_ppo(
    config: PPOConfig,
    timesteps: int,
    seed: int,
    out_dir: str | Path,
    *,
    progress: bool = True,
) -> PPOResult:
    """Train, log every episode, export the policy file and plot the learning curve."""
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import Logger
    from tqdm import tqdm

    from hopper_common.policy.networks import TorqueNetPolicy

    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out}: run folder exists and is not empty (runs are never overwritten)")
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump({**config.to_dict(), "timesteps": timesteps, "seed": seed}, sort_keys=False))
    model, venv = _build_model(config, timesteps, seed)
    # SB3's default logger makes an empty /tmp/SB3-<date> folder per run; progress.csv below is the log.
    model.set_logger(Logger(folder=None, output_formats=[]))
    progress_csv = out / "progress.csv"
    fh = open(progress_csv, "w", newline="")
    writer = csv.DictWriter(fh, fieldnames=PROGRESS_FIELDS)
    writer.writeheader()
    rows: list[dict[str, Any]] = []
    start = time.perf_counter()
    eval_time = [0.0]

    def current_policy() -> TorqueNetPolicy:
        a = mean_network_arrays(model, venv.obs_rms if config.normalize_observations else None)
        return TorqueNetPolicy(a["weights"], a["biases"], a["input_mean"], a["input_std"],
                               activation=config.activation)  # the nominal limit, as the export

    bar = tqdm(total=timesteps, desc=f"ppo seed {seed}", disable=not progress, file=sys.stderr, mininterval=1.0)

    class Log(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                stats = info.get("episode_stats")
                if stats is None:
                    continue
                row = _episode_row(len(rows) + 1, self.num_timesteps, time.perf_counter() - start - eval_time[0], stats)
                if row["episode"] % config.eval_every_episodes == 0:
                    t0 = time.perf_counter()
                    p1, p2 = deterministic_phvs(current_policy())
                    eval_time[0] += time.perf_counter() - t0  # evaluation is not training time
                    row.update(phvs_eval_x01=p1, phvs_eval_x02=p2, phvs_eval=0.5 * (p1 + p2))
                rows.append(row)
                writer.writerow({k: _fmt(v) for k, v in row.items()})
                if row["phvs_eval"] != "":
                    fh.flush()  # a run in progress can be followed
            bar.update(self.training_env.num_envs)
            if rows and self.n_calls % 50 == 0:
                bar.set_postfix(ep=len(rows), ret=f"{rows[-1]['return']:.1f}")
            return True

    try:
        model.learn(total_timesteps=timesteps, callback=Log())
    finally:
        bar.close()
        wall = time.perf_counter() - start - eval_time[0]
    final = deterministic_phvs(current_policy())
    row = {"episode": len(rows), "timesteps": model.num_timesteps, "wall_time_s": wall, "return": "", "length": "",
           "phvs_train": "", "phvs_eval_x01": final[0], "phvs_eval_x02": final[1], "phvs_eval": 0.5 * sum(final)}
    writer.writerow({k: _fmt(v) for k, v in row.items()})
    fh.close()
    summary = _summary(seed, int(model.num_timesteps), rows, wall, final, config.n_envs)
    policy_path, curve = _write_results(model, venv, config, timesteps, seed, out, summary)
    return PPOResult(out, policy_path, progress_csv, curve, summary)


def _episode_row(episode: int, timesteps: int, wall_time_s: float, stats: dict[str, Any]) -> dict[str, Any]:
    """A progress.csv row of a finished training episode (its evaluation cells still empty)."""
    return {"episode": episode, "timesteps": timesteps, "wall_time_s": wall_time_s, "return": stats["return"],
            "length": stats["length"], "phvs_train": stats["phvs"], "phvs_eval_x01": "", "phvs_eval_x02": "",
            "phvs_eval": ""}


def _summary(seed: int, timesteps: int, rows: list[dict[str, Any]], wall: float, final: tuple[float, float],
             n_envs: int) -> dict[str, Any]:
    return {
        "seed": seed, "timesteps": timesteps, "episodes": len(rows), "wall_time_s": wall,
        "phvs_x01": final[0], "phvs_x02": final[1], "phvs": 0.5 * sum(final),
        "mean_return_last_100": float(np.mean([r["return"] for r in rows[-100:]])) if rows else None,
        "threads": 1, "n_envs": n_envs,
    }


def _build_model(config: PPOConfig, timesteps: int, seed: int):
    """SB3's PPO on the seeded vectorised hopper env: (model, venv)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    torch.manual_seed(seed)
    torch.set_num_threads(1)
    factories = [make_env(config, seed, rank) for rank in range(config.n_envs)]
    # forkserver: the workers do not inherit this process's torch/pybullet state.
    venv = SubprocVecEnv(factories, start_method="forkserver") if config.vec_env == "subproc" else DummyVecEnv(factories)
    if config.normalize_observations:
        # clip_obs huge: the exported numpy net has no clip, so training must not clip either.
        venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=1e9, gamma=config.gamma)
    lr = config.learning_rate
    span = float(config.schedule_timesteps or timesteps)

    def linear(remaining: float) -> float:  # SB3's progress_remaining: 1 - steps done / this run's steps
        return lr * max(0.0, 1.0 - (1.0 - remaining) * timesteps / span)

    schedule = linear if config.lr_schedule == "linear" else lr
    activation = {"elu": torch.nn.ELU, "relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[config.activation]
    model = PPO(
        "MlpPolicy", venv, learning_rate=schedule, n_steps=config.n_steps, batch_size=config.batch_size,
        n_epochs=config.n_epochs, gamma=config.gamma, gae_lambda=config.gae_lambda, clip_range=config.clip_range,
        ent_coef=config.ent_coef, vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm, seed=seed,
        device="cpu", verbose=0,
        policy_kwargs={"net_arch": {"pi": list(config.hidden), "vf": list(config.hidden)}, "activation_fn": activation,
                       "log_std_init": config.log_std_init},
    )
    return model, venv


def _write_results(model, venv, config: PPOConfig, timesteps: int, seed: int, out: Path,
                   summary: dict[str, Any]) -> tuple[Path, Path]:
    """The policy file (with provenance), summary.json and the learning curve; closes the env."""
    from hopper_common.policy.file import make_provenance

    provenance = make_provenance({**config.to_dict(), "timesteps": timesteps, "seed": seed},
                                 trained_by="hopper_learning.ppo", summary=summary)
    policy_path = export_ppo_policy(model, venv.obs_rms if config.normalize_observations else None,
                                    out / "ppo.policy.safetensors", config.activation, provenance)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    curve = plot_learning_curve(out / "progress.csv", out / "learning_curve.png")
    venv.close()
    return policy_path, curve


def _fmt(value: Any) -> Any:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    return value
