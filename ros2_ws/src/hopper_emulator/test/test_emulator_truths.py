"""The emulated robot's hidden truths (damping, torque scale), its test stand and the start-up hold."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.robot import REAL
from hopper_emulator.emulator import EmulatorConfig, emulated_robot
from hopper_emulator.lockstep import LockstepRig


def push(reading) -> list[float]:
    return [0.1, -0.05]


def test_the_true_damping_reaches_the_physics_and_the_driver_never_sees_it() -> None:
    config = EmulatorConfig(joint_damping=(0.012, 0.027))
    assert emulated_robot(config).joint_damping == (0.012, 0.027) and emulated_robot(config).damping_known
    assert emulated_robot(EmulatorConfig()).joint_damping == REAL.joint_damping
    with LockstepRig(None, config) as rig:
        assert rig.emulator.physics.sim.robot.joint_damping == (0.012, 0.027)
        assert rig.core.config.robot == "real"  # the driver's set: a name, not the emulator's truth
    with pytest.raises(ValueError, match="joint_damping"):
        EmulatorConfig(joint_damping=(0.01, -1.0))
    with pytest.raises(ValueError, match="torque_scale"):
        EmulatorConfig(torque_scale=3.0)


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_the_motors_deliver_the_true_torque_scale_times_what_the_driver_commands(scale: float) -> None:
    with LockstepRig(None, EmulatorConfig(torque_scale=scale), initial_state=[0.5, 0.0, 1.3, 0.0, 2.3, 0.0]) as rig:
        rig.emulator.test_stand(0.5)
        assert rig.start()
        trace = rig.run(0.1, push)
        applied = np.array([t[1:] for t in rig.emulator.torque_log])[-20:]
        np.testing.assert_allclose(applied, np.tile([0.1 * scale, -0.05 * scale], (20, 1)), atol=2e-3)
        # The driver reports what it commanded (kt of its own), not the truth.
        assert trace.readings[-1].applied_torque == pytest.approx([0.1, -0.05], abs=1e-3)


def test_on_the_test_stand_the_base_stays_put_while_the_joints_move() -> None:
    with LockstepRig(None, None, initial_state=[0.5, 0.0, 1.3, 0.0, 2.3, 0.0]) as rig:
        rig.emulator.test_stand(0.5)
        assert rig.start()
        trace = rig.run(0.5, push)
        true = np.array(trace.true_states)
        assert np.all(true[:, 0] == 0.5) and np.ptp(true[:, 2]) > 0.1
        with pytest.raises(ValueError, match="reaches the floor"):
            rig.emulator.test_stand(0.1)


def test_a_held_robot_does_not_move_until_released_while_its_sensors_stream() -> None:
    start = [0.2, 0.0, 1.3, 0.0, 2.3, 0.0]
    with LockstepRig(None, None, initial_state=start) as rig:
        rig.emulator.hold(start)
        assert rig.start()
        trace = rig.run(0.3, push)
        np.testing.assert_array_equal(np.array(trace.true_states)[:, :6], np.tile(start, (len(trace.true_states), 1)))
        assert trace.readings[-1] is not None
        rig.emulator.hold(None)
        trace = rig.run(0.1, push)
        assert trace.true_states[-1][0] < 0.2  # released: it falls




@pytest.mark.parametrize("age", [0, 4])
def test_a_stepped_period_publishes_a_reading_as_old_as_the_latency_whatever_the_start_up_took(age: int) -> None:
    """driver_node's stepped robot: the reading a period ends with was taken ``age`` cycles before its end
    (``emulator_latency_ms``), not wherever the board's power-on count put the tick (the start-up takes
    a part of a period, which used to set the age by accident)."""
    with LockstepRig(None, None, initial_state=[0.5, 0.0, 1.3, 0.0, 2.3, 0.0]) as rig:
        rig.emulator.test_stand(0.5)
        assert rig.start()
        assert rig._cycle % rig._cycles_per_period != 0  # the start-up took a part of a period
        true_angles: list[np.ndarray] = []
        board_cycle = rig.cycle

        def cycle() -> None:  # the board's cycles, each one's true joint angles noted
            board_cycle()
            true_angles.append(rig.emulator.state[[2, 4]])

        rig.cycle = cycle  # type: ignore[method-assign]
        ages = []
        for _ in range(10):  # one period per call, the leg swinging under a constant push
            rig.link.command(0.3, -0.2, rig.now)
            true_angles.clear()
            reading = rig.period(age)
            assert len(true_angles) == rig._cycles_per_period
            errors = [np.max(np.abs(reading.x[[2, 4]] - angles)) for angles in true_angles]
            assert min(errors) < 2e-3  # the encoder's resolution
            ages.append(len(true_angles) - 1 - int(np.argmin(errors)))
        assert ages == [age] * 10
        assert abs(rig.emulator.state[4] - 2.3) > 0.2  # the knee really moved: every age was measurable
        with pytest.raises(ValueError, match="reading_age_cycles"):
            rig.period(rig._cycles_per_period)
