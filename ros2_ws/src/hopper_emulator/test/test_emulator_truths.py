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
