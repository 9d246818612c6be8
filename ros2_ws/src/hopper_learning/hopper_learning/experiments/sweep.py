"""Run many independent tasks on a local process pool (default, 2 workers) or a Ray cluster.

A task is plain data (a dict of numbers, strings and lists); a task function is named by
``"module:function"`` and must be a pure function of its task: every random draw comes from
seeds inside the task (``hopper_learning.evaluation.rollout_rng``). So the results are the same
whichever backend, worker count, chunking or order runs them; :func:`run_tasks` returns them in
task order.

Backends:

- ``workers=0``: in this process (tests, debugging).
- default: ``concurrent.futures.ProcessPoolExecutor`` with ``spawn`` workers (no fork of a live
  PyBullet client), tasks sent in chunks.
- ``ray_address="local"`` starts a private local Ray instance with ``num_cpus=workers`` (its own temp
  folder, on 127.0.0.1), also when another Ray cluster runs on the machine; any other
  address joins that cluster (``ray.init(address=...)``). Ray is optional: without it the error
  says so.

Sweep functions of the study: :func:`dynamics_task` (one iLQR optimisation of the dynamics-samples
study, fig:result_dyn_learning), :func:`ppo_task` (one PPO seed), and
``hopper_learning.evaluation:run_task`` (one rollout: noise, generalization and marathon cells).
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys
import tempfile
from concurrent.futures import as_completed
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from hopper_learning.workers import pool_executor

DEFAULT_WORKERS = 2


def resolve(function: str) -> Callable[[Mapping[str, Any]], Any]:
    """``"package.module:function"`` -> the function."""
    module, _, name = function.partition(":")
    if not module or not name:
        raise ValueError(f"task function must be 'module:function', got {function!r}")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        raise ValueError(f"cannot import task function {function!r}: {err}") from None


def run_chunk(function: str, tasks: Sequence[Mapping[str, Any]]) -> list[Any]:
    """Run ``tasks`` one after the other in this process (what a worker does with a chunk)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    fn = resolve(function)
    return [fn(task) for task in tasks]


def _chunks(n: int, size: int) -> list[range]:
    return [range(i, min(i + size, n)) for i in range(0, n, size)]


def run_tasks(
    function: str,
    tasks: Sequence[Mapping[str, Any]],
    *,
    workers: int = DEFAULT_WORKERS,
    ray_address: str | None = None,
    chunk_size: int | None = None,
    progress: bool = True,
    desc: str = "sweep",
) -> list[Any]:
    """Results of ``function(task)`` for every task, in task order."""
    resolve(function)  # fail here, not in a worker
    tasks = list(tasks)
    if not tasks:
        return []
    if workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if chunk_size is None:
        chunk_size = max(1, min(64, len(tasks) // (4 * max(workers, 1))))
    chunks = _chunks(len(tasks), chunk_size)
    from tqdm import tqdm

    bar = tqdm(total=len(tasks), desc=desc, disable=not progress, file=sys.stderr, mininterval=1.0)
    results: list[Any] = [None] * len(tasks)
    try:
        if ray_address is not None:
            _run_ray(function, tasks, chunks, results, workers, ray_address, bar)
        elif workers == 0:
            for chunk in chunks:
                for i, r in zip(chunk, run_chunk(function, [tasks[i] for i in chunk])):
                    results[i] = r
                bar.update(len(chunk))
        else:
            import multiprocessing

            with pool_executor(workers, multiprocessing.get_context("spawn")) as pool:
                futures = {pool.submit(run_chunk, function, [tasks[i] for i in chunk]): chunk for chunk in chunks}
                for future in as_completed(futures):
                    chunk = futures[future]
                    for i, r in zip(chunk, future.result()):
                        results[i] = r
                    bar.update(len(chunk))
    finally:
        bar.close()
    return results


def _run_ray(function: str, tasks, chunks, results, workers: int, address: str, bar) -> None:
    # Ray reports usage statistics to its vendor by default: nothing may leave this machine.
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
    try:
        import ray
    except ImportError:
        raise RuntimeError("a Ray address was given but the 'ray' package is not installed "
                           "(pip install ray; see the report for the tested version)") from None
    started = False
    private_temp: str | None = None
    if not ray.is_initialized():
        if address == "local":
            # address="local" starts a new instance even when a `ray start` cluster (or the record of
            # a killed one) is on this machine, where a bare ray.init(num_cpus=...) would try to join
            # it and fail. Its own temp folder keeps the other cluster's session record untouched.
            # Loopback only.
            private_temp = tempfile.mkdtemp(prefix="ray-hopper-")
            ray.init(address="local", num_cpus=max(workers, 1), include_dashboard=False, log_to_driver=False,
                     _node_ip_address="127.0.0.1", _temp_dir=private_temp)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1)(run_chunk)
        pending = {remote.remote(function, [tasks[i] for i in chunk]): chunk for chunk in chunks}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                chunk = pending.pop(ref)
                for i, r in zip(chunk, ray.get(ref)):
                    results[i] = r
                bar.update(len(chunk))
    finally:
        if started:
            ray.shutdown()
        if private_temp is not None:
            shutil.rmtree(private_temp, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# Task functions of the study
# --------------------------------------------------------------------------------------------


def dynamics_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """One iLQR optimisation of the dynamics-samples study (paper "Dynamics regularization").

    ``task = {"seed", "samples", "iterations", "steps", "dynamics_source", "out"[, "ridge",
    "prior_buffer_iterations"]}`` (``ridge: False`` drops the paper's ridge prior toward identity, its
    ablation; ``prior_buffer_iterations: k`` sizes the GMM prior's buffer to the last k iterations'
    rollouts, ``optimize.GMMConfig.buffer_iterations``); the paper uses
    30 iterations of 0.5 s (50 steps) from x0^1 with Sigma = 0.01 I sampling. Rollouts stay in
    memory (no bags: the fit sees the same arrays, the study measures sample counts, not I/O).
    Returns the final noise-free policy's PHVS over the trajectory and the run's wall time.
    """
    from hopper_learning.loop.optimize import load_config, optimize

    steps = int(task.get("steps", 50))
    overrides = {
        "run": {"x0": int(task.get("x0", 1)), "iterations": int(task["iterations"]), "samples": int(task["samples"]),
                "trajectory_steps": steps, "seed": int(task["seed"]), "write_bags": False, "eval_samples": 0,
                "dynamics_source": str(task.get("dynamics_source", "learned"))},
        "horizon": {"maximum": steps},
        "dynamics": {"use_ridge": bool(task.get("ridge", True))},
        "gmm": {"buffer_iterations": task.get("prior_buffer_iterations")},
    }
    config = load_config(None, overrides)
    result = optimize(config, task["out"], progress=False)
    s = result.summary
    return {"seed": int(task["seed"]), "samples": int(task["samples"]), "dynamics_source": s["dynamics_source"],
            "ridge": bool(task.get("ridge", True)),
            "phvs": float(s["phvs"]), "liftoffs": int(s["liftoffs"]), "failure": s["failure"],
            "final_horizon": int(s["final_horizon"]), "wall_time_s": float(s["wall_time_s"]),
            **held_out_prediction_errors(config, Path(task["out"]), int(task["seed"])),
            "out": str(task["out"])}


def held_out_prediction_errors(config: Any, out: Path, seed: int, rollouts: int = 5) -> dict[str, float]:
    """One-step errors (``dynamics.linear_gaussian.prediction_error``) of the run's last model on fresh rollouts.

    The last fitted model describes the policy whose rollouts it was fitted on: that policy runs
    ``rollouts`` more times with its own noise, from draws the run never saw, and both the fitted
    model and the simulator's finite-difference linearisation predict them. The finite differences
    are taken along the policy's noise-free rollout, not the fit's x_bar: x_bar is a mean over the
    samples, and a mean of states in and out of contact can hold the foot inside the floor (2.6 mm
    in one run), where the simulator refuses to reset.
    """
    import numpy as np

    from hopper_common.state import initial_state
    from hopper_learning.dynamics.ground_truth import linearize_simulator
    from hopper_learning.dynamics.linear_gaussian import LinearGaussianDynamics, prediction_error
    from hopper_learning.loop.optimize import run_simulator
    from hopper_learning.loop.sample_sources import run_policy
    from hopper_learning.traj_opt.ilqr import nominal_actions
    from hopper_learning.tvlg import load_npz

    models = sorted((out / "dynamics").glob("iter_*.npz"))
    if not models:
        return {"prediction_error": float("nan"), "prediction_error_fd": float("nan")}
    with np.load(models[-1], allow_pickle=False) as data:
        model = LinearGaussianDynamics(data["Fxu"], data["fc"], data["F"], data["x0_mean"], data["x0_cov"])
    policy = load_npz(out / "policies" / f"iter_{int(models[-1].stem.split('_')[1]) - 1:03d}.npz")
    sim = run_simulator(config)
    rng = np.random.default_rng([seed, 7919])
    x0 = initial_state(config.run.x0)  # where the run's rollouts started
    limit = config.ilqr.torque_limit
    held_out = [run_policy(sim, policy, x0, model.horizon, rng, limit) for _ in range(rollouts)]
    X = np.stack([r.states for r in held_out])
    U = np.stack([r.actions for r in held_out])
    nominal = run_policy(sim, policy, x0, model.horizon, None, limit).states
    finite_differences = linearize_simulator(sim, nominal, nominal_actions(policy, nominal, limit))
    return {"prediction_error": prediction_error(model, X, U), "prediction_error_fd": prediction_error(finite_differences, X, U)}


def ppo_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """One PPO training run: ``task = {"seed", "timesteps", "out", "overrides": {...}}``."""
    from hopper_learning.baselines.ppo import load_ppo_config, train_ppo

    config = load_ppo_config(None, task.get("overrides") or None)
    result = train_ppo(config, int(task["timesteps"]), int(task["seed"]), task["out"], progress=False)
    return {**result.summary, "policy": str(result.policy_path), "progress_csv": str(result.progress_csv),
            "out": str(result.out_dir)}


__all__ = ["DEFAULT_WORKERS", "dynamics_task", "ppo_task", "resolve", "run_chunk", "run_tasks"]
