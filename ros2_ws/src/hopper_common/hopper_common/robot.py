"""The robot's parameter sets, from the paper's table in ``fig:hopper_setup``.

Two sets are named in the paper: ``sim`` (the CAD model the policies were trained on) and ``real``
(the measured robot, with electronics and sensors). Every package takes its masses, lengths and
torque limits from here, never from its own copy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any, Mapping


@dataclass(frozen=True)
class RobotParameters:
    """Physical parameters of the single-leg hopper.

    Angle convention used everywhere in the stack: the hip angle ``phi_h`` is measured from the
    downward vertical, the knee angle ``phi_k`` is the knee flexion, so the foot sits at height
    ``h - thigh_length * cos(phi_h) - shank_length * cos(phi_h - phi_k)`` below the hip.
    """

    name: str
    hip_mass: float  # kg, the base that slides on the rail (carries the hip motor)
    thigh_mass: float  # kg, upper leg
    shank_mass: float  # kg, lower leg with the point foot
    thigh_length: float  # m
    shank_length: float  # m
    max_torque: float  # N m, per joint
    joint_damping: float  # N m s / rad, torque = -joint_damping * joint rate
    contact_force_threshold: float  # N, foot normal force above which the contact flag c is 1

    @property
    def leg_length(self) -> float:
        return self.thigh_length + self.shank_length

    @property
    def total_mass(self) -> float:
        return self.hip_mass + self.thigh_mass + self.shank_mass

    @property
    def nominal_torque_limit(self) -> float:
        """90 % of the maximum torque: the limit for nominal (noise-free) commands.

        The paper ("Handling torque limits") keeps the remaining 10 % for exploration noise so that
        sampled torques are rarely clipped, which would bias the fitted dynamics.
        """
        return 0.9 * self.max_torque

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "RobotParameters":
        unknown = set(overrides) - set(asdict(self))
        if unknown:
            raise ValueError(f"unknown robot parameter(s) {sorted(unknown)}; known: {sorted(asdict(self))}")
        return replace(self, **dict(overrides))


SIM = RobotParameters(
    name="sim",
    hip_mass=0.15,
    thigh_mass=0.1,
    shank_mass=0.01,
    thigh_length=0.1,
    shank_length=0.1,
    max_torque=1.3,
    joint_damping=0.05,
    contact_force_threshold=0.5,
)

# The paper gives the real robot's damping as "unknown"; the simulator's value is the best guess.
REAL = RobotParameters(
    name="real",
    hip_mass=0.265,
    thigh_mass=0.145,
    shank_mass=0.025,
    thigh_length=0.1,
    shank_length=0.1,
    max_torque=0.675,
    joint_damping=0.05,
    contact_force_threshold=0.5,
)

PARAMETER_SETS: dict[str, RobotParameters] = {SIM.name: SIM, REAL.name: REAL}


def robot_parameters(name: str) -> RobotParameters:
    """The parameter set called ``name`` (``sim`` or ``real``)."""
    try:
        return PARAMETER_SETS[name]
    except KeyError:
        raise ValueError(
            f"unknown robot parameter set {name!r}; choose one of {sorted(PARAMETER_SETS)}"
        ) from None
