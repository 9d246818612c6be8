"""Seeded rollouts of any policy in the in-process simulator: the measurements of the Results section.

A :class:`Scenario` says what one rollout faces: start state, action noise beta (the paper's
``Sigma_t = beta I``: u ~ N(g(x), beta I), "Comparison of policies on trained initial states"),
a floor lowered at ``t = 0.3 s`` ("Generalization", fig:result_noise d), a slope (e), and for the
marathon (table:res_marathon) a new random floor height and slope at every apex. :func:`rollout`
returns states, applied torques, the policy's terms, the terrain per step, PHVS
(``eq:policy_perf_metric``), hops and the failure.

Conventions, in one place:

- Randomness: every rollout draws from its own ``numpy.random.Generator`` (``rollout_rng(seed,
  *keys)`` builds it from a seed and integer keys), so a rollout is the same whichever process or
  machine runs it and in whatever order.
- Noise: the policy's mean g is perturbed by ``sqrt(beta) * N(0, I)``; the simulator then clamps to
  the robot's max torque, as ``policy_node``'s safety supervisor does on the robot.
- Failure ("the jump often fails when the robot knee or hip enters in collision with the
  ground"): the hip sphere touching the floor (``hip_ground_contact``), or the knee sphere resting
  on it for ``Scenario.knee_contact_steps`` consecutive steps (default 10 = 0.1 s:
  ``knee_ground_contact``). A shorter knee graze is not a fall: the crouched landing from x0^1
  brushes the knee on the floor for 1-2 steps and hops on. Touching means within 1 mm
  (``hopper_sim.simulator.GROUND_CONTACT_TOLERANCE_M``) of the collision radius. The PPO
  termination "hip below 0.1 m" is not a failure here (the crouched landing itself dips below
  0.1 m); ``Scenario.fall_height`` adds it. A rollout stops at its failure; PHVS is still
  normalised by the nominal number of steps, so the steps a fallen robot did not make count as 0.
- Random initial states (:func:`sample_initial_state`): h ~ U[0.2, 0.35] m, phi_h ~ U[0.6, 1.5],
  phi_k ~ U[1.0, 2.6] rad, all rates 0, c = 0 (the paper's x0^1 and x0^2 lie inside), drawn again
  until knee and foot are at least ``clearance`` (5 mm) above the floor plus their collision radius.

CLI (``ros2 run hopper_learning evaluate``)::

    evaluate POLICY [--x0 1|2|random] [--beta B] [--rollouts N] [--duration S] [--floor-drop M]
             [--slope-deg D] [--seed S] [--out rollouts.npz]

POLICY is a ``*.policy.safetensors`` file (any kind) or an iLQR ``.npz`` of
:class:`hopper_common.policy.tvlg.TvlgPolicy` (:mod:`hopper_learning.tvlg`).
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping, Protocol

import numpy as np
from numpy.typing import NDArray

from hopper_common.metrics import apex_indices, hop_count, is_apex, phvs, time_until_fall
from hopper_common.robot import RobotParameters, robot_parameters
from hopper_common.state import ACTION_DIM, CONTROL_PERIOD_S, STATE_DIM, initial_state
from hopper_learning.simulator import shared_simulator

FloatArray = NDArray[np.float64]

COLLAPSE_FAILURES = ("knee_ground_contact", "hip_ground_contact")
DEFAULT_CLEARANCE_M = 0.005
MAX_TERRAIN_DRAWS = 1000


class PolicyLike(Protocol):
    """What a rollout needs of a policy (every :class:`hopper_common.policy.base.Policy` is one)."""

    def output(self, x: Any) -> Any: ...  # an object with .u (2,), optionally .k, .K, .x_desired
    def reset(self) -> None: ...


# --------------------------------------------------------------------------------------------
# Policies
# --------------------------------------------------------------------------------------------


def load_any_policy(path: str | os.PathLike[str]) -> Any:
    """A ready-to-run numpy policy from a stack policy file or an iLQR ``.npz`` (:func:`hopper_learning.tvlg.save_npz`)."""
    p = Path(path)
    if p.suffix == ".npz":
        from hopper_learning.tvlg import load_npz

        # its mean held at the nominal limit it was optimised under (hopper_common.policy module doc)
        policy = load_npz(p, beyond_horizon="hold_last")
        policy.name = f"tvlg:{p.name}"
        return policy
    from hopper_common.policy.file import load_policy

    return load_policy(p)


_POLICY_CACHE: dict[tuple[str, float], Any] = {}


def cached_policy(path: str | os.PathLike[str]) -> Any:
    """:func:`load_any_policy` once per process and file version (workers run many rollouts)."""
    p = Path(path).resolve()
    key = (str(p), p.stat().st_mtime)
    if key not in _POLICY_CACHE:
        _POLICY_CACHE[key] = load_any_policy(p)
    return _POLICY_CACHE[key]


# --------------------------------------------------------------------------------------------
# Scenarios
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InitialStateRanges:
    """The distribution of random initial states (uniform and independent; rates 0, c = 0)."""

    h: tuple[float, float] = (0.2, 0.35)
    phi_h: tuple[float, float] = (0.6, 1.5)
    phi_k: tuple[float, float] = (1.0, 2.6)
    clearance: float = DEFAULT_CLEARANCE_M

    def __post_init__(self) -> None:
        for name in ("h", "phi_h", "phi_k"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"InitialStateRanges.{name} must be a finite (low, high) pair, got {(lo, hi)}")


@dataclass(frozen=True)
class TerrainResampling:
    """Marathon terrain: at every apex, floor height ~ U[-max_height, max_height] [m] and slope
    ~ U[-max_slope, max_slope] [rad], drawn again while the new floor would touch the robot."""

    max_height: float
    max_slope: float
    clearance: float = DEFAULT_CLEARANCE_M

    def __post_init__(self) -> None:
        if not (self.max_height >= 0 and 0 <= self.max_slope < math.radians(80)):
            raise ValueError(f"TerrainResampling needs max_height >= 0 and max_slope in [0, 80 deg), got {self}")


@dataclass(frozen=True)
class GroundRange:
    """Bounds of a changing floor in the robot's units: height up to ``max_height_fraction`` of the
    leg length (either way), slope up to ``max_slope_deg`` (the marathon's cells, table:res_marathon)."""

    max_height_fraction: float = 0.5
    max_slope_deg: float = 15.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_height_fraction) and 0.0 <= self.max_height_fraction <= 1.0):
            raise ValueError(f"terrain.max_height_fraction must be in [0, 1], got {self.max_height_fraction}")
        if not (math.isfinite(self.max_slope_deg) and 0.0 <= self.max_slope_deg < 80.0):
            raise ValueError(f"terrain.max_slope_deg must be in [0, 80), got {self.max_slope_deg}")

    def resampling(self, leg_length: float) -> TerrainResampling:
        return TerrainResampling(max_height=self.max_height_fraction * leg_length,
                                 max_slope=math.radians(self.max_slope_deg))


@dataclass(frozen=True)
class Scenario:
    """What one rollout faces. ``initial`` is 1, 2 (the paper's x0) or a 7-vector."""

    initial: int | tuple[float, ...] = 1
    duration_s: float = 1.0
    beta: float = 0.0
    floor_drop: float = 0.0  # m, the floor goes down by this at floor_drop_time_s
    floor_drop_time_s: float = 0.3
    slope: float = 0.0  # rad, from t = 0
    resampling: TerrainResampling | None = None
    stop_on_failure: bool = True
    fall_height: float | None = None  # m: also fail when the hip is this close to the floor
    knee_contact_steps: int = 10  # consecutive steps of knee-floor contact that make a fall
    record_terms: bool = False  # keep k, K, x_hat of every step

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ValueError(f"Scenario.duration_s must be positive, got {self.duration_s}")
        if not (isinstance(self.knee_contact_steps, (int, np.integer)) and self.knee_contact_steps >= 1):
            raise ValueError(f"Scenario.knee_contact_steps must be an int >= 1, got {self.knee_contact_steps!r}")
        if not (self.beta >= 0 and math.isfinite(self.beta)):
            raise ValueError(f"Scenario.beta (action-noise variance) must be >= 0, got {self.beta}")
        if not isinstance(self.initial, (int, np.integer)):
            x = np.asarray(self.initial, dtype=float)
            if x.shape != (STATE_DIM,) or not np.all(np.isfinite(x)):
                raise ValueError(f"Scenario.initial must be 1, 2 or a finite {STATE_DIM}-vector, got {self.initial}")
            object.__setattr__(self, "initial", tuple(float(v) for v in x))
        else:
            initial_state(int(self.initial))  # validates 1 / 2

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / CONTROL_PERIOD_S))

    @property
    def draws_nothing(self) -> bool:
        """No action noise and no terrain draws: every rollout of it is the same, whatever its rng
        (:func:`rollout` draws only those two)."""
        return self.beta == 0.0 and self.resampling is None

    @property
    def drop_step(self) -> int | None:
        return int(round(self.floor_drop_time_s / CONTROL_PERIOD_S)) if self.floor_drop else None

    def initial_state(self) -> FloatArray:
        if isinstance(self.initial, (int, np.integer)):
            return initial_state(int(self.initial))
        return np.asarray(self.initial, dtype=float)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "Scenario":
        v = dict(values)
        if isinstance(v.get("initial"), list):
            v["initial"] = tuple(v["initial"])
        if isinstance(v.get("resampling"), Mapping):
            v["resampling"] = TerrainResampling(**v["resampling"])
        return cls(**v)


def rollout_rng(seed: int, *keys: int) -> np.random.Generator:
    """The generator of one rollout, a function of (seed, keys) only."""
    return np.random.default_rng([int(seed), *(int(k) for k in keys)])


def _clear_of(state: FloatArray, terrain: Any, robot: RobotParameters, clearance: float, geometry: Any) -> bool:
    from hopper_sim.geometry import leg_points

    pts = leg_points(state, robot)
    dist = terrain.signed_distance(pts[:, 0], pts[:, 1])
    radii = np.array([geometry.hip_radius, geometry.knee_radius, geometry.foot_radius])
    return bool(np.all(dist > radii + clearance))


def sample_initial_state(
    rng: np.random.Generator,
    ranges: InitialStateRanges = InitialStateRanges(),
    robot: RobotParameters | str = "sim",
    terrain: Any = None,
    max_draws: int = 10000,
) -> FloatArray:
    """A random start (see the module doc) clear of ``terrain`` (default: flat floor at 0)."""
    from hopper_sim.geometry import Terrain
    from hopper_sim.model import CollisionGeometry

    robot = robot_parameters(robot) if isinstance(robot, str) else robot
    terrain = terrain if terrain is not None else Terrain()
    geometry = CollisionGeometry()
    for _ in range(max_draws):
        x = np.zeros(STATE_DIM)
        x[0] = rng.uniform(*ranges.h)
        x[2] = rng.uniform(*ranges.phi_h)
        x[4] = rng.uniform(*ranges.phi_k)
        if _clear_of(x, terrain, robot, ranges.clearance, geometry):
            return x
    raise RuntimeError(f"no initial state in {ranges} clears the floor {terrain} in {max_draws} draws")


def resample_terrain(
    rng: np.random.Generator, state: FloatArray, spec: TerrainResampling, robot: RobotParameters, geometry: Any
) -> tuple[Any, int]:
    """A new floor clear of the robot in ``state`` and the number of draws it took (None if none)."""
    from hopper_sim.geometry import Terrain

    for draw in range(1, MAX_TERRAIN_DRAWS + 1):
        terrain = Terrain(rng.uniform(-spec.max_height, spec.max_height), rng.uniform(-spec.max_slope, spec.max_slope))
        if _clear_of(state, terrain, robot, spec.clearance, geometry):
            return terrain, draw
    return None, MAX_TERRAIN_DRAWS


# --------------------------------------------------------------------------------------------
# Rollouts
# --------------------------------------------------------------------------------------------


@dataclass
class RolloutResult:
    """One rollout. ``states`` (n+1, 7) from x_0; ``actions`` (n, 2) applied (noisy, clamped)."""

    states: FloatArray
    actions: FloatArray
    means: FloatArray  # (n, 2) the policy's g(x_t), before noise
    terrain: FloatArray  # (n+1, 2) floor height and slope seen by each state
    failure: str | None
    failure_step: int | None  # index of the first failed state
    nominal_steps: int
    terms: dict[str, FloatArray] = field(default_factory=dict)  # k (n,2), K (n,2,7), x_hat (n,7)
    terrain_changes: int = 0

    @property
    def phvs(self) -> float:
        return float(phvs(self.states, horizon=self.nominal_steps))

    @property
    def time_until_fall(self) -> float:
        return time_until_fall(self.failure_step, self.nominal_steps * CONTROL_PERIOD_S)

    @property
    def hops(self) -> int:
        return hop_count(self.states)

    @property
    def apexes(self) -> NDArray[np.int64]:
        return apex_indices(self.states)

    def summary(self) -> dict[str, Any]:
        return {"phvs": self.phvs, "failure": self.failure or "", "time_until_fall": self.time_until_fall,
                "hops": self.hops, "steps": len(self.actions), "terrain_changes": self.terrain_changes}


def simulator_for(robot: str | RobotParameters = "sim") -> Any:
    """This process's simulator for ``robot``, a set's name or parameters (reset makes reuse exact)."""
    # Failures are judged here (see the module doc), not by the simulator's latch.
    return shared_simulator(robot=robot, fall_height=-math.inf)


class FailureJudge:
    """The failure rule of the module doc, fed one state at a time."""

    def __init__(self, scenario: Scenario, robot: RobotParameters, geometry: Any) -> None:
        from hopper_sim.simulator import GROUND_CONTACT_TOLERANCE_M

        self.scenario, self.robot = scenario, robot
        self.knee_reach = geometry.knee_radius + GROUND_CONTACT_TOLERANCE_M
        self.hip_reach = geometry.hip_radius + GROUND_CONTACT_TOLERANCE_M
        self.knee_streak = 0

    def __call__(self, x: FloatArray, terrain: Any) -> str | None:
        n_x, n_z = terrain.normal
        h, phi_h = float(x[0]), float(x[2])
        knee_x = self.robot.thigh_length * math.sin(phi_h)
        knee_z = h - self.robot.thigh_length * math.cos(phi_h) - terrain.floor_height
        if (h - terrain.floor_height) * n_z < self.hip_reach:
            return "hip_ground_contact"
        self.knee_streak = self.knee_streak + 1 if knee_x * n_x + knee_z * n_z < self.knee_reach else 0
        if self.knee_streak >= self.scenario.knee_contact_steps:
            return "knee_ground_contact"
        if self.scenario.fall_height is not None and h - terrain.floor_height < self.scenario.fall_height:
            return "fall"
        return None


def rollout(
    policy: PolicyLike,
    scenario: Scenario,
    rng: np.random.Generator,
    sim: Any = None,
) -> RolloutResult:
    """Run ``policy`` through ``scenario``; noise and terrain draws come from ``rng`` only."""
    from hopper_sim.model import CollisionGeometry

    if sim is None:
        sim = simulator_for("sim")
    robot = sim.robot
    geometry = getattr(getattr(sim, "config", None), "geometry", None) or CollisionGeometry()
    n = scenario.steps
    std = math.sqrt(scenario.beta)
    states = np.empty((n + 1, STATE_DIM))
    actions = np.empty((n, ACTION_DIM))
    means = np.empty((n, ACTION_DIM))
    terrain_log = np.empty((n + 1, 2))
    record = scenario.record_terms
    ks, Ks, xs = ((np.empty((n, ACTION_DIM)), np.empty((n, ACTION_DIM, STATE_DIM)), np.empty((n, STATE_DIM)))
                  if record else (None, None, None))

    terrain = sim.set_terrain(0.0, scenario.slope)
    states[0] = sim.reset(scenario.initial_state())
    terrain_log[0] = (terrain.floor_height, terrain.slope)
    if hasattr(policy, "reset"):
        policy.reset()
    judge = FailureJudge(scenario, robot, geometry)
    failure, failure_step, changes = judge(states[0], terrain), None, 0
    t = 0
    if failure is not None:
        failure_step = 0
    else:
        while t < n:
            x = states[t]
            terms = policy.output(x)
            g = np.asarray(terms.u, dtype=float)
            means[t] = g
            if record:
                ks[t], Ks[t], xs[t] = terms.k, terms.K, terms.x_desired
            u = g + std * rng.standard_normal(ACTION_DIM) if std > 0.0 else g
            if not np.all(np.isfinite(u)):
                raise FloatingPointError(f"policy {getattr(policy, 'name', policy)!r} gave a non-finite action {u} at step {t}")
            states[t + 1] = sim.step(u)
            actions[t] = sim.applied_torque
            t += 1
            if scenario.drop_step is not None and t == scenario.drop_step:
                terrain = sim.set_terrain(terrain.floor_height - scenario.floor_drop, terrain.slope)
            if scenario.resampling is not None and t >= 1 and is_apex(states[t - 1], states[t]):
                new, _ = resample_terrain(rng, states[t], scenario.resampling, robot, geometry)
                if new is not None:
                    terrain = sim.set_terrain(new.floor_height, new.slope)
                    changes += 1
            terrain_log[t] = (terrain.floor_height, terrain.slope)
            failure = failure or judge(states[t], terrain)
            if failure is not None and failure_step is None:
                failure_step = t
                if scenario.stop_on_failure:
                    break
    terms_out = {"k": ks[:t], "K": Ks[:t], "x_hat": xs[:t]} if record else {}
    return RolloutResult(states[: t + 1].copy(), actions[:t].copy(), means[:t].copy(), terrain_log[: t + 1].copy(),
                         failure, failure_step, n, terms_out, changes)


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """One rollout described by plain data (what the process pool and Ray ship to workers).

    ``task = {"policy": path, "scenario": Scenario.to_dict(), "seed": int, "keys": [int, ...],
    "random_initial": bool, "robot": "sim" | "real"}`` (robot: the parameter set simulated, default
    sim); with ``random_initial`` the start state is drawn from
    ``rollout_rng(seed, *keys[:1], 0)`` (so every policy and noise level of one index shares it).
    Returns the rollout's summary plus the task's ``tag``.
    """
    scenario = Scenario.from_dict(task["scenario"])
    seed, keys = int(task["seed"]), [int(k) for k in task.get("keys", [])]
    if task.get("random_initial"):
        from hopper_sim.geometry import Terrain

        x0 = sample_initial_state(rollout_rng(seed, *keys[:1], 0), terrain=Terrain(0.0, scenario.slope))
        scenario = replace(scenario, initial=tuple(x0))
    policy = cached_policy(task["policy"])
    result = rollout(policy, scenario, rollout_rng(seed, *keys, 1), simulator_for(str(task.get("robot", "sim"))))
    return {**result.summary(), "tag": task.get("tag", {})}


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
