"""Planar geometry of the hopper and its floor, shared by the simulator and the renderer.

The leg moves in the x-z plane; the rail is the line x = 0. The floor is a plane through
``(0, floor_height)`` (where the rail meets it) inclined by ``slope`` about the y axis, so that a
positive slope makes the floor rise towards +x, the side the knee swings to for a positive hip
angle (see :mod:`hopper_sim.model` for the angle convention).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hopper_common.robot import RobotParameters
from hopper_common.state import PHI_H, PHI_K, H

FloatArray = NDArray[np.float64]

# Steeper floors would leave the rail (almost) parallel to the floor.
MAX_ABS_SLOPE_RAD = math.radians(80.0)


@dataclass(frozen=True)
class Terrain:
    """Floor height where the rail meets the floor [m] and inclination about y [rad]."""

    floor_height: float = 0.0
    slope: float = 0.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.floor_height):
            raise ValueError(f"terrain floor_height must be finite, got {self.floor_height!r}")
        if not (math.isfinite(self.slope) and abs(self.slope) <= MAX_ABS_SLOPE_RAD):
            raise ValueError(
                f"terrain slope must be within +-{MAX_ABS_SLOPE_RAD:.4g} rad, got {self.slope!r}"
            )

    @property
    def normal(self) -> tuple[float, float]:
        """Unit upward normal (n_x, n_z) of the floor."""
        return -math.sin(self.slope), math.cos(self.slope)

    @classmethod
    def through(cls, x: float, z: float, slope: float) -> "Terrain":
        """The floor of inclination ``slope`` through the point (x, z): its height at the rail is
        ``z - x tan(slope)`` (the inverse of :meth:`ground_height`, so a floor pivoting anywhere
        else than the rail is still this one definition)."""
        return cls(float(z) - float(x) * math.tan(slope), float(slope))

    def ground_height(self, x: FloatArray | float) -> FloatArray:
        """Floor height at horizontal position(s) ``x``."""
        return self.floor_height + np.asarray(x, dtype=float) * math.tan(self.slope)

    def signed_distance(self, x: FloatArray | float, z: FloatArray | float) -> FloatArray:
        """Distance of point(s) (x, z) above the floor plane, negative below it."""
        n_x, n_z = self.normal
        return np.asarray(x, dtype=float) * n_x + (np.asarray(z, dtype=float) - self.floor_height) * n_z


def leg_points(state: FloatArray, robot: RobotParameters) -> FloatArray:
    """Hip, knee and foot positions, shape (..., 3, 2) as (x, z), for a state or a batch (..., 7)."""
    x = np.asarray(state, dtype=float)
    h, phi_h, phi_k = x[..., H], x[..., PHI_H], x[..., PHI_K]
    knee_x = robot.thigh_length * np.sin(phi_h)
    knee_z = h - robot.thigh_length * np.cos(phi_h)
    foot_x = knee_x + robot.shank_length * np.sin(phi_h - phi_k)
    foot_z = knee_z - robot.shank_length * np.cos(phi_h - phi_k)
    hip = np.stack([np.zeros_like(h), h], axis=-1)
    knee = np.stack([knee_x, knee_z], axis=-1)
    foot = np.stack([foot_x, foot_z], axis=-1)
    return np.stack([hip, knee, foot], axis=-2)
