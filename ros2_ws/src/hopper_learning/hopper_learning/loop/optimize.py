"""An iLQR optimisation run (paper Sections II-III, "Training procedure"): its config and its run folder.

The iterations themselves are :func:`hopper_learning.loop.iteration.iterate` (rollouts, each a rosbag2
bag read back for the fit -> dynamics -> KL-constrained iLQR step -> horizon). This module gives
them their config, initial policy and simulator and stores what they return: everything an
iteration measures goes to ``metrics.csv``; every iteration's policy to ``policies/iter_XXX.npz``.

``dynamics_source: ground_truth`` is the reference of ``fig:result_dyn_learning``: the same loop
with the simulator linearised by finite differences along the noise-free rollout instead of the fit.

Initial policy ("randomly initialized" in the paper): zero feedforward with a joint PD hold about
x0's joint angles (kp = 1 N m/rad, the physical joint damping does the damping) and Sigma = 0.01 I.
It lets the robot fall and land crouched; the optimiser has to discover the push-off.

Command line: :mod:`hopper_learning.cli.optimize`.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from hopper_common.metrics import count_liftoffs, min_base_height, phvs
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.robot import RobotParameters, robot_parameters
from hopper_common.state import INITIAL_STATES, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, initial_state
from hopper_learning.config import from_mapping, merged_yaml
from hopper_learning.distill.domain import DynamicsRange, SampleRobots
from hopper_learning.dynamics.gmm_prior import GMMPrior
from hopper_learning.dynamics.linear_gaussian import DynamicsFitConfig
from hopper_learning.loop.iteration import LoopSettings, LoopState, iterate, loop_metadata
from hopper_learning.loop.sample_sources import (
    BagRolloutSource,
    RolloutSource,
    SimulatorRolloutSource,
    run_policy,
)
from hopper_learning.simulator import make_simulator
from hopper_learning.traj_opt.cost import HopperJumpCost
from hopper_learning.traj_opt.horizon import AdaptiveHorizon
from hopper_learning.traj_opt.ilqr import ILQRConfig
from hopper_learning.tvlg import pd_hold_policy, save_npz
from hopper_sim.sim_config import FALL_HIP_HEIGHT_M

LOG = logging.getLogger("hopper_learning.loop.optimize")


@dataclass(frozen=True)
class RunConfig:
    x0: int = 1
    iterations: int = 50
    samples: int = 5
    trajectory_steps: int = 100  # 1 s at 100 Hz
    seed: int = 0
    dynamics_source: str = "learned"  # learned | ground_truth
    write_bags: bool = True
    min_valid_rollouts: int = 2
    on_ill_conditioned: str = "skip"  # skip: keep the old policy that iteration; use: pseudo-inverse (ablation)
    eval_samples: int = 10  # extra noisy 1 s rollouts at the end for the final PHVS (besides the mean)
    eval_every: int = 1  # noise-free 1 s evaluation rollout every this many iterations (and the last)
    bag_workers: int = 0  # processes writing/reading bags while the simulator runs (0: inline)


@dataclass(frozen=True)
class InitialPolicyConfig:
    kp: float = 1.0
    kd: float = 0.0
    sigma: float = 0.01


@dataclass(frozen=True)
class GMMConfig:
    components: int = 5
    buffer_rollouts: int = 20
    # None: the buffer holds buffer_rollouts rollouts whatever the count per iteration (GPS's max_samples);
    # k: k x run.samples, the last k iterations' rollouts (when none was rejected), so that fewer rollouts
    # per iteration also give the prior fewer transitions (the dynamics-samples study, reports/README.md)
    buffer_iterations: int | None = None
    strength: float = 1.0

    def __post_init__(self) -> None:
        if self.buffer_iterations is not None and self.buffer_iterations < 1:
            raise ValueError(f"gmm.buffer_iterations must be a positive number of iterations or null, got {self.buffer_iterations}")

    def buffer_size(self, samples: int) -> int:
        """Rollouts the prior's buffer holds for ``samples`` rollouts per iteration."""
        return self.buffer_rollouts if self.buffer_iterations is None else self.buffer_iterations * samples


@dataclass(frozen=True)
class SimulatorSettings:
    robot: str = "sim"  # hopper_common.robot parameter set the rollouts run on (sim | real)
    substep_s: float = 0.0005
    solver_iterations: int = 50
    # The simulator's "fall" line [m of hip height]. Its failure latch keeps the first failure only, and the
    # horizon rule sees a collapse (knee or hip on the floor) only when that is the first: a landing that
    # dips below the line hides every later collapse of the rollout. null: no line, a failure is a collapse.
    fall_height: float | None = FALL_HIP_HEIGHT_M
    # Ours, off by default: each noisy sample on a robot drawn from these ranges (stratified over an
    # iteration's samples, hopper_learning.distill.domain.SampleRobots), e.g. {joint_damping: [0.005, 0.03]}
    # for a robot whose damping is unknown. The noise-free evaluation rollouts stay on `robot`.
    domain: DynamicsRange | None = None

    def __post_init__(self) -> None:
        robot_parameters(self.robot)  # an unknown name is a ValueError naming the known sets
        if self.fall_height is not None and not math.isfinite(self.fall_height):
            raise ValueError(f"simulator.fall_height must be a height [m] or null, got {self.fall_height!r}")


@dataclass(frozen=True)
class OptimizeConfig:
    run: RunConfig = field(default_factory=RunConfig)
    initial_policy: InitialPolicyConfig = field(default_factory=InitialPolicyConfig)
    horizon: AdaptiveHorizon = field(default_factory=AdaptiveHorizon)
    dynamics: DynamicsFitConfig = field(default_factory=DynamicsFitConfig)
    gmm: GMMConfig = field(default_factory=GMMConfig)
    ilqr: ILQRConfig = field(default_factory=ILQRConfig)
    cost: dict[str, Any] = field(default_factory=dict)  # HopperJumpCost fields
    simulator: SimulatorSettings = field(default_factory=SimulatorSettings)

    @property
    def robot(self) -> RobotParameters:
        return robot_parameters(self.simulator.robot)

    def cost_function(self) -> HopperJumpCost:
        values = dict(self.cost)
        values["robot"] = self.robot
        for key in ("jump_target", "land_target"):
            if key in values:
                values[key] = tuple(float(v) for v in values[key])
        return HopperJumpCost(**values)

    def to_dict(self) -> dict[str, Any]:
        out = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = dict(value) if isinstance(value, dict) else dataclasses.asdict(value)
        return out


_COST_FIELDS = {f.name for f in dataclasses.fields(HopperJumpCost)} - {"robot"}


def config_from_mapping(data: Mapping[str, Any], source: str = "config") -> OptimizeConfig:
    """Build a config from nested mappings (:func:`hopper_learning.config.from_mapping`'s rule) and
    check what spans sections; every problem is a ValueError naming the key.

    ``ilqr.torque_limit: null`` is the nominal limit of ``simulator.robot`` (90 % of its maximum
    torque, Section II-C), resolved here so the run's ``config.yaml`` records the number used.
    """
    data = {key: dict(value) if isinstance(value, Mapping) else value for key, value in data.items()}
    ilqr = data.get("ilqr")
    if isinstance(ilqr, dict) and "torque_limit" in ilqr and ilqr["torque_limit"] is None:
        robot = (data.get("simulator") or {}).get("robot", SimulatorSettings.robot)
        try:
            ilqr["torque_limit"] = round(robot_parameters(str(robot)).nominal_torque_limit, 12)
        except ValueError as err:
            raise ValueError(f"{source}: simulator.robot: {err}") from None
    config = from_mapping(OptimizeConfig, data, source)
    bad = set(config.cost) - _COST_FIELDS
    if bad:
        raise ValueError(f"{source}: unknown key(s) {sorted(bad)} in section 'cost'; known: {sorted(_COST_FIELDS)}")
    run = config.run
    if run.x0 not in INITIAL_STATES:
        raise ValueError(f"{source}: run.x0 must be 1, 2 or 3 (the paper's initial states, ours standing at rest), "
                         f"got {run.x0}")
    if run.dynamics_source not in ("learned", "ground_truth"):
        raise ValueError(f"{source}: run.dynamics_source must be 'learned' or 'ground_truth', got {run.dynamics_source!r}")
    if run.on_ill_conditioned not in ("skip", "use"):
        raise ValueError(f"{source}: run.on_ill_conditioned must be 'skip' or 'use', got {run.on_ill_conditioned!r}")
    if run.samples < 1 or run.iterations < 0 or run.trajectory_steps < config.horizon.initial:
        raise ValueError(f"{source}: need samples >= 1, iterations >= 0, trajectory_steps >= horizon.initial")
    if config.horizon.maximum > run.trajectory_steps:
        raise ValueError(f"{source}: horizon.maximum {config.horizon.maximum} exceeds run.trajectory_steps {run.trajectory_steps}")
    try:
        config.cost_function()
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: section 'cost': {err}") from None
    return config


def load_config(path: str | Path | None = None, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> OptimizeConfig:
    """The packaged ``config/optimize.yaml``, then the keys of ``path`` (if given), then ``overrides``."""
    return config_from_mapping(*merged_yaml("optimize.yaml", path, overrides, "optimisation config"))


def initial_policy(config: OptimizeConfig, x0: np.ndarray) -> TvlgPolicy:
    p = config.initial_policy
    policy = pd_hold_policy(
        x0, config.run.trajectory_steps, kp=p.kp, kd=p.kd, sigma=p.sigma,
        joint_indices=((PHI_H, PHI_H_DOT), (PHI_K, PHI_K_DOT)),
        robot=config.robot.name, torque_limit=config.ilqr.torque_limit,
    )
    policy.metadata.update({"kind": "tvlg", "x0": str(config.run.x0), "iteration": "0", "robot": config.robot.name})
    return policy


METRIC_FIELDS = (
    "iteration", "horizon", "phvs_samples", "phvs_eval", "liftoffs_eval", "min_h_samples", "min_h_eval",
    "failure_eval", "cost_samples", "cost_eval", "predicted_cost", "kl", "eta", "converged", "retreated",
    "n_backward_passes", "n_clamped", "cond_median", "cond_max", "n_ill_conditioned", "n_rollouts",
    "n_rejected", "step_mult", "kl_epsilon", "predicted_improvement", "actual_improvement",
    "t_rollouts_s", "t_fit_s", "t_ilqr_s", "t_eval_s", "t_iteration_s", "message",
)


@dataclass
class OptimizeResult:
    policy: TvlgPolicy
    metrics: list[dict[str, Any]]
    out_dir: Path
    final_states: np.ndarray  # noise-free 1 s rollout of the final policy
    summary: dict[str, Any]


def _simulator_settings(config: OptimizeConfig) -> dict[str, Any]:
    """make_simulator's keywords for the run, but the robot: its substeps, solver, seed and fall line."""
    s = config.simulator
    return {"substep_s": s.substep_s, "solver_iterations": s.solver_iterations, "seed": config.run.seed,
            "fall_height": -math.inf if s.fall_height is None else s.fall_height}


def run_simulator(config: OptimizeConfig):
    """A new simulator with the run's settings and seed; the caller closes it."""
    return make_simulator(robot=config.simulator.robot, **_simulator_settings(config))


def sample_robots(config: OptimizeConfig) -> SampleRobots | None:
    """The drawn robots of the run's noisy samples (``simulator.domain``), keyed by its seed and start; None: none."""
    if config.simulator.domain is None:
        return None
    return SampleRobots(config.simulator.domain, config.robot, (config.run.seed, config.run.x0), **_simulator_settings(config))


def gmm_prior(config: OptimizeConfig, rng: np.random.Generator) -> GMMPrior:
    """A run's empty GMM prior (its own stream drawn from ``rng``), sized by ``config.gmm``."""
    g = config.gmm
    return GMMPrior(g.components, g.buffer_size(config.run.samples), g.strength,
                    rng=np.random.default_rng(rng.integers(2**63)))


def loop_settings(config: OptimizeConfig, **overrides: Any) -> LoopSettings:
    """What stays fixed over the loop's iterations, from the run's config (``overrides``: LoopSettings fields)."""
    run = config.run
    settings = LoopSettings(x0=initial_state(run.x0), samples=run.samples, cost=config.cost_function(), ilqr=config.ilqr,
                            dynamics=config.dynamics, horizon=config.horizon,
                            learned_dynamics=run.dynamics_source == "learned",
                            use_ill_conditioned=run.on_ill_conditioned == "use", trajectory_steps=run.trajectory_steps)
    return dataclasses.replace(settings, **overrides)


def optimize(
    config: OptimizeConfig,
    out_dir: str | Path,
    progress: bool = True,
    source: RolloutSource | None = None,
    msg_dir: str | Path | None = None,
) -> OptimizeResult:
    """Run the optimisation; writes ``out_dir``/{config.yaml, metrics.csv, policies/, bags/, summary.json}."""
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out}: run folder exists and is not empty (runs are never overwritten)")
    (out / "policies").mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(yaml.safe_dump(config.to_dict(), sort_keys=False))
    run = config.run
    sim = run_simulator(config)
    owned = None
    if source is None:
        limit = config.ilqr.torque_limit
        robots = sample_robots(config)
        owned = source = (BagRolloutSource(sim, out / "bags", run.min_valid_rollouts, msg_dir, run.bag_workers, limit,
                                           robots)
                          if run.write_bags else SimulatorRolloutSource(sim, limit, robots))
    try:
        return _optimize_loop(config, out, progress, source, sim)
    finally:
        if isinstance(owned, BagRolloutSource):
            owned.close()
        sim.close()


def _optimize_loop(config: OptimizeConfig, out: Path, progress: bool, source: RolloutSource, sim) -> OptimizeResult:
    run = config.run
    rng = np.random.default_rng(run.seed)
    settings = loop_settings(config)
    x0 = settings.x0
    policy = initial_policy(config, x0)
    save_npz(policy, out / "policies" / "iter_000.npz")
    prior = gmm_prior(config, rng)
    state = LoopState(policy=policy, prior=prior, horizon=config.horizon.initial, eta=1.0, rng=rng)
    metrics: list[dict[str, Any]] = []
    try:
        from tqdm import tqdm

        bar = tqdm(range(1, run.iterations + 1), desc=f"optimize x0^{run.x0}", disable=not progress, file=sys.stderr)
    except ImportError:  # pragma: no cover - tqdm is a declared dependency
        bar = range(1, run.iterations + 1)
    with open(out / "metrics.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=METRIC_FIELDS)
        writer.writeheader()
        for it in bar:
            horizon = state.horizon
            step = iterate(state, settings, source, sim, it,
                           evaluate=it % max(1, run.eval_every) == 0 or it == run.iterations)
            batch, row = step.batch, step.row
            if step.dynamics is not None:
                _save_dynamics(out / "dynamics" / f"iter_{it:03d}.npz", step.dynamics, step.x_bar, step.diagnostics)
            policy = state.policy
            policy.metadata.update(loop_metadata(it, horizon, state))
            save_npz(policy, out / "policies" / f"iter_{it:03d}.npz")
            writer.writerow({k: _fmt(row.get(k, "")) for k in METRIC_FIELDS})
            fh.flush()
            metrics.append(row)
            if hasattr(bar, "set_postfix"):
                bar.set_postfix(T=row["horizon"], phvs=f"{row['phvs_samples']:.3f}",
                                hops=row.get("liftoffs_eval", "-"), kl=f"{row.get('kl', float('nan')):.2f}")
    horizon = state.horizon
    save_npz(policy, out / "policy.npz")
    last_bags = [r.source for r in batch.rollouts if r.source] if metrics else []
    final = source.evaluate(policy, x0, run.trajectory_steps)
    noisy = [run_policy(sim, policy, x0, run.trajectory_steps, rng) for _ in range(run.eval_samples)]
    summary = {
        "x0": run.x0, "iterations": run.iterations, "samples": run.samples, "dynamics_source": run.dynamics_source,
        "final_horizon": int(metrics[-1]["horizon"]) if metrics else horizon,
        "phvs": phvs(final.states), "liftoffs": count_liftoffs(final.states, config.robot), "failure": final.failure or "",
        "min_h": min_base_height(final.states),
        "phvs_noisy_mean": float(np.mean([phvs(r.states) for r in noisy])) if noisy else None,
        "liftoffs_noisy": [count_liftoffs(r.states, config.robot) for r in noisy],
        "wall_time_s": float(sum(m["t_iteration_s"] for m in metrics)),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    _save_common_policy(out / "tvlg.policy.safetensors", policy, config, last_bags, summary)
    np.savez(out / "final_rollout.npz", states=final.states, actions=final.actions)
    try:
        from hopper_learning.plots import plot_run

        plot_run(out)
    except ImportError as err:  # matplotlib missing: the numbers are written anyway
        LOG.warning("no run.png: %s", err)
    return OptimizeResult(policy=policy, metrics=metrics, out_dir=out, final_states=final.states, summary=summary)


def _save_dynamics(path: Path, dynamics, x_bar: np.ndarray, diag) -> None:
    """The fitted (or finite-difference) model of one iteration, with its per-step condition numbers."""
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {} if diag is None else {"condition": diag.condition, "ill_conditioned": diag.ill_conditioned}
    np.savez(path, Fxu=dynamics.Fxu, fc=dynamics.fc, F=dynamics.F, x0_mean=dynamics.x0_mean,
             x0_cov=dynamics.x0_cov, x_bar=x_bar, **extra)


def _save_common_policy(path: Path, policy: TvlgPolicy, config: OptimizeConfig, bags: list[str], summary: dict) -> None:
    """The final policy in the stack's ``*.policy.safetensors`` format (what policy_node loads)."""
    try:
        from hopper_common.policy.file import make_provenance, save_policy
    except ImportError as err:  # safetensors missing: the npz policies are written anyway
        LOG.warning("no %s: %s", path.name, err)
        return
    provenance = make_provenance(config.to_dict(), bags, producer="hopper_learning.loop.optimize",
                                 result={k: v for k, v in summary.items() if k != "liftoffs_noisy"},
                                 loop=dict(policy.metadata))
    save_policy(path, policy, provenance)


def _fmt(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    return value
