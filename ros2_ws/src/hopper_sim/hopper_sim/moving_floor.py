"""The paper's moving slope: one side of the floor driven up and down at a constant frequency.

Paper, "Transfer to real hardware": "the right side of the ground is moved up and down by a motor at
a constant frequency while the left side is fixed. The slope changes between -5 and 15 degrees"
(table:res_real_policy_phvs, row "moving slope"). Here the fixed side is a hinge at
``(pivot_x, pivot_height)`` in the leg's plane (x towards the knee side, see
:mod:`hopper_sim.geometry`) and the driven side is at ``pivot_x + span``. The motor moves the driven
side's height sinusoidally, so ``tan(slope(t)) = c + a sin(2 pi f t + phase)`` with ``c +- a`` the
tangents of the two ends of ``slope_range``: the slope sweeps exactly that range, once per period.
The floor is always the plane of :class:`~hopper_sim.geometry.Terrain` (height where the rail meets
it, slope) through the hinge (:meth:`Terrain.through`); the span drops out.

The paper gives neither the frequency nor where the hinge is; :data:`DEFAULT_FREQUENCY_HZ` (one sweep
per 2 s run) and :data:`DEFAULT_PIVOT_X_M` (the fixed side 0.3 m behind the rail, on the -x side, so
the floor under the hopper also rises and falls, by 5 cm) are this stack's choices.

:func:`drive` moves a :class:`~hopper_sim.simulator.HopperSimulator`'s floor with
``set_terrain`` (no burying check: the floor moves under the robot, as the real one did).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .geometry import MAX_ABS_SLOPE_RAD, Terrain

PAPER_SLOPE_RANGE_RAD = (math.radians(-5.0), math.radians(15.0))
DEFAULT_FREQUENCY_HZ = 0.5
DEFAULT_PIVOT_X_M = -0.3


@dataclass(frozen=True)
class MovingFloor:
    """A floor hinged at (``pivot_x``, ``pivot_height``) whose far side a motor drives at ``frequency_hz``."""

    frequency_hz: float = DEFAULT_FREQUENCY_HZ
    slope_range: tuple[float, float] = PAPER_SLOPE_RANGE_RAD  # [rad] (lowest, highest)
    pivot_x: float = DEFAULT_PIVOT_X_M  # [m] the fixed side, in the leg's plane
    pivot_height: float = 0.0  # [m]
    phase: float = 0.0  # [rad] of the drive at t = 0 (0: the middle of the range, rising)

    def __post_init__(self) -> None:
        lo, hi = (float(v) for v in self.slope_range)
        object.__setattr__(self, "slope_range", (lo, hi))
        if not (math.isfinite(self.frequency_hz) and self.frequency_hz > 0):
            raise ValueError(f"moving floor frequency must be > 0 Hz, got {self.frequency_hz!r}")
        if not (math.isfinite(lo) and math.isfinite(hi) and -MAX_ABS_SLOPE_RAD <= lo <= hi <= MAX_ABS_SLOPE_RAD):
            raise ValueError(f"moving floor slope range must be [low, high] within +-{MAX_ABS_SLOPE_RAD:.4g} rad, "
                             f"got {self.slope_range!r}")
        for name in ("pivot_x", "pivot_height", "phase"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"moving floor {name} must be finite, got {getattr(self, name)!r}")

    def slope_at(self, t: float) -> float:
        """The floor's slope [rad] at time ``t`` [s]."""
        lo, hi = (math.tan(v) for v in self.slope_range)
        centre, amplitude = 0.5 * (hi + lo), 0.5 * (hi - lo)
        return math.atan(centre + amplitude * math.sin(2.0 * math.pi * self.frequency_hz * t + self.phase))

    def terrain_at(self, t: float) -> Terrain:
        """The floor in force at time ``t`` [s]."""
        return Terrain.through(self.pivot_x, self.pivot_height, self.slope_at(t))


def drive(sim: Any, floor: MovingFloor, t: float) -> Terrain:
    """Put ``sim``'s floor where ``floor`` is at time ``t``; returns that terrain."""
    terrain = floor.terrain_at(t)
    return sim.set_terrain(terrain.floor_height, terrain.slope)
