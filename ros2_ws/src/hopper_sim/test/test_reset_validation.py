"""Resets and floors the simulator refuses, and that a refused one leaves it working."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.state import STATE_UPPER_BOUND, X0_1, foot_height
from hopper_sim.scripted import run_scripted_hop
from hopper_sim.simulator import RESET_PENETRATION_TOLERANCE_M, HopperSimulator


@pytest.fixture(scope="module")
def sim():
    with HopperSimulator() as s:
        yield s


def fall_from_x0(sim: HopperSimulator, steps: int = 150) -> np.ndarray:
    states = [sim.reset(X0_1)]
    states += [sim.step((0.0, 0.0)) for _ in range(steps)]
    return np.array(states)


def test_a_huge_reset_is_refused_and_the_robot_still_lands_on_the_floor(sim):
    reference = fall_from_x0(sim)
    with pytest.raises(ValueError, match=r"h = 1e\+300 outside \[-1, 3\]"):
        sim.reset([1e300, 0.0, 1.3, 0.0, 2.3, 0.0])
    # Once it got through, PyBullet stayed broken: the robot fell through the floor from x0 on.
    after = fall_from_x0(sim)
    np.testing.assert_array_equal(after, reference)
    assert foot_height(after, sim.robot).min() > -1e-3


@pytest.mark.parametrize(
    ("state", "words"),
    [
        ([0.2, 25.0, 1.3, 0.0, 2.3, 0.0], "h_dot = 25 outside"),
        ([0.2, 0.0, 1.3, 1e4, 2.3, 0.0], "phi_h_dot = 10000 outside"),
        ([0.2, 0.0, 7.0, 0.0, 2.3, 0.0], "phi_h = 7 outside"),
        ([0.2, 0.0, 1.3, 0.0, np.nan, 0.0], "phi_k is nan"),
        ([0.15, 0.0, 0.0, 0.0, 0.0, 0.0], "foot 55.0 mm into the floor"),  # straight leg, 5 cm down
        ([0.0, 0.0, 1.3, 0.0, 2.3, 0.0], "hip 20.0 mm into the floor"),
        ([0.2, 0.0, 1.3], "6 or 7 entries"),
    ],
)
def test_unphysical_resets_are_refused_naming_the_problem(sim, state, words):
    sim.reset(X0_1)
    with pytest.raises(ValueError, match=words):
        sim.reset(state)
    np.testing.assert_array_equal(sim.state, X0_1)  # untouched


def test_every_state_of_a_hop_is_a_valid_reset(sim):
    """The learning code resets to visited states (ground truth): the tolerance must pass them."""
    states, _ = run_scripted_hop(sim)
    assert np.any(states[:, 6] > 0.5)  # it did stand on the floor
    assert all(not sim.reset_problems(x) for x in states)
    # Resting on the floor (a few hundredths of a mm deep) is fine; the tolerance is far above it.
    depth = -(foot_height(states, sim.robot) - sim.config.geometry.foot_radius).min()
    assert depth < RESET_PENETRATION_TOLERANCE_M / 10


def test_floors_off_the_rail_are_refused_and_the_floor_stays(sim):
    sim.set_terrain(0.0, 0.0)
    sim.reset(X0_1)
    for height, on_rail in ((1e9, False), (-1e4, False), (STATE_UPPER_BOUND[0], False), (1e9, True), (-5.0, True)):
        with pytest.raises(ValueError, match="off the rail"):
            sim.set_terrain(height, on_rail=on_rail)
        assert sim.terrain.floor_height == 0.0
    assert sim.set_terrain(-100.0).floor_height == -100.0  # no floor: free fall
    assert sim.set_terrain(-0.05, 0.1, on_rail=True).floor_height == -0.05
    sim.set_terrain(0.0, 0.0)


def test_a_floor_that_would_bury_the_robot_is_refused_on_the_rail(sim):
    sim.set_terrain(0.0, 0.0)
    sim.reset(X0_1)  # foot 0.12 m up
    with pytest.raises(ValueError, match="bury the robot .*foot .* mm into the floor"):
        sim.set_terrain(0.15, on_rail=True)
    assert sim.terrain.floor_height == 0.0
    assert sim.set_terrain(0.1, on_rail=True).floor_height == 0.1  # still below the foot
    sim.set_terrain(0.0, 0.0)
