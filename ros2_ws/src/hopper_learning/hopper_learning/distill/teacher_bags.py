"""Training data of the networks (paper Section IV, "Training procedure"), recorded as rollout bags.

From each optimised iLQR policy (one per initial state x0^1, x0^2) sample ``rollouts_per_level``
1 s rollouts at every covariance ``Sigma_t = gamma I`` of ``eq:ilqr_policy``, gamma in
[``gamma_start``, ``gamma_stop``] in steps of ``gamma_step`` (paper: [0, 0.30] by 0.01, five each:
31 x 5 x 2 = 310 rollouts). Every rollout is one rosbag2 bag (``hopper_common.bag.rollout.write_rollout_bag``)
holding the visited states x_t, the applied (noisy, clamped) torques, and for every visited state
the policy's terms k_t, K_t, x_hat_t and its noise-free command g_t = k_t + K_t (x_t - x_hat_t).
The distillation data set is then read back from those bags (``distill_data.dataset_from_bags``
semantics; :func:`dataset_from_bag_dir` reads them in parallel) and stored as ``dataset.npz``.

Changing ground (``terrain``, ours, not the paper's; off by default): ``rollouts_per_level`` more
rollouts per level on a floor re-drawn at every apex, height ~ U[-max, max] (a fraction of the leg
length) and slope ~ U[-max slope, max slope], as in the marathon (``evaluation.TerrainResampling``).
The paper's data come from flat ground only, so a net trained on them has never seen a touch-down
at another height; its base height h (a world-frame rail reading) is then off every training state.
The teacher runs on that ground as it would on the robot, and labels its own states.

Randomised dynamics (``domain``, ours; off by default, :mod:`hopper_learning.distill.domain`): every
rollout is recorded on a robot whose joint damping and torque scale are drawn from the ranges, from
``default_rng([*noise keys, DOMAIN_STREAM])``; the draw is written into the bag's metadata (``robot_draw``).

Optimised steps only (``optimised_steps_only``, ours; off by default): a teacher whose adaptive horizon
ended short of ``steps`` (its policy's ``horizon`` metadata) is rolled out only over the steps it was
optimised for. Past them its policy is still the initial PD hold about x0, which on the `real` robot
sits the leg down; without the option those steps are training data like the optimised ones.

Determinism: rollout (policy i, level j, repetition r) draws its noise from
``default_rng([seed, i, j, r])`` only, so the bags are the same whichever worker process records
them and in whatever order; a rollout on changing ground draws its noise from
``default_rng([seed, i, j, r, GROUND_STREAM])`` and its floors from ``[..., GROUND_STREAM, 1]``.
Bags are named ``x0{i}_gamma{gamma:.2f}_r{r}`` (changing ground: ``..._ground``) under ``out/bags``.

CLI (``ros2 run hopper_learning distill_rollouts``)::

    distill_rollouts --policy 1 RUN_X01/policy.npz --policy 2 RUN_X02/policy.npz --out DATA_DIR
                     [--gamma-step 0.01] [--rollouts-per-level 5] [--workers 2] [--seed 0]
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from hopper_common.robot import robot_parameters
from hopper_common.state import CONTROL_PERIOD_S, initial_state
from hopper_learning.config import from_mapping
from hopper_learning.distill.data import DistillDataError, DistillDataset, dataset_from_rollouts
from hopper_learning.distill.domain import DynamicsRange, RobotDraw
from hopper_learning.evaluation import GroundRange
from hopper_learning.loop.sample_sources import read_rollout, run_policy
from hopper_learning.npz import read_plain_npz
from hopper_learning.simulator import shared_simulator
from hopper_learning.tvlg import load_npz
from hopper_learning.workers import map_ordered

FloatArray = NDArray[np.float64]

GROUND_STREAM = 0x6E0D  # generator key of the rollouts on changing ground
DATASET_FILE = "dataset.npz"
DATASET_FORMAT_VERSION = 1
# Knee or hip on the floor: the leg collapsed (the simulator's "fall" line is crossed by the
# crouched landing posture itself, see hopper_learning.evaluation).
COLLAPSE_FAILURES = ("knee_ground_contact", "hip_ground_contact")


@dataclass(frozen=True)
class ChangingGround(GroundRange):
    """Extra training rollouts on a floor re-drawn at every apex (see the module doc)."""

    rollouts_per_level: int = 2

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.rollouts_per_level, int) or isinstance(self.rollouts_per_level, bool) \
                or self.rollouts_per_level < 1:
            raise ValueError(f"terrain.rollouts_per_level must be a positive integer, got {self.rollouts_per_level!r}")


@dataclass(frozen=True)
class DistillRolloutConfig:
    """How the training rollouts are sampled; the defaults are the paper's."""

    gamma_start: float = 0.0
    gamma_stop: float = 0.30
    gamma_step: float = 0.01
    rollouts_per_level: int = 5
    steps: int = 100  # 1 s at 100 Hz
    seed: int = 0
    workers: int = 2  # processes recording bags (and reading them back); 1: in this process
    substep_s: float = 0.0005  # simulator settings: those the policies were optimised with
    solver_iterations: int = 50
    robot: str = "sim"  # hopper_common.robot parameter set
    terrain: ChangingGround | None = None  # None: flat ground only, the paper's data
    domain: DynamicsRange | None = None  # None: every rollout on the nominal robot, the paper's data
    optimised_steps_only: bool = False  # True: each teacher's rollouts end where its optimised horizon does

    def __post_init__(self) -> None:
        if not (math.isfinite(self.gamma_start) and self.gamma_start >= 0.0):
            raise ValueError(f"gamma_start must be >= 0, got {self.gamma_start}")
        if not (math.isfinite(self.gamma_stop) and self.gamma_stop >= self.gamma_start):
            raise ValueError(f"gamma_stop must be >= gamma_start ({self.gamma_start}), got {self.gamma_stop}")
        if not (math.isfinite(self.gamma_step) and self.gamma_step > 0.0):
            raise ValueError(f"gamma_step must be positive, got {self.gamma_step}")
        robot_parameters(self.robot)  # an unknown name is a ValueError naming the known sets
        for name in ("rollouts_per_level", "steps", "workers", "solver_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")

    def gammas(self) -> FloatArray:
        """The covariance levels gamma: start, start + step, ... up to stop (inclusive, to 1e-9)."""
        n = int(math.floor((self.gamma_stop - self.gamma_start) / self.gamma_step + 1e-9)) + 1
        return np.round(self.gamma_start + self.gamma_step * np.arange(n), 10)

    @property
    def num_rollouts_per_policy(self) -> int:
        extra = self.terrain.rollouts_per_level if self.terrain is not None else 0
        return len(self.gammas()) * (self.rollouts_per_level + extra)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], where: str = "distill") -> "DistillRolloutConfig":
        return from_mapping(cls, values, where)


@dataclass(frozen=True)
class RolloutTask:
    """One training rollout; plain data so a worker process can run it."""

    policy_path: str
    x0_index: int  # 1 or 2: the policy's (and the rollout's) initial state
    level: int  # index into the gamma levels
    gamma: float
    repetition: int
    seed: int
    steps: int
    bag_path: str
    substep_s: float
    solver_iterations: int
    robot: str = "sim"
    ground: tuple[float, float] | None = None  # changing ground: max floor height [m], max slope [rad]
    joint_damping: tuple[float, float] | None = None  # randomised dynamics: this rollout's robot; None: nominal
    torque_scale: float = 1.0

    @property
    def randomised(self) -> bool:
        return self.joint_damping is not None or self.torque_scale != 1.0

    @property
    def rng_keys(self) -> list[int]:
        keys = [self.seed, self.x0_index, self.level, self.repetition]
        return keys if self.ground is None else [*keys, GROUND_STREAM]


@dataclass(frozen=True)
class RolloutRecord:
    """What a finished task reports back (the data itself lives in the bag)."""

    bag_path: str
    x0_index: int
    gamma: float
    repetition: int
    steps: int
    failure: str
    wall_s: float


def bag_name(x0_index: int, gamma: float, repetition: int, ground: bool = False) -> str:
    return f"x0{x0_index}_gamma{gamma:.2f}_r{repetition}" + ("_ground" if ground else "")


def plan_rollouts(policies: Mapping[int, str | os.PathLike[str]], bags_dir: str | os.PathLike[str],
                  config: DistillRolloutConfig) -> list[RolloutTask]:
    """All rollouts of the data set, one task each, in (policy, level, repetition) order."""
    if not policies:
        raise ValueError("no iLQR policies given (need one per initial state, e.g. {1: x01.npz, 2: x02.npz})")
    runs: list[tuple[int, tuple[float, float] | None]] = [(rep, None) for rep in range(config.rollouts_per_level)]
    if config.terrain is not None:
        spec = config.terrain.resampling(robot_parameters(config.robot).leg_length)
        ground = (spec.max_height, spec.max_slope)
        runs += [(rep, ground) for rep in range(config.terrain.rollouts_per_level)]
    tasks = []
    nominal = robot_parameters(config.robot)
    for x0_index, path in sorted(policies.items()):
        initial_state(int(x0_index))  # validates 1 / 2
        if not Path(path).is_file():
            raise FileNotFoundError(f"{path}: no such iLQR policy file (for x0^{x0_index})")
        steps = config.steps
        if config.optimised_steps_only:
            steps = min(steps, int(_tvlg_policy(str(path)).metadata.get("horizon", steps)))
        for level, gamma in enumerate(config.gammas()):
            for rep, on in runs:
                task = RolloutTask(
                    policy_path=str(path), x0_index=int(x0_index), level=level, gamma=float(gamma),
                    repetition=rep, seed=config.seed, steps=steps,
                    bag_path=str(Path(bags_dir) / bag_name(int(x0_index), float(gamma), rep, on is not None)),
                    substep_s=config.substep_s, solver_iterations=config.solver_iterations, robot=config.robot,
                    ground=on,
                )
                if config.domain is not None:
                    draw = config.domain.draw(task.rng_keys, nominal)
                    task = replace(task, joint_damping=draw.joint_damping, torque_scale=draw.torque_scale)
                tasks.append(task)
    return tasks


# --------------------------------------------------------------------------------------------
# One rollout (runs in a worker process or in this one)
# --------------------------------------------------------------------------------------------

_POLICIES: dict[tuple[str, float], Any] = {}


def _tvlg_policy(path: str) -> Any:
    key = (path, Path(path).stat().st_mtime)
    if key not in _POLICIES:
        _POLICIES[key] = load_npz(path)
    return _POLICIES[key]


def _file_sha256(path: str | os.PathLike[str]) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def record_rollout(task: RolloutTask) -> RolloutRecord:
    """Run one noisy rollout of the iLQR policy and write it as a bag (see the module doc)."""
    started = time.perf_counter()
    base = _tvlg_policy(task.policy_path)
    if task.steps > base.horizon:
        raise ValueError(f"{task.policy_path}: horizon {base.horizon} is shorter than the {task.steps} steps asked for")
    policy = base.with_sigma(task.gamma)  # Sigma_t = gamma I (eq:ilqr_policy)
    if not task.randomised:
        sim = shared_simulator(robot=task.robot, substep_s=task.substep_s, solver_iterations=task.solver_iterations)
        return _record(task, policy, sim, started)
    # A drawn robot is met once: a simulator of its own (a shared one per draw would pile up).
    nominal = robot_parameters(task.robot)
    draw = RobotDraw(task.joint_damping or nominal.joint_damping, task.torque_scale)
    with draw.simulator(nominal, substep_s=task.substep_s, solver_iterations=task.solver_iterations) as sim:
        return _record(task, policy, sim, started)


def _record(task: RolloutTask, policy: Any, sim: Any, started: float) -> RolloutRecord:
    from hopper_common.bag import rollout as bag

    sim.set_terrain(0.0, 0.0)  # this worker's previous rollout may have left another floor
    rng = np.random.default_rng(task.rng_keys)
    floors: list[list[float]] = []
    after_step = None
    if task.ground is not None:
        after_step = _ground_changes(sim, task.ground, np.random.default_rng([*task.rng_keys, 1]), floors)
    # The teacher's mean within the nominal limit (Section II-C), as it ran in the optimisation.
    rollout = run_policy(sim, policy, initial_state(task.x0_index), task.steps, rng if task.gamma > 0 else None,
                         sim.robot.nominal_torque_limit, after_step)
    steps = task.steps
    terms = {"k": policy.k[:steps], "K": policy.K[:steps], "x_desired": policy.x_hat[:steps], "u_mean": rollout.means}
    stamps = np.arange(steps + 1, dtype=np.int64) * int(round(CONTROL_PERIOD_S * 1e9))
    metadata = {
        "producer": "hopper_learning.distill_rollouts", "x0": task.x0_index, "gamma": task.gamma,
        "repetition": task.repetition, "seed": task.seed, "rng_keys": task.rng_keys,
        "failure": rollout.failure or "", "policy": task.policy_path,
        "policy_sha256": _file_sha256(task.policy_path),
    }
    if task.ground is not None:  # [step, floor height m, slope rad] from which each floor held
        metadata["floors"] = floors
    if task.randomised:
        metadata["robot_draw"] = {"joint_damping": list(sim.robot.joint_damping), "torque_scale": task.torque_scale}
    bag.write_rollout_bag(task.bag_path, rollout.states, rollout.actions, stamps, policy_terms=terms,
                          policy_name=f"tvlg:x0{task.x0_index}", metadata=metadata)
    return RolloutRecord(task.bag_path, task.x0_index, task.gamma, task.repetition, steps,
                         rollout.failure or "", time.perf_counter() - started)


def _ground_changes(sim: Any, ground: tuple[float, float], rng: np.random.Generator,
                    floors: list[list[float]]) -> Any:
    """``run_policy``'s ``after_step``: a new floor at every apex, logged into ``floors``."""
    from hopper_common.metrics import is_apex
    from hopper_learning.evaluation import TerrainResampling, resample_terrain

    spec = TerrainResampling(max_height=ground[0], max_slope=ground[1])
    geometry = sim.config.geometry

    def change(step: int, previous: FloatArray, current: FloatArray) -> None:
        if is_apex(previous, current):
            terrain, _ = resample_terrain(rng, current, spec, sim.robot, geometry)
            if terrain is not None:
                sim.set_terrain(terrain.floor_height, terrain.slope)
                floors.append([step, terrain.floor_height, terrain.slope])

    return change


# --------------------------------------------------------------------------------------------
# Many rollouts
# --------------------------------------------------------------------------------------------


_PRELOAD = ("numpy", "hopper_common.bag.rollout", "hopper_learning.loop.sample_sources")


def record_distill_rollouts(
    policies: Mapping[int, str | os.PathLike[str]],
    out_dir: str | os.PathLike[str],
    config: DistillRolloutConfig = DistillRolloutConfig(),
    *,
    progress: bool = True,
    executor: Executor | None = None,
) -> list[RolloutRecord]:
    """Record every training rollout as a bag under ``out_dir/bags``; existing bags are an error.

    Runs in ``executor`` when given, else in ``config.workers`` processes (1: this process)."""
    bags_dir = Path(out_dir) / "bags"
    tasks = plan_rollouts(policies, bags_dir, config)
    existing = [t.bag_path for t in tasks if Path(t.bag_path).exists()]
    if existing:
        raise FileExistsError(f"{existing[0]}: bag exists already ({len(existing)} of {len(tasks)}); "
                              "record into an empty folder")
    bags_dir.mkdir(parents=True, exist_ok=True)
    return map_ordered(record_rollout, tasks, executor=executor, workers=config.workers, preload=_PRELOAD,
                       progress=progress, desc="distill rollouts")


def bag_paths(bags_dir: str | os.PathLike[str]) -> list[Path]:
    """The rollout bags (folders with metadata.yaml) directly under ``bags_dir``, in name order."""
    root = Path(bags_dir)
    if not root.is_dir():
        raise DistillDataError(f"{root}: no such bag folder")
    return sorted(p for p in root.iterdir() if (p / "metadata.yaml").is_file())


def dataset_from_bag_dir(bags_dir: str | os.PathLike[str], workers: int = 1, progress: bool = False,
                         executor: Executor | None = None) -> DistillDataset:
    """The distillation data set of every bag under ``bags_dir`` (what ``dataset_from_bags`` gives,
    with the bags decoded in ``workers`` processes)."""
    paths = bag_paths(bags_dir)
    if not paths:
        raise DistillDataError(f"{bags_dir}: holds no rollout bags")
    rollouts = map_ordered(read_rollout, [str(p) for p in paths], executor=executor, workers=workers,
                           preload=_PRELOAD, progress=progress, desc="read bags")
    return dataset_from_rollouts(rollouts, [str(p) for p in paths])


# --------------------------------------------------------------------------------------------
# The data set on disk (plain arrays, never pickled)
# --------------------------------------------------------------------------------------------


def save_dataset(data: DistillDataset, path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, format_version=np.array(DATASET_FORMAT_VERSION), states=data.states, g=data.g, k=data.k,
             K=data.K, x_hat=data.x_hat, rollout=data.rollout, sources=np.array(data.sources, dtype=np.str_),
             warnings=np.array(data.warnings, dtype=np.str_), noise_levels=data.noise_level_of_sources())
    os.replace(tmp, path)
    return path


def load_dataset(path: str | os.PathLike[str]) -> DistillDataset:
    """Read :func:`save_dataset`'s file; errors name the file and the problem."""
    arrays = read_plain_npz(path, "data set", DistillDataError, DATASET_FORMAT_VERSION)
    missing = {"states", "g", "k", "K", "x_hat", "rollout", "sources"} - set(arrays)
    if missing:
        raise DistillDataError(f"{path}: lacks array(s) {sorted(missing)}")
    try:
        return DistillDataset(
            states=arrays["states"], g=arrays["g"], k=arrays["k"], K=arrays["K"], x_hat=arrays["x_hat"],
            rollout=arrays["rollout"].astype(np.int64), sources=tuple(str(s) for s in arrays["sources"]),
            warnings=tuple(str(s) for s in arrays.get("warnings", np.array([], dtype=np.str_))),
            # Data sets written before the levels were kept have none: all unknown.
            noise_levels=tuple(float(v) for v in arrays.get("noise_levels", np.array([]))),
        )
    except DistillDataError as err:
        raise DistillDataError(f"{path}: {err}") from None


def summarize(records: Sequence[RolloutRecord], data: DistillDataset) -> dict[str, Any]:
    """Counts the pipeline reports: rollouts per policy, samples, collapsed rollouts per gamma."""
    collapsed: dict[str, int] = {}
    for r in records:
        if r.failure in COLLAPSE_FAILURES:
            key = f"x0{r.x0_index}_gamma{r.gamma:.2f}"
            collapsed[key] = collapsed.get(key, 0) + 1
    return {
        "rollouts": len(records),
        "rollouts_per_policy": {f"x0{i}": sum(r.x0_index == i for r in records) for i in sorted({r.x0_index for r in records})},
        "samples": len(data),
        "collapsed_rollouts": sum(collapsed.values()),
        "collapsed_by_level": collapsed,
        "warnings": len(data.warnings),
    }
