"""The moving floor (the paper's moving slope): the range it sweeps, its hinge, the simulator's floor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopper_sim.geometry import Terrain
from hopper_sim.moving_floor import PAPER_SLOPE_RANGE_RAD, MovingFloor, drive
from hopper_sim.simulator import HopperSimulator, SimConfig


def test_the_slope_sweeps_exactly_the_paper_range_once_per_period():
    floor = MovingFloor(frequency_hz=0.5)
    t = np.linspace(0.0, 2.0, 2001)
    slopes = np.array([floor.slope_at(v) for v in t])
    assert slopes.min() == pytest.approx(math.radians(-5.0), abs=1e-6)
    assert slopes.max() == pytest.approx(math.radians(15.0), abs=1e-6)
    assert floor.slope_range == PAPER_SLOPE_RANGE_RAD
    assert floor.slope_at(0.3) == pytest.approx(floor.slope_at(2.3), abs=1e-12)  # periodic, 2 s
    assert floor.slope_at(0.0) != pytest.approx(MovingFloor(0.5, phase=math.pi / 2).slope_at(0.0))


def test_the_fixed_side_stays_put_and_the_floor_is_the_terrain_definition():
    floor = MovingFloor(frequency_hz=1.0, pivot_x=-0.3, pivot_height=0.02)
    heights_at_rail = []
    for t in (0.0, 0.1, 0.25, 0.6):
        terrain = floor.terrain_at(t)
        assert isinstance(terrain, Terrain)
        assert float(terrain.ground_height(-0.3)) == pytest.approx(0.02, abs=1e-12)  # the hinge
        heights_at_rail.append(terrain.floor_height)
    assert max(heights_at_rail) - min(heights_at_rail) > 0.03  # the floor under the hopper moves too


@pytest.mark.parametrize("bad", [dict(frequency_hz=0.0), dict(slope_range=(0.3, 0.1)), dict(slope_range=(0.0, 2.0)),
                                 dict(pivot_x=math.nan)])
def test_a_bad_moving_floor_is_refused(bad):
    with pytest.raises(ValueError, match="moving floor"):
        MovingFloor(**bad)


def test_drive_moves_the_simulators_floor():
    floor = MovingFloor(frequency_hz=1.0)
    with HopperSimulator(SimConfig()) as sim:
        sim.reset()
        for t in (0.0, 0.25, 0.75):
            terrain = drive(sim, floor, t)
            assert sim.terrain == terrain == floor.terrain_at(t)
