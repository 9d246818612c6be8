"""table:res_real_policy_phvs: the nets trained in simulation on the (emulated) real robot.

Paper, "Transfer to real hardware": each policy runs five times for 2 s on flat ground, on slopes of
-12.5, 12.5 and 25 degrees and on a moving slope (one side driven up and down at a constant frequency,
slope -5..15 degrees); PHVS (``eq:policy_perf_metric``) mean and standard deviation over the five
runs; "the three policies never failed".

Here the robot is ``driver_node`` with its CAN-level emulated robot (``emulate:=true``, the ``real``
parameter set) and the policy is ``policy_node`` (``robot:=real``): every state and torque crosses
the emulated bus as CAN frames (encoder counts, ADC bits, OptoForce counts, Q24 currents), the
driver's filters and the command matching, and each run is recorded as a bag by ``recorder_node``
(path ``can``). The same cells also run in this process on the ``real`` physics without the bus
(``hopper_sim`` with ``robot=real`` at 100 Hz, path ``physics``), so the difference between the two
rows of a cell is what the bus and the driver cost by themselves. Path ``link`` (not in the default
``paths``) is the can path without DDS: driver_node's own stepped emulated robot in this process, the
policy answering each state at once; seeded alike, it gives the can path's runs in a tenth of the
time, for sweeps over seeds and unknowns.

Per run: a fresh graph (recorder, policy_node, then driver_node holding its first state until both
and this process's probe subscribed), the floor set by driver parameters, ``duration_s`` of robot
time from x0^1, the emulator seeded with ``seed + run`` (its sensor noise). The moving floor
(:mod:`hopper_sim.moving_floor`) starts run r at phase 2 pi r / runs, on both paths. The PHVS and
the failure are judged from what the robot reports (the bag's states and its ``/hopper/terrain``),
as on hardware, by the failure rule of :mod:`hopper_learning.evaluation` (hip sphere on the floor,
or the knee resting on it for 0.1 s); a run stops counting at its failure and its PHVS is
normalised by the nominal steps (a fall scores 0 for the rest). The same numbers from the emulated
robot's true states (``/hopper/emulator/true_state``, recorded beside) are the ``*_true`` columns:
where they differ, the driver's state estimate (not the robot) made the difference. The verdict is
the true states' (``phvs_true_*``, ``falls_true``): on slopes the driver's stance estimate overstates
h-dot because the foot slides, so the measured-state columns flatter the robot there. On the
``physics`` path the states are the true ones, and both sets of columns agree.

The robot's unknowns are an axis (:class:`Truth`): each cell runs at every ``damping`` (the joint
damping, hip = knee, N m s/rad; None: the ``real`` set's own value) x ``torque_scale`` (the motors'
true torque constant over the driver's k_t) given, as the emulated robot's hidden truths
(driver_node ``emulator_joint_damping``, ``emulator_torque_scale``) and as the in-process physics'
parameters. The policies are never told them. ``latency_ms`` (one value per invocation) sets the
emulated robot's latency on the can path (driver_node ``emulator_latency_ms``); the physics path has
none, and its rows say 0. ``oracle_phvs`` is the reference for judging (:mod:`.oracle`: iLQR teachers
optimised in this process on each true damping, one per ``oracle_seeds``, the best that does not fall),
at torque scale 1 only; without ``oracle_seeds`` it stays empty.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from hopper_common.metrics import hop_count, mean_std, phvs
from hopper_common.robot import robot_parameters
from hopper_common.state import CONTROL_PERIOD_S, STATE_DIM, initial_state
from hopper_learning.experiments.common import LABELS, Context, ExperimentOutput, Timer, markdown_table, write_csv
from hopper_learning.experiments.real_transfer_plots import plot, plot_damping
from hopper_learning.graph_run import GraphRun, StateProbe, ros_session, run_on_graph, true_states

ROBOT = "real"
PATHS = ("can", "physics", "link")
# Ground name -> fixed slope [deg]; None: the moving slope.
GROUNDS: dict[str, float | None] = {"flat": 0.0, "slope_-12.5": -12.5, "slope_12.5": 12.5, "slope_25": 25.0, "moving": None}
# table:res_real_policy_phvs of the paper: ground -> (mean, std) PHVS over 5 runs of 2 s on the robot.
PAPER: dict[str, dict[str, tuple[float, float]]] = {
    "torque_net": {"slope_25": (0.076, 0.017), "slope_12.5": (0.128, 0.011), "flat": (0.141, 0.007),
                   "slope_-12.5": (0.098, 0.008), "moving": (0.097, 0.008)},
    "feedback_net": {"slope_25": (0.128, 0.008), "slope_12.5": (0.162, 0.004), "flat": (0.182, 0.008),
                     "slope_-12.5": (0.125, 0.018), "moving": (0.121, 0.020)},
    "ppo": {"slope_25": (0.155, 0.004), "slope_12.5": (0.217, 0.009), "flat": (0.213, 0.008),
            "slope_-12.5": (0.133, 0.011), "moving": (0.167, 0.025)},
}


@dataclass(frozen=True)
class Truth:
    """The emulated robot's hidden truths in a cell: joint damping (None: the set's own), torque scale and
    latency (can path only; None: driver_node's default)."""

    damping: float | None = None
    torque_scale: float = 1.0
    latency_ms: int | None = None

    def __post_init__(self) -> None:
        if self.damping is not None and not (math.isfinite(self.damping) and self.damping >= 0.0):
            raise ValueError(f"real_transfer.damping: {self.damping!r} is not a damping >= 0 [N m s/rad]")
        if not (math.isfinite(self.torque_scale) and 0.5 <= self.torque_scale <= 2.0):
            raise ValueError(f"real_transfer.torque_scale: {self.torque_scale!r} is outside [0.5, 2]")
        if self.latency_ms is not None and (isinstance(self.latency_ms, bool) or not isinstance(self.latency_ms, int)
                                            or not 0 <= self.latency_ms <= 9):
            raise ValueError(f"real_transfer.latency_ms: {self.latency_ms!r} is not a whole number of ms in [0, 9]")

    @property
    def can_latency_ms(self) -> int:
        """The emulated robot's latency [ms] in this cell (driver_node's default where not given)."""
        from hopper_driver.driver_settings import DriverNodeSettings

        return DriverNodeSettings().emulator_latency_ms if self.latency_ms is None else self.latency_ms

    @property
    def joint_damping(self) -> tuple[float, float]:
        """(hip, knee) [N m s/rad] the robot has in this cell."""
        own = robot_parameters(ROBOT).joint_damping
        return own if self.damping is None else (self.damping, self.damping)

    def robot(self) -> Any:
        """The ``real`` parameter set with this cell's damping (the physics path's robot)."""
        return replace(robot_parameters(ROBOT), joint_damping=self.joint_damping)

    def driver_settings(self) -> dict[str, Any]:
        """driver_node parameters of this cell; none for a default (the driver's own defaults are the set's)."""
        out: dict[str, Any] = {} if self.damping is None else {"emulator_joint_damping": (self.damping, self.damping)}
        if self.latency_ms is not None:
            out["emulator_latency_ms"] = self.latency_ms
        if self.torque_scale != 1.0:
            out["emulator_torque_scale"] = self.torque_scale
        return out

    def driver_parameters(self) -> list[str]:
        """driver_node's ``-p`` arguments (:meth:`driver_settings`)."""
        return ros_arguments(self.driver_settings())

    def columns(self, path: str = "can") -> dict[str, Any]:
        """The cell's truths as CSV columns; ``latency_ms`` is the can path's (the physics path has none: 0)."""
        hip, knee = self.joint_damping
        return {"damping": hip if hip == knee else f"{hip!r}/{knee!r}", "torque_scale": self.torque_scale,
                "latency_ms": self.can_latency_ms if path == "can" else 0}


def truths(dampings: Sequence[Any] | None, scales: Sequence[Any] | None, latency_ms: Any = None) -> list[Truth]:
    """Every damping x torque scale cell (each at the one ``latency_ms``); an empty or missing axis is the
    default's single value."""
    def numbers(values: Sequence[Any] | None, name: str, default: Any) -> list[Any]:
        values = list(values) if values is not None else []
        try:
            return [None if v is None else float(v) for v in values] or [default]
        except (TypeError, ValueError):
            raise ValueError(f"real_transfer.{name}: {values!r} must be a list of numbers") from None

    return [Truth(d, float(s), latency_ms) for d in numbers(dampings, "damping", None)
            for s in numbers(scales, "torque_scale", 1.0)]


@dataclass(frozen=True)
class Ground:
    """One ground of the table: a fixed slope (floor through the rail at height 0) or the moving floor."""

    name: str
    slope_deg: float | None
    moving_floor_hz: float

    def moving_floor(self, run: int, runs: int) -> Any:
        from hopper_sim.moving_floor import MovingFloor

        if self.slope_deg is not None:
            return None
        return MovingFloor(self.moving_floor_hz, phase=2.0 * math.pi * run / max(runs, 1))

    def driver_settings(self, run: int, runs: int) -> dict[str, Any]:
        """driver_node parameters of this ground in run ``run``."""
        floor = self.moving_floor(run, runs)
        if floor is None:
            return {"emulator_slope": math.radians(self.slope_deg or 0.0)}
        return {"emulator_moving_floor_hz": floor.frequency_hz, "emulator_moving_floor_slopes": floor.slope_range,
                "emulator_moving_floor_pivot_x": floor.pivot_x, "emulator_floor_height": floor.pivot_height,
                "emulator_moving_floor_phase": floor.phase}

    def driver_parameters(self, run: int, runs: int) -> list[str]:
        """driver_node's ``-p`` arguments for this ground in run ``run`` (:meth:`driver_settings`)."""
        return ros_arguments(self.driver_settings(run, runs))


def ros_arguments(settings: Mapping[str, Any]) -> list[str]:
    """``-p name:=value`` arguments for node parameters, floats written exactly (repr)."""
    return [a for name, value in settings.items() for a in ("-p", f"{name}:={_ros_value(value)}")]


def grounds(names: Sequence[str], moving_floor_hz: float) -> list[Ground]:
    unknown = [n for n in names if n not in GROUNDS]
    if unknown:
        raise ValueError(f"real_transfer.grounds: unknown {unknown}; choose from {list(GROUNDS)}")
    return [Ground(n, GROUNDS[n], float(moving_floor_hz)) for n in names]


def judge(states: np.ndarray, terrain: np.ndarray, duration_s: float) -> dict[str, Any]:
    """PHVS, hops and failure of one run from its states (T+1, 7) and the terrain at each (T+1, 2)."""
    from hopper_learning.evaluation import FailureJudge, Scenario
    from hopper_sim.geometry import Terrain
    from hopper_sim.model import CollisionGeometry

    scenario = Scenario(duration_s=duration_s)
    rule = FailureJudge(scenario, robot_parameters(ROBOT), CollisionGeometry())
    failure, end = None, len(states) - 1
    for t in range(len(states)):
        failure = rule(states[t], Terrain(float(terrain[t, 0]), float(terrain[t, 1])))
        if failure is not None:
            end = t
            break
    kept = states[: end + 1]
    finite = bool(np.all(np.isfinite(states)))
    return {"phvs": float(phvs(kept, horizon=max(scenario.steps, end))) if end >= 1 else 0.0,
            "hops": hop_count(kept), "failure": failure or "", "failure_time_s": end * CONTROL_PERIOD_S if failure else "",
            "steps": len(states) - 1, "finite": finite}


TRUE_KEYS = ("phvs", "hops", "failure")


# --------------------------------------------------------------------------------------------
# The two paths
# --------------------------------------------------------------------------------------------


def physics_run(policy_file: Path, ground: Ground, run: int, runs: int, duration_s: float,
                truth: Truth = Truth()) -> dict[str, Any]:
    """One run in this process: the ``real`` physics (with ``truth``'s damping and torque scale) at 100 Hz,
    no bus, no driver."""
    from hopper_learning.evaluation import cached_policy
    from hopper_learning.simulator import shared_simulator
    from hopper_sim.moving_floor import drive

    sim = shared_simulator(robot=truth.robot(), fall_height=-math.inf, torque_scale=truth.torque_scale)
    policy = cached_policy(str(policy_file))
    floor = ground.moving_floor(run, runs)
    n = int(round(duration_s / CONTROL_PERIOD_S))
    states, terrain = np.empty((n + 1, STATE_DIM)), np.empty((n + 1, 2))
    current = drive(sim, floor, 0.0) if floor is not None else sim.set_terrain(0.0, math.radians(ground.slope_deg or 0.0))
    states[0], terrain[0] = sim.reset(initial_state(1)), (current.floor_height, current.slope)
    if hasattr(policy, "reset"):
        policy.reset()
    for t in range(n):
        if floor is not None:
            current = drive(sim, floor, t * CONTROL_PERIOD_S)
        states[t + 1] = sim.step(np.asarray(policy.output(states[t]).u, dtype=float))
        terrain[t + 1] = (current.floor_height, current.slope)
    return judge(states, terrain, duration_s)


def driver_config(overrides: Mapping[str, Any]) -> Any:
    """The robot driver's config with ``real_transfer.driver``'s fields (a wrong one is a ValueError naming it)."""
    from hopper_driver.driver_config import DriverConfig

    try:
        return replace(DriverConfig(robot=ROBOT), **dict(overrides))
    except TypeError:
        known = sorted(f for f in DriverConfig.__dataclass_fields__)
        raise ValueError(f"real_transfer.driver: unknown field(s) {sorted(set(overrides) - set(known))}; known: {known}") from None


def _driver_arguments(overrides: Mapping[str, Any]) -> list[str]:
    config = driver_config(overrides)  # checked before any process starts
    return ros_arguments({name: getattr(config, name) for name in overrides})


def _ros_value(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return "[" + ",".join(repr(float(v)) for v in value) + "]"
    return repr(value) if isinstance(value, float) else str(value).lower() if isinstance(value, bool) else str(value)


def link_run(policy_file: Path, ground: Ground, run: int, runs: int, duration_s: float, seed: int,
             truth: Truth = Truth(), driver: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """One run in this process on driver_node's own stepped emulated robot (its ``EmulatedLink``: the
    board, the CAN frames, the driver's core and filters, the same hidden truths and latency), the
    policy answering each published state at once: the can path without DDS and processes. Seeded as
    the can path is (emulator seed ``seed + run``), it gives the can path's runs."""
    from dataclasses import replace as with_fields

    from hopper_driver.driver_settings import DriverNodeSettings
    from hopper_emulator.emulated_link import EmulatedLink
    from hopper_learning.evaluation import cached_policy

    # The can path's driver_node parameters, as the same settings object the node builds from them.
    settings = with_fields(DriverNodeSettings(), emulate=True, stamp_source="steps", emulator_seed=seed + run,
                           **ground.driver_settings(run, runs), **truth.driver_settings())
    link = EmulatedLink(settings, driver_config(driver or {}), None)
    policy = cached_policy(str(policy_file))
    if hasattr(policy, "reset"):
        policy.reset()
    n = int(round(duration_s / CONTROL_PERIOD_S))
    measured, truth_states, terrain = (np.empty((n + 1, STATE_DIM)), np.empty((n + 1, STATE_DIM)), np.empty((n + 1, 2)))
    try:
        failure = link.start()
        if failure is not None:
            raise RuntimeError(f"emulated robot: {failure}")
        for t in range(n + 1):
            reading = link.period(CONTROL_PERIOD_S)  # the first: the held robot at x0^1, as driver_node's first state
            if reading is None:
                raise RuntimeError(f"emulated robot: no reading at step {t} ({link.core.reason})")
            measured[t], truth_states[t] = reading.x, link.emulator.state
            terrain[t] = (link.emulator.terrain.floor_height, link.emulator.terrain.slope)
            if t < n:
                u = np.asarray(policy.output(reading.x).u, dtype=float)
                link.release_initial_hold()
                link.link.command(float(u[0]), float(u[1]))
    finally:
        link.close()
    result = judge(measured, terrain, duration_s)
    result.update({f"{k}_true": v for k, v in judge(truth_states, terrain, duration_s).items() if k in TRUE_KEYS})
    return result


def can_run(node: Any, probe: StateProbe, role: str, policy_file: Path, ground: Ground, run: int, runs: int,
            p: Mapping[str, Any], seed: int, folder: Path, truth: Truth = Truth()) -> dict[str, Any]:
    """One run over ROS: recorder + policy_node + driver_node on the emulated robot, judged from its bag."""
    from hopper_common.policy.file import read_policy_file
    from hopper_controller.episode import episode_from_bag

    duration_s = float(p["duration_s"])
    steps = int(round(duration_s / CONTROL_PERIOD_S))
    bag = run_on_graph(node, probe, GraphRun(
        policy_file=policy_file, policy_kind=read_policy_file(policy_file).kind, steps=steps, folder=folder,
        robot=ROBOT, emulator_seed=seed + run,
        driver_parameters=[*ground.driver_parameters(run, runs), *truth.driver_parameters(), *_driver_arguments(p.get("driver") or {})],
        start_timeout_s=float(p.get("start_timeout_s", 90.0))))
    episode = episode_from_bag(bag, duration_s=duration_s)
    result = judge(episode.states, episode.terrain, duration_s)
    truth = true_states(bag, episode.stamps_ns)
    result.update({f"{k}_true": v for k, v in judge(truth, episode.terrain, duration_s).items() if k in TRUE_KEYS})
    result["bag"] = str(bag)
    result["warnings"] = "; ".join(episode.warnings)
    return result


# --------------------------------------------------------------------------------------------
# The experiment
# --------------------------------------------------------------------------------------------


def _policies(ctx: Context, wanted: Sequence[str]) -> tuple[dict[str, Path], list[str]]:
    """The policy files of the wanted roles; the feedback net defaults to the bundled one (policy_node's)."""
    found = {r: Path(ctx.policies[r]) for r in wanted if r in ctx.policies}
    if "feedback_net" in wanted and "feedback_net" not in found:
        from hopper_controller.policy_source import default_policy_path

        found["feedback_net"] = default_policy_path()
    return found, [r for r in wanted if r not in found]


def real_transfer(ctx: Context, work: Path) -> ExperimentOutput:
    p = ctx.section("real_transfer")
    runs, duration_s = int(p["runs"]), float(p["duration_s"])
    cells = grounds(p["grounds"], float(p.get("moving_floor_hz", 0.5)))
    paths = [str(x) for x in p.get("paths", PATHS)]
    if any(x not in PATHS for x in paths):
        raise ValueError(f"real_transfer.paths: {paths}; choose from {list(PATHS)}")
    policies, missing = _policies(ctx, p.get("policies", ["torque_net", "feedback_net", "ppo"]))
    axis = truths(p.get("damping"), p.get("torque_scale"), p.get("latency_ms"))
    driver_config(p.get("driver") or {})  # a wrong driver field is named before anything runs
    rows: list[dict[str, Any]] = []
    work = Path(work)
    with Timer() as timer:
        if "physics" in paths:
            for truth in axis:
                for role, path in policies.items():
                    for ground in cells:
                        for r in range(runs):
                            result = physics_run(path, ground, r, runs, duration_s, truth)
                            rows.append({"policy": role, "ground": ground.name, "path": "physics", **truth.columns("physics"),
                                         "run": r, **result, **{f"{k}_true": result[k] for k in TRUE_KEYS}})
        if "link" in paths:
            for truth in axis:
                for role, path in policies.items():
                    for ground in cells:
                        for r in range(runs):
                            result = link_run(path, ground, r, runs, duration_s, ctx.seed, truth, p.get("driver") or {})
                            rows.append({"policy": role, "ground": ground.name, "path": "link", **truth.columns("can"),
                                         "run": r, **result})
        if "can" in paths:
            rows += _can_rows(ctx, policies, cells, runs, p, work, axis)
    raw = write_csv(rows, ctx.out_dir / "real_transfer_runs.csv")
    oracle, oracle_csv = _oracle(ctx, axis, [int(s) for s in p.get("oracle_seeds") or ()], work, p.get("oracle_optimize"))
    agg = aggregate(rows, oracle)
    table = write_csv(agg, ctx.out_dir / "real_transfer.csv")
    first = axis[0].columns()
    png = plot([a for a in agg if (a["damping"], a["torque_scale"]) == (first["damping"], first["torque_scale"])],
               ctx.out_dir / "real_transfer.png", runs, duration_s)
    pngs = [png, plot_damping(agg, ctx.out_dir / "real_transfer_damping.png", runs, duration_s)]
    header = ["policy", "damping", "torque scale", "ground", "path", "PHVS mean ± std", "falls", "hops",
              "true state: PHVS, falls", "paper (robot)"]
    md = markdown_table(header, [[LABELS.get(a["policy"], a["policy"]), f"{a['damping']}", f"{a['torque_scale']:g}",
                                  a["ground"], a["path"],
                                  f"{a['phvs_mean']:.3f} ± {a['phvs_std']:.3f}", f"{a['falls']}/{a['runs']}",
                                  f"{a['hops_mean']:.1f}", f"{a['phvs_true_mean']:.3f} ± {a['phvs_true_std']:.3f}, "
                                  f"{a['falls_true']}/{a['runs']}",
                                  "" if math.isnan(a["paper_phvs_mean"]) else f"{a['paper_phvs_mean']:.3f} ± {a['paper_phvs_std']:.3f}"]
                                 for a in agg])
    recipe_changes = f" with {p['oracle_optimize']}" if p.get("oracle_optimize") else ""
    notes = [f"{runs} runs x {duration_s:g} s per cell from x0^1; moving floor {cells[0].moving_floor_hz:g} Hz drive, "
             "slope -5..15 deg, hinged 0.3 m behind the rail (frequency and hinge: this stack's choice, the paper gives "
             "neither); path can = policy_node + driver_node + CAN-level emulator (bags in "
             f"{work / 'bags'}), physics = the same real-set physics in-process without the bus",
             "judged by the emulator's true states (phvs_true_*, falls_true): on slopes the driver's stance estimate "
             "overstates h-dot because the foot slides; the policies are never told the damping or torque scale",
             ("oracle_phvs: the best of iLQR teachers optimised in-process on each true damping (seeds "
              f"{list(p.get('oracle_seeds'))}, the real recipe{recipe_changes}, x0^1, 1 s without noise; torque scale 1 only), "
              f"every teacher in {oracle_csv}" if oracle_csv else "oracle_phvs: not computed (empty; --oracle-seeds)")]
    notes += [f"no policy file for {role}: not measured (give --policy {role}=FILE)" for role in missing]
    # One robot: the keys the report's verdict reads (policy/ground/path); an axis adds its cell to each key.
    cell = (lambda a: "") if len(axis) == 1 else (lambda a: f"/damping={a['damping']},torque_scale={a['torque_scale']:g}")
    findings = {f"{a['policy']}/{a['ground']}/{a['path']}{cell(a)}": {
        k: a[k] for k in ("phvs_mean", "phvs_std", "runs", "falls", "phvs_true_mean", "falls_true")} for a in agg}
    findings["policies"] = {k: str(v) for k, v in policies.items()}
    return ExperimentOutput("real_transfer", "table:res_real_policy_phvs: transfer to the (emulated) real robot",
                            [table, raw, *([oracle_csv] if oracle_csv else [])], pngs, md, findings, notes, dict(p),
                            timer.elapsed, len(rows))


def _oracle(ctx: Context, axis: Sequence[Truth], seeds: Sequence[int], work: Path,
            overrides: Mapping[str, Any] | None = None) -> tuple[dict[float, float], Path | None]:
    """``oracle_phvs`` per true damping of the axis' torque-scale-1 cells (none without seeds), and the CSV of
    every teacher behind it."""
    from hopper_learning.experiments import oracle

    dampings = sorted({t.joint_damping[0] for t in axis if t.torque_scale == 1.0 and len(set(t.joint_damping)) == 1})
    if not seeds or not dampings:
        return {}, None
    results = ctx.run(oracle.TASK, oracle.oracle_tasks(dampings, seeds, work / "oracle", overrides), "oracle teachers")
    return oracle.best_by_damping(results), write_csv(results, ctx.out_dir / "real_transfer_oracle.csv")


def _can_rows(ctx: Context, policies: Mapping[str, Path], cells: Sequence[Ground], runs: int,
              p: Mapping[str, Any], work: Path, axis: Sequence[Truth] = (Truth(),)) -> list[dict[str, Any]]:
    import rclpy

    node, probe, owns = ros_session("real_transfer_probe")
    rows = []
    try:
        for truth, role, ground, r in ((t, o, g, r) for t in axis for o in policies for g in cells for r in range(runs)):
            # The default robot keeps the folders it always had; an axis cell names its truths.
            tag = "" if len(axis) == 1 else f"_d{truth.joint_damping[0]:g}_s{truth.torque_scale:g}"
            folder = work / "bags" / f"{role}{tag}_{ground.name}_run{r}"
            t0 = time.monotonic()
            result = can_run(node, probe, role, policies[role], ground, r, runs, p, ctx.seed, folder, truth)
            rows.append({"policy": role, "ground": ground.name, "path": "can", **truth.columns("can"), "run": r, **result,
                         "wall_s": time.monotonic() - t0})
            if ctx.progress:
                print(f"real_transfer: {role}{tag} {ground.name} run {r}: PHVS {result['phvs']:.3f} (true "
                      f"{result['phvs_true']:.3f}{' ' + result['failure_true'] if result['failure_true'] else ''})"
                      f" ({time.monotonic() - t0:.1f} s)", flush=True)
        node.destroy_node()
    finally:
        if owns:
            rclpy.try_shutdown()
    return rows


def aggregate(rows: Sequence[Mapping[str, Any]], oracle: Mapping[float, float] | None = None) -> list[dict[str, Any]]:
    """One row per policy x ground x path x damping x torque scale: PHVS mean and std over the runs, falls,
    the paper's numbers; ``oracle_phvs`` from ``oracle`` (true damping -> PHVS) on the flat cells at torque
    scale 1 (the oracle's teachers hop on flat ground), else empty."""
    oracle = oracle or {}
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["policy"], row["ground"], row["path"], row["damping"], row["torque_scale"],
                           row.get("latency_ms", "")), []).append(row)
    out = []
    for (role, ground, path, damping, torque_scale, latency_ms), members in groups.items():
        m, s = mean_std([float(r["phvs"]) for r in members])
        paper = PAPER.get(role, {}).get(ground, (math.nan, math.nan))
        m_true, s_true = mean_std([float(r["phvs_true"]) for r in members])
        out.append({"policy": role, "ground": ground, "path": path, "phvs_mean": m, "phvs_std": s, "runs": len(members),
                    "falls": sum(1 for r in members if r["failure"]),
                    "hops_mean": float(np.mean([r["hops"] for r in members])),
                    "phvs_true_mean": m_true, "phvs_true_std": s_true,
                    "falls_true": sum(1 for r in members if r["failure_true"]),
                    "paper_phvs_mean": paper[0], "paper_phvs_std": paper[1],
                    "damping": damping, "torque_scale": torque_scale, "latency_ms": latency_ms,
                    "oracle_phvs": oracle.get(damping, math.nan) if ground == "flat" and torque_scale == 1.0 else math.nan})
    order = {g: i for i, g in enumerate(GROUNDS)}
    return sorted(out, key=lambda a: (a["policy"], a["damping"] if isinstance(a["damping"], float) else math.inf,
                                      a["torque_scale"], order[a["ground"]], a["path"]))
