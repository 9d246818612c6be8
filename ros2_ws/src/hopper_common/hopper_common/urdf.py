"""URDF of the rail-mounted single-leg hopper, generated from one :class:`RobotParameters` set.

A fact about the robot, so it lives beside the parameter sets: the simulator loads it (without
visuals, byte for byte what it always loaded) and ``sim_node``/``driver_node`` publish it on
``/robot_description`` (with visuals, so RViz and Foxglove can draw the leg).

The platform of ``fig:hopper_setup`` / "Experimental platform": the base (hip) slides on a vertical
rail, the thigh and shank are thin rods, hip and knee are torque-controlled revolute joints and the
foot is a point (a small collision sphere at the end of the shank).

Angle convention (the same as :mod:`hopper_common.state`):

* ``rail`` is a prismatic joint from the world along +z; its position is the hip height ``h``.
* ``hip`` rotates about -y, so ``phi_h`` is measured from the downward vertical and a positive
  angle swings the knee towards +x: knee at ``(l1 sin phi_h, h - l1 cos phi_h)``.
* ``knee`` rotates about +y, so ``phi_k`` is the knee flexion: the shank's absolute angle from the
  downward vertical is ``phi_h - phi_k`` and the foot is at
  ``(l1 sin phi_h + l2 sin(phi_h - phi_k), h - l1 cos phi_h - l2 cos(phi_h - phi_k))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .robot import HIP_LIMITS, KNEE_LIMITS, RobotParameters
from .state import JOINT_NAMES, PHI_H, PHI_K, STATE_LOWER_BOUND, STATE_UPPER_BOUND

# PyBullet reads lower > upper as "no limit": the rail must not stop the base and the paper gives no
# joint stops, so the simulator's model carries this on every joint.
NO_LIMIT = '<limit lower="1" upper="-1" effort="1000" velocity="10000"/>'
ROOT_LINK = "rail_anchor"
WORLD_FRAME = "world"  # /tf_static: world -> rail_anchor (identity: the rail stands at the world origin)


@dataclass(frozen=True)
class CollisionGeometry:
    """Radii of the collision spheres [m].

    Only the foot touches the ground in a good hop; the knee and hip spheres exist so that a failed
    hop (``knee_ground_contact`` / ``hip_ground_contact``) is physical instead of passing through
    the floor. ``rod_radius`` only sets the rods' tiny inertia about their own axis.
    """

    foot_radius: float = 0.005
    knee_radius: float = 0.01
    hip_radius: float = 0.02
    rod_radius: float = 0.005

    def __post_init__(self) -> None:
        for name in ("foot_radius", "knee_radius", "hip_radius", "rod_radius"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"CollisionGeometry.{name} must be > 0, got {value!r}")


def rod_inertia(mass: float, length: float, radius: float) -> tuple[float, float, float]:
    """(ixx, iyy, izz) of a thin solid rod along z about its centre of mass."""
    transverse = mass * (3.0 * radius**2 + length**2) / 12.0
    return transverse, transverse, 0.5 * mass * radius**2


def sphere_inertia(mass: float, radius: float) -> float:
    return 0.4 * mass * radius**2


def _inertial(mass: float, com_z: float, inertia: tuple[float, float, float]) -> str:
    ixx, iyy, izz = inertia
    return (
        f'<inertial><origin xyz="0 0 {com_z:.17g}"/><mass value="{mass:.17g}"/>'
        f'<inertia ixx="{ixx:.17g}" iyy="{iyy:.17g}" izz="{izz:.17g}" ixy="0" ixz="0" iyz="0"/></inertial>'
    )


def _sphere_collision(z: float, radius: float) -> str:
    return (
        f'<collision><origin xyz="0 0 {z:.17g}"/>'
        f'<geometry><sphere radius="{radius:.17g}"/></geometry></collision>'
    )


def _visual(z: float, shape: str, material: str) -> str:
    return f'<visual><origin xyz="0 0 {z:.17g}"/><geometry>{shape}</geometry><material name="{material}"/></visual>'


def _sphere(radius: float) -> str:
    return f'<sphere radius="{radius:.17g}"/>'


def _cylinder(length: float, radius: float) -> str:
    return f'<cylinder length="{length:.17g}" radius="{radius:.17g}"/>'


def joint_limits(robot: RobotParameters) -> dict[str, str]:
    """The ``<limit>`` of each joint as the stack enforces it, for viewers and planners.

    Hip and knee angles: the leg's joint safety limits (``hopper_common.robot.HIP_LIMITS``,
    ``KNEE_LIMITS``), beyond which the robot's driver latches safe mode (the simulator enforces none).
    The rail's range and every rate: the envelope of plausible states
    (``hopper_common.state.STATE_LOWER_BOUND``/``STATE_UPPER_BOUND``), outside which policy_node rejects
    the state. The hip and knee efforts are the parameter set's ``max_torque`` (every command is clamped
    to it); the rail is not actuated, so its effort is 0.
    """
    lo, hi = STATE_LOWER_BOUND.copy(), STATE_UPPER_BOUND.copy()
    (lo[PHI_H], hi[PHI_H]), (lo[PHI_K], hi[PHI_K]) = HIP_LIMITS, KNEE_LIMITS

    def limit(i: int, effort: float) -> str:
        return (f'<limit lower="{lo[i]:.17g}" upper="{hi[i]:.17g}" effort="{effort:.17g}" '
                f'velocity="{max(abs(lo[i + 1]), abs(hi[i + 1])):.17g}"/>')

    rail, hip, knee = JOINT_NAMES
    return {rail: limit(0, 0.0), hip: limit(2, robot.max_torque), knee: limit(4, robot.max_torque)}


def hopper_urdf(
    robot: RobotParameters, geometry: CollisionGeometry = CollisionGeometry(), visuals: bool = False,
    limits: bool = False,
) -> str:
    """The hopper as a URDF string (load it with ``URDF_USE_INERTIA_FROM_FILE``).

    Without ``limits`` every joint limit is :data:`NO_LIMIT` (lower > upper: PyBullet enforces none),
    the simulator's model. ``limits`` writes :func:`joint_limits` instead: the published description.

    ``visuals`` adds ``<visual>`` shapes (rail, hip, rods, knee, foot) and materials for viewers;
    without it and ``limits`` the text is exactly what the simulator has always loaded (its states stay
    bit-identical).
    """
    for name in ("hip_mass", "thigh_mass", "shank_mass", "thigh_length", "shank_length"):
        value = getattr(robot, name)
        if not value > 0.0:
            raise ValueError(f"robot parameter {name} must be > 0 to build a URDF, got {value!r}")
    l1, l2 = robot.thigh_length, robot.shank_length
    rail, hip, knee = JOINT_NAMES
    limit = joint_limits(robot) if limits else dict.fromkeys(JOINT_NAMES, NO_LIMIT)
    hip_inertia = sphere_inertia(robot.hip_mass, geometry.hip_radius)
    # Drawn rods are thicker than the inertia's rod_radius so that a viewer shows them at all.
    rod = 2.0 * geometry.rod_radius
    rail_length = 2.0 * robot.leg_length
    shown = {
        "materials": '<material name="rail"><color rgba="0.6 0.6 0.6 1"/></material>'
        '<material name="leg"><color rgba="0.1 0.4 0.9 1"/></material>'
        '<material name="joint"><color rgba="0.9 0.5 0.1 1"/></material>',
        "rail": _visual(rail_length / 2, _cylinder(rail_length, rod / 2), "rail"),
        "base": _visual(0.0, _sphere(geometry.hip_radius), "joint"),
        "thigh": _visual(-l1 / 2, _cylinder(l1, rod), "leg") + _visual(-l1, _sphere(geometry.knee_radius), "joint"),
        "shank": _visual(-l2 / 2, _cylinder(l2, rod), "leg") + _visual(-l2, _sphere(2.0 * geometry.foot_radius), "joint"),
    }
    v = shown if visuals else dict.fromkeys(shown, "")
    return f"""<?xml version="1.0"?>
<robot name="hopper_{robot.name}">{v["materials"]}
  <link name="{ROOT_LINK}">
    {_inertial(1.0, 0.0, (1.0, 1.0, 1.0))}{v["rail"]}
  </link>
  <joint name="{rail}" type="prismatic">
    <parent link="{ROOT_LINK}"/><child link="base"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/>{limit[rail]}
  </joint>
  <link name="base">
    {_inertial(robot.hip_mass, 0.0, (hip_inertia, hip_inertia, hip_inertia))}
    {_sphere_collision(0.0, geometry.hip_radius)}{v["base"]}
  </link>
  <joint name="{hip}" type="revolute">
    <parent link="base"/><child link="thigh"/>
    <origin xyz="0 0 0"/><axis xyz="0 -1 0"/>{limit[hip]}
  </joint>
  <link name="thigh">
    {_inertial(robot.thigh_mass, -l1 / 2, rod_inertia(robot.thigh_mass, l1, geometry.rod_radius))}
    {_sphere_collision(-l1, geometry.knee_radius)}{v["thigh"]}
  </link>
  <joint name="{knee}" type="revolute">
    <parent link="thigh"/><child link="shank"/>
    <origin xyz="0 0 {-l1:.17g}"/><axis xyz="0 1 0"/>{limit[knee]}
  </joint>
  <link name="shank">
    {_inertial(robot.shank_mass, -l2 / 2, rod_inertia(robot.shank_mass, l2, geometry.rod_radius))}
    {_sphere_collision(-l2, geometry.foot_radius)}{v["shank"]}
  </link>
</robot>
"""


@dataclass(frozen=True)
class JointFrame:
    """The pose of a joint's child link in its parent link (what /tf carries for that joint)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]  # quaternion x, y, z, w


def joint_frames(robot: RobotParameters, h: float, phi_h: float, phi_k: float) -> tuple[JointFrame, ...]:
    """The transforms of the rail, hip and knee joints of :func:`hopper_urdf` at these joint positions,
    as robot_state_publisher would compute them: rail along +z by ``h``, hip about -y by ``phi_h``,
    knee (at the thigh's end) about +y by ``phi_k``."""
    s_h, c_h = math.sin(0.5 * phi_h), math.cos(0.5 * phi_h)
    s_k, c_k = math.sin(0.5 * phi_k), math.cos(0.5 * phi_k)
    return (
        JointFrame(ROOT_LINK, "base", (0.0, 0.0, h), (0.0, 0.0, 0.0, 1.0)),
        JointFrame("base", "thigh", (0.0, 0.0, 0.0), (0.0, -s_h, 0.0, c_h)),
        JointFrame("thigh", "shank", (0.0, 0.0, -robot.thigh_length), (0.0, s_k, 0.0, c_k)),
    )
