"""The policies the experiments measure, built with the stack's own training code when none are given.

Paper "Training procedure": one iLQR policy per initial state (50 iterations of 5 rollouts, 1 s,
learned dynamics: :func:`hopper_learning.loop.optimize.optimize`); the distillation data are rollouts of
each iLQR policy with ``Sigma_t = gamma I`` for gamma in [0, 0.30] in steps of 0.01, five per level,
storing x_t with the policy's k_t, K_t, x_hat_t and noise-free command g_t; the torque and
feedback networks are trained on them with :func:`hopper_learning.distill.training.train_policies`; PPO with
:func:`hopper_learning.baselines.ppo.train_ppo`. A pipeline run folder given to the report replaces all this.

Rollouts stay in memory here (no bags); the pipeline proper goes through rosbag2 bags.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from hopper_common.state import initial_state
from hopper_learning.experiments.common import Context


def ilqr_runs(ctx: Context, work: Path) -> dict[int, dict[str, Any]]:
    """Optimise the iLQR policy of x0^1 and x0^2 (in parallel); summaries per x0."""
    p = ctx.section("sample_efficiency")
    tasks = [{"x0": x0, "seed": ctx.seed + x0, "samples": int(p["ilqr_samples"]), "iterations": int(p["ilqr_iterations"]),
              "steps": 100, "out": str(work / f"ilqr_x0{x0}")} for x0 in (1, 2)]
    done = {i: finished_run(t) for i, t in enumerate(tasks)}
    todo = [t for i, t in enumerate(tasks) if done[i] is None]
    fresh = iter(ctx.run("hopper_learning.experiments.sweep:dynamics_task", todo, "iLQR x0^1, x0^2") if todo else [])
    return {x0: done[i] if done[i] is not None else next(fresh) for i, x0 in enumerate((1, 2))}


def finished_run(task: dict[str, Any]) -> dict[str, Any] | None:
    """The result of an optimiser run already in ``task["out"]`` with the same settings, if any."""
    import json

    summary = Path(task["out"]) / "summary.json"
    config = Path(task["out"]) / "config.yaml"
    if not (summary.is_file() and config.is_file()):
        return None
    import yaml

    run = (yaml.safe_load(config.read_text()) or {}).get("run", {})
    if any(run.get(k) != task[k] for k in ("x0", "seed", "samples", "iterations")) or run.get("trajectory_steps") != task["steps"]:
        return None
    s = json.loads(summary.read_text())
    return {"seed": task["seed"], "samples": task["samples"], "dynamics_source": s["dynamics_source"],
            "phvs": float(s["phvs"]), "liftoffs": int(s["liftoffs"]), "failure": s["failure"],
            "final_horizon": int(s["final_horizon"]), "wall_time_s": float(s["wall_time_s"]), "out": task["out"]}


def distillation_data(ctx: Context, policy_paths: dict[int, Path]):
    """The paper's distillation set from the iLQR policies (see the module doc)."""
    from hopper_learning.distill.data import DistillDataset
    from hopper_learning.loop.sample_sources import run_policy
    from hopper_learning.tvlg import load_npz
    from hopper_sim.simulator import HopperSimulator, SimConfig

    p = ctx.section("sample_efficiency")
    start, stop, step = (float(v) for v in p["distill_gammas"])
    gammas = np.round(np.arange(start, stop + 1e-9, step), 10)
    rng = np.random.default_rng([ctx.seed, 77])
    sim = HopperSimulator(SimConfig(seed=ctx.seed))
    parts: dict[str, list[np.ndarray]] = {n: [] for n in ("states", "g", "k", "K", "x_hat", "rollout")}
    sources: list[str] = []
    levels: list[float] = []
    for x0, path in policy_paths.items():
        base = load_npz(path)
        steps = base.horizon
        for gamma in gammas:
            policy = base.with_sigma(float(gamma))
            for i in range(int(p["distill_rollouts"])):
                r = run_policy(sim, policy, initial_state(x0), steps, rng)
                x = r.states[:-1]
                parts["states"].append(x)
                parts["g"].append(policy.means(x))
                parts["k"].append(policy.k[:steps])
                parts["K"].append(policy.K[:steps])
                parts["x_hat"].append(policy.x_hat[:steps])
                parts["rollout"].append(np.full(len(x), len(sources), dtype=np.int64))
                sources.append(f"ilqr_x0{x0}/gamma_{gamma:.2f}/rollout_{i}")
                levels.append(float(gamma))
    sim.close()
    arrays = {n: np.concatenate(v) for n, v in parts.items()}
    return DistillDataset(**arrays, sources=tuple(sources), noise_levels=tuple(levels)), len(sources)


def wait_for_ppo_run(run: Path, timeout_s: float, poll_s: float = 15.0) -> Path:
    """The policy of a ``ppo`` run folder, waiting for a run still in progress to write it."""
    import time

    policy = Path(run) / "ppo.policy.safetensors"
    deadline = time.monotonic() + timeout_s
    while not (policy.is_file() and (Path(run) / "summary.json").is_file()):
        if not Path(run).is_dir():
            raise FileNotFoundError(f"{run}: no such PPO run folder")
        if time.monotonic() > deadline:
            raise FileNotFoundError(f"{run}: no ppo.policy.safetensors after waiting {timeout_s:.0f} s")
        time.sleep(poll_s)
    return policy


def build_policies(ctx: Context, work: Path, ppo_run: Path | None = None, need_curves: bool = False,
                   include_ppo: bool = True, ppo_wait_s: float = 0.0) -> dict[str, Any]:
    """Fill the missing roles of ``ctx.policies``; returns what was built and how long it took.

    ``ppo_run``: a PPO run folder to take the policy from (waiting up to ``ppo_wait_s`` for a run
    in progress); without one PPO is trained here (``include_ppo=False`` skips PPO for now).
    """
    import time

    from hopper_learning.distill.train_config import load_train_config
    from hopper_learning.distill.training import train_policies

    p = ctx.section("sample_efficiency")
    info: dict[str, Any] = {"built": [], "wall_time_s": {}}
    work.mkdir(parents=True, exist_ok=True)
    need_ilqr = not all(r in ctx.policies for r in ("ilqr_x01", "ilqr_x02"))
    need_nets = not all(r in ctx.policies for r in ("torque_net", "feedback_net"))
    runs: dict[int, dict[str, Any]] = {}
    if need_ilqr or need_nets or need_curves:  # the sample-efficiency curve needs their metrics.csv
        t0 = time.perf_counter()
        runs = ilqr_runs(ctx, work)
        info["wall_time_s"]["ilqr"] = time.perf_counter() - t0
    info["ilqr_runs"] = runs
    if need_ilqr:
        for x0, r in runs.items():
            ctx.policies[f"ilqr_x0{x0}"] = Path(r["out"]) / "policy.npz"
        info["built"] += ["ilqr_x01", "ilqr_x02"]
    if need_nets:
        t0 = time.perf_counter()
        sources = {x0: Path(ctx.policies[f"ilqr_x0{x0}"]) for x0 in (1, 2)}
        if any(s.suffix != ".npz" for s in sources.values()):
            sources = {x0: Path(r["out"]) / "policy.npz" for x0, r in runs.items()}
        data, n_rollouts = distillation_data(ctx, sources)
        config = load_train_config(overrides={"seed": ctx.seed})
        batches = int(p["train_batches"])
        config = replace(config, torque_net=replace(config.torque_net, batches=batches),
                         feedback_net=replace(config.feedback_net, batches=batches))
        report = train_policies(data, config, work / "networks", progress=ctx.progress)
        for kind in ("torque_net", "feedback_net"):
            ctx.policies[kind] = report.files[kind]
        info["built"] += ["torque_net", "feedback_net"]
        info["distillation"] = {"rollouts": n_rollouts, "samples": len(data),
                                "held_out": {k: report.metrics[k]["held_out"] for k in ("torque_net", "feedback_net")}}
        info["wall_time_s"]["distillation"] = time.perf_counter() - t0
    if "ppo" not in ctx.policies and include_ppo:
        if ppo_run is not None:
            ctx.policies["ppo"] = wait_for_ppo_run(Path(ppo_run), ppo_wait_s)
        else:
            t0 = time.perf_counter()
            overrides = dict(p.get("ppo_overrides") or {})
            tasks = [{"seed": ctx.seed + s, "timesteps": int(p["ppo_timesteps"]), "overrides": overrides,
                      "out": str(work / f"ppo_seed{ctx.seed + s}")} for s in range(int(p.get("ppo_seeds", 1)))]
            results = ctx.run("hopper_learning.experiments.sweep:ppo_task", tasks, "PPO seeds")
            ctx.policies["ppo"] = Path(results[0]["policy"])
            info["ppo_runs"] = results
            info["built"].append("ppo")
            info["wall_time_s"]["ppo"] = time.perf_counter() - t0
    return info
