"""The simulator's settings (:class:`SimConfig`): the robot's parameter set, the substep and contact
scheme, the action noise, and the hidden truths a robot can differ in (friction, torque constant)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from hopper_common.robot import RobotParameters, robot_parameters
from hopper_common.state import CONTROL_PERIOD_S

from .model import CollisionGeometry

# "An episode is terminated when the hip is less than 0.1 m from the ground" (PPO comparison).
FALL_HIP_HEIGHT_M = 0.1

DampingScheme = Literal["mixed", "explicit"]


@dataclass(frozen=True)
class SimConfig:
    """Simulator settings. ``robot`` is a parameter set or its name (``sim`` / ``real``).

    ``action_noise`` is beta of ``u + N(0, beta I)``: a variance [N^2 m^2], like the paper's
    ``Sigma_t = gamma I``. ``friction`` is the leg's lateral friction coefficient (the floor's is 1,
    Bullet multiplies them). The default 0.5 is Bullet's own, the value every figure of this stack was
    measured with (an earlier start-up call lost the parameter, so the foot always had 0.5).
    ``contact_threshold`` defaults to the robot's ``contact_force_threshold``.
    ``torque_scale`` is the motors' true torque constant over the one the host assumes (the BLMC's
    k_t error, a hidden truth like the emulator's ``torque_scale``): the joints get
    ``torque_scale`` times the clamped command, while ``applied_torque`` reports the command.
    ``substeps_per_step`` is how many physics substeps one :meth:`HopperSimulator.step` advances;
    None (default) is a whole control step, ``CONTROL_PERIOD_S / substep_s``.
    """

    robot: RobotParameters | str = "sim"
    substep_s: float = 0.0005
    contact_threshold: float | None = None
    friction: float = 0.5
    solver_iterations: int = 50
    seed: int = 0
    action_noise: float = 0.0
    damping: DampingScheme = "mixed"
    geometry: CollisionGeometry = field(default_factory=CollisionGeometry)
    fall_height: float = FALL_HIP_HEIGHT_M
    substeps_per_step: int | None = None
    torque_scale: float = 1.0

    def __post_init__(self) -> None:
        if isinstance(self.robot, str):
            object.__setattr__(self, "robot", robot_parameters(self.robot))
        elif not isinstance(self.robot, RobotParameters):
            raise ValueError(f"SimConfig.robot must be a RobotParameters or a name, got {self.robot!r}")
        if self.contact_threshold is None:
            object.__setattr__(self, "contact_threshold", self.robot.contact_force_threshold)
        if not (0.0 < self.substep_s <= CONTROL_PERIOD_S):
            raise ValueError(f"SimConfig.substep_s must be in (0, {CONTROL_PERIOD_S}], got {self.substep_s!r}")
        n = CONTROL_PERIOD_S / self.substep_s
        if abs(n - round(n)) > 1e-9 * n:
            raise ValueError(
                f"SimConfig.substep_s = {self.substep_s!r} does not divide the control period "
                f"{CONTROL_PERIOD_S} s into a whole number of substeps"
            )
        checks = {
            "contact_threshold": self.contact_threshold >= 0.0,
            "friction": self.friction >= 0.0,
            "solver_iterations": isinstance(self.solver_iterations, int) and self.solver_iterations >= 1,
            "action_noise": self.action_noise >= 0.0,
            "damping": self.damping in ("mixed", "explicit"),
            "seed": isinstance(self.seed, (int, np.integer)) and self.seed >= 0,
            "torque_scale": math.isfinite(self.torque_scale) and 0.5 <= self.torque_scale <= 2.0,
            "substeps_per_step": self.substeps_per_step is None or (
                isinstance(self.substeps_per_step, (int, np.integer)) and not isinstance(self.substeps_per_step, bool)
                and self.substeps_per_step >= 1),
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"SimConfig.{name} has an invalid value {getattr(self, name)!r}")

    @property
    def parameters(self) -> RobotParameters:
        assert isinstance(self.robot, RobotParameters)
        return self.robot

    @property
    def substeps_per_control_step(self) -> int:
        return int(round(CONTROL_PERIOD_S / self.substep_s))

    @property
    def step_substeps(self) -> int:
        """Physics substeps of one :meth:`HopperSimulator.step`."""
        return self.substeps_per_control_step if self.substeps_per_step is None else int(self.substeps_per_step)

    @property
    def step_s(self) -> float:
        """Simulated time of one :meth:`HopperSimulator.step` [s]."""
        return CONTROL_PERIOD_S if self.substeps_per_step is None else self.step_substeps * self.substep_s

    def with_overrides(self, **overrides: object) -> "SimConfig":
        return replace(self, **overrides)
