"""The test stand: base clamped on the rail, the leg under gravity with the clamped-base dynamics."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.robot import REAL
from hopper_sim import stand
from hopper_sim.simulator import HopperSimulator, SimConfig

HEIGHT = 0.5


def on_stand(damping: tuple[float, float]) -> HopperSimulator:
    sim = HopperSimulator(SimConfig(robot=REAL.with_overrides({"joint_damping": damping}), substep_s=0.001,
                                    substeps_per_step=1))
    sim.reset([HEIGHT, 0.0, 1.3, 0.0, 2.3, 0.0])
    stand.hold_rail(sim, HEIGHT)
    return sim


def drive(sim: HopperSimulator, steps: int) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(steps) * 1e-3
    u = np.stack([0.1 * np.sin(2 * np.pi * 1.3 * t) + 0.05 * np.sign(np.sin(2 * np.pi * 4 * t)),
                  0.03 * np.sin(2 * np.pi * 2.1 * t + 1)], axis=1)
    states = np.array([sim.state.copy(), *(sim.step(v).copy() for v in u)])
    return states, u


def test_the_base_stays_clamped_and_the_leg_falls_under_gravity() -> None:
    sim = on_stand((0.01, 0.01))
    states = np.array([sim.step([0.0, 0.0]).copy() for _ in range(1500)])
    assert np.all(states[:, 0] == HEIGHT) and np.all(states[:, 1] == 0.0)
    # Zeroing the base after each step would leave the leg weightless (free fall); clamped it swings down.
    assert states[-1, 2] < 0.6 and sim.failure is None


def test_the_stand_integrates_the_clamped_base_equation_with_each_joints_damping() -> None:
    """M qdd + C qd + G = tau - D qd+ holds step by step with the model's own inverse dynamics: a least
    squares fit of the damping on the simulated motion returns the damping the robot was built with."""
    damping = (0.012, 0.021)
    sim = on_stand(damping)
    states, u = drive(sim, 1500)
    q, qd = states[:, [2, 4]], states[:, [3, 5]]
    # Semi-implicit Euler: the step from k evaluates M and C qd + G at state k.
    model = stand.inverse_dynamics(sim, q[:-1], qd[:-1], np.diff(qd, axis=0) / 1e-3)
    for j in range(2):
        a = np.stack([u[:, j], -qd[1:, j]], axis=1)
        scale, d = np.linalg.lstsq(a, model[:, j], rcond=None)[0]
        assert scale == pytest.approx(1.0, abs=2e-3) and d == pytest.approx(damping[j], rel=2e-3)


def test_a_stand_too_low_for_the_leg_is_refused_and_a_reset_takes_the_robot_off() -> None:
    sim = on_stand((0.01, 0.01))
    with pytest.raises(ValueError, match="reaches the floor"):
        stand.hold_rail(sim, 0.15)
    assert sim.rail_hold == HEIGHT
    sim.reset([0.3, 0.0, 1.3, 0.0, 2.3, 0.0])
    assert sim.rail_hold is None
    assert sim.step([0.0, 0.0])[1] < 0.0  # free on the rail again: falling
