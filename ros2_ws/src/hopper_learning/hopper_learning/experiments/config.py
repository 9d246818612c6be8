"""The counts of the Results-section experiments: ``config/experiments.yaml`` as dataclasses.

The defaults are the paper's counts (the file's ``full`` section holds exactly them). ``quick`` is a
CI-sized preset that exercises every code path (its numbers mean nothing); the file's ``quick``
section holds only what differs from ``full``. Both, and the ``--set SECTION.KEY=VALUE`` overrides of
``experiment`` and ``report``, are read by :func:`hopper_learning.config.from_mapping` (unknown keys
refused, every value of its field's type).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from hopper_learning.config import from_mapping, merge, package_config_path, read_yaml_mapping, reject_unknown_keys

BETAS = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35)


@dataclass(frozen=True)
class NoiseCounts:
    """fig:result_noise a (x0^1) and b (x0^2): PHVS against action noise from the trained starts."""

    betas: tuple[float, ...] = BETAS
    """Action noise levels: Sigma = beta I."""
    rollouts: int = 10
    """Noisy rollouts per policy, start and level."""
    duration_s: float = 1.0
    """Length of each rollout [s]."""


@dataclass(frozen=True)
class RandomStartsCounts:
    """fig:result_noise c: PHVS from random initial states."""

    betas: tuple[float, ...] = BETAS
    """Action noise levels: Sigma = beta I."""
    starts: int = 100
    """Random initial states per level."""
    duration_s: float = 1.0
    """Length of each rollout [s]."""


@dataclass(frozen=True)
class FloorDropCounts:
    """fig:result_noise d: the floor lowered at 0.3 s by a fraction of the leg length."""

    fractions: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)
    """Drop heights as fractions of the leg length."""
    starts: int = 100
    """Random initial states per drop height."""
    beta: float = 0.0
    """Action noise: Sigma = beta I."""
    duration_s: float = 1.0
    """Length of each rollout [s]."""


@dataclass(frozen=True)
class SlopeCounts:
    """fig:result_noise e: PHVS on sloped ground."""

    degrees: tuple[int, ...] = (-60, -45, -30, -15, 0, 15, 30, 45, 60)
    """Ground slopes [deg]."""
    starts: int = 100
    """Random initial states per slope."""
    beta: float = 0.0
    """Action noise: Sigma = beta I."""
    duration_s: float = 1.0
    """Length of each rollout [s]."""


@dataclass(frozen=True)
class MarathonCounts:
    """table:res_marathon: long runs on ground that changes at every apex."""

    height_fractions: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0)
    """Largest floor height change, as fractions of the leg length."""
    slopes_deg: tuple[int, ...] = (15, 30, 45, 60)
    """Largest slopes [deg]."""
    runs: int = 50
    """Runs per policy and ground."""
    duration_s: float = 10.0
    """Length of each run [s]."""
    policies: tuple[str, ...] = ("feedback_net", "ppo")
    """Roles measured."""


@dataclass(frozen=True)
class NominalTrajCounts:
    """fig:result_nominal_traj: the feedback net's nominal trajectory after a floor drop."""

    drop_fraction: float = 1.0
    """Floor drop as a fraction of the leg length."""
    duration_s: float = 1.0
    """Length of the rollout [s]."""


@dataclass(frozen=True)
class DynamicsSamplesCounts:
    """fig:result_dyn_learning: the iLQR's result against the rollouts per iteration (paper: 500 runs per count)."""

    samples: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
    """Rollouts per iteration for the dynamics fit."""
    seeds: int = 20
    """Optimisations per sample count; at least 20 to see the trend (paper: 500)."""
    no_ridge_samples: tuple[int, ...] = (5, 10)
    """Sample counts of the ablation without the ridge prior, same seeds."""
    iterations: int = 30
    """iLQR iterations per optimisation."""
    steps: int = 50
    """Trajectory steps per rollout."""
    ground_truth_seeds: int = 20
    """Optimisations on the simulator's own dynamics (the reference)."""
    prior_buffer_iterations: int | None = 4
    """The GMM prior pools the last this many iterations' rollouts (k x samples; 20 at the pipeline's 5);
    None: the optimiser's 20 rollouts at every count, so 1 per iteration pools 20 iterations."""


@dataclass(frozen=True)
class SampleEfficiencyCounts:
    """PPO against the iLQR in episodes; also builds the policies when no pipeline run is given."""

    ilqr_iterations: int = 50
    """iLQR iterations per teacher."""
    ilqr_samples: int = 5
    """Rollouts per iLQR iteration."""
    distill_gammas: tuple[float, ...] = (0.0, 0.30, 0.01)
    """Start, stop (inclusive) and step of the teachers' noise Sigma = gamma I."""
    distill_rollouts: int = 5
    """Rollouts per teacher and noise level."""
    train_batches: int = 20000
    """Training batches per network."""
    ppo_timesteps: int = 700000
    """PPO environment steps (converged after about 260k on 3 seeds, docs/learning.md; the rest is plateau)."""
    ppo_overrides: dict[str, Any] = field(default_factory=dict)
    """Keys of config/ppo.yaml to change."""
    ppo_seeds: int = 3
    """PPO runs; convergence is reported over them (median, range, ratio to the iLQR)."""
    ppo_extra_runs: tuple[str, ...] = ()
    """With --ppo-run: the other seeds' finished run folders (their progress.csv)."""
    target_fraction: float = 0.9
    """Fraction of the final score that counts as converged."""


@dataclass(frozen=True)
class SeedSweepCounts:
    """The whole pipeline per seed (``experiment seed_sweep --seeds 0-9``); --work holds the runs."""

    seeds: str = "0-9"
    """Seeds, as a range or comma-separated list."""
    duration_s: float = 10.0
    """Length of the nets' long runs from x0^1 and x0^2, without noise [s]."""
    fast: bool = False
    """True: the pipeline's --fast preset."""
    pipeline_config: str | None = None
    """A pipeline config file; None: the package's pipeline.yaml."""
    pipeline_overrides: dict[str, Any] = field(default_factory=dict)
    """Keys merged over the pipeline config."""


@dataclass(frozen=True)
class RealTransferCounts:
    """table:res_real_policy_phvs: driver_node with the CAN-level emulator (real set), and the real physics in-process."""

    grounds: tuple[str, ...] = ("flat", "slope_-12.5", "slope_12.5", "slope_25", "moving")
    """Grounds: flat, slope_<deg> or moving."""
    runs: int = 5
    """Runs per policy, ground and path."""
    duration_s: float = 2.0
    """Length of each run [s]."""
    policies: tuple[str, ...] = ("torque_net", "feedback_net", "ppo")
    """Roles measured, those given; the feedback net defaults to the bundled one."""
    paths: tuple[str, ...] = ("can", "physics")
    """can: over ROS and CAN frames, recorded as bags; physics: in-process, no bus; link: driver_node's
    stepped emulated robot in this process, no DDS (the can path's runs, faster)."""
    moving_floor_hz: float = 0.5
    """The moving slope's drive frequency [Hz] (paper: "a constant frequency", not given)."""
    start_timeout_s: float = 90.0
    """Per run: time for the nodes to start and subscribe [s]."""
    damping: tuple[float, ...] | None = None
    """The emulated robot's true joint damping (hip = knee) [N m s/rad], one cell per value; None: the real set's
    own. The policies are never told it."""
    torque_scale: tuple[float, ...] | None = None
    """The motors' true torque constant / the driver's kt, one cell per value; None: 1.0."""
    driver: dict[str, Any] = field(default_factory=dict)
    """driver_node parameters of the robot's driver (DriverConfig fields, e.g. ``{joint_limit_action: clamp}``)
    on the can and link paths; empty: its defaults."""
    latency_ms: int | None = None
    """The emulated robot's latency on the can path (driver_node ``emulator_latency_ms``: how old each
    state is when published, on top of the bus's 1 ms) [ms]; None: the driver's default. The physics
    path has none."""
    oracle_seeds: tuple[int, ...] = ()
    """Seeds of the oracle (``oracle_phvs``: iLQR teachers optimised in-process on each true damping, the
    best that does not fall; :mod:`hopper_learning.experiments.oracle`), at torque scale 1 only; empty:
    not computed."""
    oracle_optimize: dict[str, Any] = field(default_factory=dict)
    """Keys of the oracle's optimisation config to change (``optimize.yaml``'s sections, merged over the
    `real` recipe, as the pipeline's ``optimize``); empty: the `real` recipe as the pipeline runs it."""


@dataclass(frozen=True)
class ExperimentCounts:
    """Every experiment's counts, and the seed they all start from."""

    seed: int = 0
    """Seed of every experiment (each derives its own draws from it)."""
    noise: NoiseCounts = field(default_factory=NoiseCounts)
    """fig:result_noise a-b."""
    random_starts: RandomStartsCounts = field(default_factory=RandomStartsCounts)
    """fig:result_noise c."""
    floor_drop: FloorDropCounts = field(default_factory=FloorDropCounts)
    """fig:result_noise d."""
    slope: SlopeCounts = field(default_factory=SlopeCounts)
    """fig:result_noise e."""
    marathon: MarathonCounts = field(default_factory=MarathonCounts)
    """table:res_marathon."""
    nominal_traj: NominalTrajCounts = field(default_factory=NominalTrajCounts)
    """fig:result_nominal_traj."""
    dynamics_samples: DynamicsSamplesCounts = field(default_factory=DynamicsSamplesCounts)
    """fig:result_dyn_learning."""
    sample_efficiency: SampleEfficiencyCounts = field(default_factory=SampleEfficiencyCounts)
    """PPO against the iLQR."""
    seed_sweep: SeedSweepCounts = field(default_factory=SeedSweepCounts)
    """The pipeline over seeds."""
    real_transfer: RealTransferCounts = field(default_factory=RealTransferCounts)
    """table:res_real_policy_phvs."""

    def to_dict(self) -> dict[str, Any]:
        """Plain values (lists, not tuples), as the experiments read them and the report records them."""
        return _plain(dataclasses.asdict(self))


FILE_KEYS = ("seed", "full", "quick")


def config_file() -> Path:
    return package_config_path("experiments.yaml")


def dotted_overrides(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``{"noise.rollouts": 3, "seed": 1}`` as the nested mapping ``{"noise": {"rollouts": 3}, "seed": 1}``."""
    sections = {f.name for f in dataclasses.fields(ExperimentCounts)} - {"seed"}
    nested: dict[str, Any] = {}
    for key, value in overrides.items():
        section, _, name = key.partition(".")
        if section == "seed" and not name:
            nested["seed"] = value
            continue
        if section not in sections or not name or "." in name:
            raise ValueError(f"override {key!r}: expected SECTION.KEY with SECTION in {sorted(sections | {'seed'})}")
        nested.setdefault(section, {})[name] = value
    return nested


def load_experiment_counts(quick: bool, overrides: Mapping[str, Any] | None = None,
                           path: str | Path | None = None) -> ExperimentCounts:
    """The ``full`` counts of ``config/experiments.yaml`` (or ``path``), ``quick``'s merged over them when
    asked, then the dotted ``overrides`` (``SECTION.KEY`` or ``seed``); ValueError naming the file or
    the override on any problem."""
    p = Path(path) if path else config_file()
    data = read_yaml_mapping(p, "experiments config")
    reject_unknown_keys(data, FILE_KEYS, str(p))
    values = {"seed": data.get("seed", 0), **(data.get("full") or {})}
    if quick:
        quick_values = data.get("quick") or {}
        if not isinstance(quick_values, Mapping):
            raise ValueError(f"{p}: section 'quick' must be a mapping")
        values = merge(values, quick_values)
    counts = from_mapping(ExperimentCounts, values, str(p))
    if not overrides:
        return counts
    return from_mapping(ExperimentCounts, merge(values, dotted_overrides(overrides)), f"{p} with --set")


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value
