"""Keep the ensemble member that hops best: closed-loop validation in the simulator.

Distillation's regression loss does not measure what decides a hop (the strength and timing of
a 20-40 ms push-off), so nets with nearly equal held-out losses behave very differently in closed
loop (``ensemble.py``). Each candidate runs from the training start states (x0^1, x0^2: the states
the iLQR policies were optimised from) for ``duration_s`` under action noise Sigma = beta I, and on
changing ground (``terrain``: from x0^1, a new floor height and slope at every apex, as in the
marathon of table:res_marathon, with bounds of its own); the candidate with the highest mean PHVS
(``eq:policy_perf_metric``) over all of them is kept.

The terrain cells are there because nets with equal scores on flat ground differ in whether they
keep hopping on another floor: of the members of seeds 4-7 on the seed-0 data, the best on flat
ground (seed 6) hopped 6 times in 5 s on slopes of up to 15 deg, the one kept with the terrain
cells (seed 7) 15 times, both at 0.197 mean PHVS in the eight noise cells of fig:result_noise a-b.

The validation rollouts are longer than the 1 s evaluation of ``fig:result_noise`` (so a net must
keep hopping, not only push off once). With ``start_window_s`` the x0 x beta cells also score their
first seconds on their own, the window the iLQR policies were optimised over and the evaluation
measures: a net that settles into a steady gait but wastes the start from x0 (where the teacher's
time-varying push-off from x0^2 makes its highest hops) scores below one that reproduces it. The
window is a prefix of the same rollouts, so it costs nothing. The rollouts draw their noise and floors from a stream of their own
(:data:`VALIDATION_STREAM`), never the evaluation's or the report's: those rollouts stay unseen.
All candidates see the same draws (common random numbers), so the comparison is between nets, not
between noise samples.

With ``joint_damping`` (ours, for a robot whose damping is unknown) every cell runs again on the robot
with each listed damping (hip = knee), and a candidate's score is its worst robot's mean PHVS: the member
kept is the one that hops on all of them, not the one that hops highest on the nominal robot. Nets of one
recipe differ there as much as in their hops (of five seeds of teachers at 0.012 N m s/rad, two nets hop
across 0.005-0.03 and three sit down or fall at one end), and so can the members of one ensemble.
"""

from __future__ import annotations

import math
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from hopper_common.robot import robot_parameters
from hopper_common.state import initial_state
from hopper_learning.evaluation import GroundRange

# First key of every validation rollout's generator: evaluation rollouts key on (x0, beta, rollout)
# without it, so the two never share a noise stream.
VALIDATION_STREAM = 0x5E1EC7


@dataclass(frozen=True)
class SelectionConfig:
    """Validation rollouts per candidate: every x0 x beta, ``rollouts`` each (one for beta = 0), and
    ``rollouts`` from x0^1 on every terrain cell."""

    x0: tuple[int, ...] = (1, 2)
    betas: tuple[float, ...] = (0.0, 0.1)
    rollouts: int = 2
    duration_s: float = 3.0
    terrain: tuple[GroundRange, ...] = (GroundRange(0.25, 15.0), GroundRange(0.0, 30.0))
    # the x0 x beta cells also count the PHVS of their first seconds as cells of their own; None: not
    start_window_s: float | None = None
    # every cell also on the robot with each of these joint dampings [N m s/rad] (hip = knee), the score
    # the worst robot's; None: the nominal robot only
    joint_damping: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not self.x0 or any(i not in (1, 2) for i in self.x0):
            raise ValueError(f"selection.x0 must list initial states 1 and/or 2, got {list(self.x0)}")
        if not self.betas or any(not (math.isfinite(b) and b >= 0.0) for b in self.betas):
            raise ValueError(f"selection.betas must be non-negative numbers, got {list(self.betas)}")
        if self.rollouts < 1 or not self.duration_s > 0.0:
            raise ValueError(f"selection needs rollouts >= 1 and duration_s > 0, got {self.rollouts}, {self.duration_s}")
        if self.start_window_s is not None and not (0.0 < self.start_window_s <= self.duration_s):
            raise ValueError(f"selection.start_window_s must be in (0, duration_s = {self.duration_s}] or null, "
                             f"got {self.start_window_s}")
        if self.joint_damping is not None and (not self.joint_damping or any(
                not (math.isfinite(d) and 0.0 <= d <= 1.0) for d in self.joint_damping)):
            raise ValueError(f"selection.joint_damping must list dampings in [0, 1] N m s/rad or be null, "
                             f"got {self.joint_damping}")

    def robots(self, robot: str) -> list[tuple[str, Any]]:
        """(cell suffix, robot parameters) of every robot the candidates run on."""
        nominal = robot_parameters(robot)
        if self.joint_damping is None:
            return [("", nominal)]
        return [(f" on damping {d:g}", replace(nominal, joint_damping=(float(d), float(d)))) for d in self.joint_damping]


def validate(policies: Sequence[Any], config: SelectionConfig, seed: int, robot: str = "sim",
             executor: Executor | None = None) -> list[dict[str, Any]]:
    """Per candidate: ``score`` (mean PHVS over its validation rollouts), hops, falls, per-cell PHVS.

    With ``executor`` the candidates are validated in its processes, one task each (the same
    rollouts: their draws depend on the seed and the cell only)."""
    if executor is not None and len(policies) > 1:
        from hopper_learning.workers import map_ordered

        return map_ordered(_validate_one, [(p, config, seed, robot) for p in policies], executor=executor)
    from hopper_common.metrics import phvs as phvs_of
    from hopper_common.state import CONTROL_PERIOD_S
    from hopper_learning.evaluation import Scenario, rollout, rollout_rng, simulator_for

    robots = config.robots(robot)
    # the nominal robot's simulator by its name, as before (the process's shared one); a listed damping's its own
    sims = [simulator_for(robot)] if config.joint_damping is None else [simulator_for(params) for _, params in robots]
    leg = robot_parameters(robot).leg_length
    # (cell name, scenario, rollouts, generator keys) for every validation cell.
    cells_to_run = []
    for x0 in config.x0:
        for b, beta in enumerate(config.betas):
            scenario = Scenario(initial=tuple(initial_state(x0)), duration_s=config.duration_s, beta=beta)
            cells_to_run.append((f"x0^{x0} beta {beta:g}", scenario, config.rollouts if beta > 0.0 else 1, (x0, b), True))
    for j, cell in enumerate(config.terrain):
        ground = cell.resampling(leg)
        scenario = Scenario(initial=tuple(initial_state(1)), duration_s=config.duration_s, resampling=ground)
        name = f"terrain height {cell.max_height_fraction:g} slope {cell.max_slope_deg:g} deg"
        cells_to_run.append((name, scenario, config.rollouts, (0, j), False))  # x0 keys are 1 and 2
    window = None if config.start_window_s is None else max(1, round(config.start_window_s / CONTROL_PERIOD_S))
    reports = []
    for policy in policies:
        cells: dict[str, float] = {}
        hops, falls, by_robot = [], 0, []
        for (suffix, _), sim in zip(robots, sims):
            phvs = []
            for name, scenario, rollouts, keys, scored_at_start in cells_to_run:
                values, starts = [], []
                for r in range(rollouts):
                    result = rollout(policy, scenario, rollout_rng(seed, VALIDATION_STREAM, *keys, r), sim)
                    values.append(result.phvs)
                    if window is not None and scored_at_start:
                        # a fall inside the window scores 0 for its missing steps, as result.phvs does
                        starts.append(float(phvs_of(result.states[:window + 1], horizon=window)))
                    hops.append(result.hops)
                    falls += bool(result.failure)
                cells[name + suffix] = float(np.mean(values))
                phvs.extend(values)
                if starts:
                    cells[f"{name}, first {config.start_window_s:g} s{suffix}"] = float(np.mean(starts))
                    phvs.extend(starts)
            by_robot.append(float(np.mean(phvs)))
        reports.append({"score": min(by_robot), "hops_mean": float(np.mean(hops)), "falls": falls, "phvs": cells})
    return reports


def _validate_one(task: tuple[Any, SelectionConfig, int, str]) -> dict[str, Any]:
    policy, config, seed, robot = task
    return validate([policy], config, seed, robot)[0]


def best(reports: Sequence[dict[str, Any]]) -> int:
    """Index of the highest score (the first of equals)."""
    return int(np.argmax([r["score"] for r in reports]))
