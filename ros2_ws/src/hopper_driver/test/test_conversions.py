"""Unit conversions of the robot constants in the CAN spec, checked with numbers worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.robot import REAL
from hopper_driver import conversions as cv


def test_default_torque_limit_is_the_papers_real_robot_limit() -> None:
    motor = cv.MotorModel()
    assert motor.current_limit == pytest.approx(9.0)  # 0.675 / (0.025 * 3)
    assert motor.max_torque == pytest.approx(0.675) == pytest.approx(REAL.max_torque)
    # the prototype's kt 0.018 N m/A gives 0.018 * 3 * 9 = 0.486 N m at the same current clamp
    assert cv.MotorModel(kt=0.018, current_limit=9.0).max_torque == pytest.approx(0.486)


def test_torque_to_current_clamps_at_the_current_limit() -> None:
    motor = cv.MotorModel()
    np.testing.assert_allclose(motor.torque_to_current([0.675, -0.3]), [9.0, -4.0])
    np.testing.assert_allclose(motor.torque_to_current([5.0, -5.0]), [9.0, -9.0])
    np.testing.assert_allclose(motor.current_to_torque([4.0, -9.0]), [0.3, -0.675])
    with pytest.raises(ValueError, match="not finite"):
        motor.torque_to_current([np.nan, 0.0])
    with pytest.raises(ValueError, match="kt must be a positive number"):
        cv.MotorModel(kt=0.0)


def test_motor_revolutions_to_joint_angles() -> None:
    # 1.5 rev * 2 pi / 3 = pi; 0.75 rev -> pi / 2
    np.testing.assert_allclose(cv.Calibration().motor_revs_to_joint([1.5, 0.75]), [np.pi, np.pi / 2])
    calibration = cv.Calibration(joint_offsets=(0.1, -0.2))
    np.testing.assert_allclose(calibration.motor_revs_to_joint([1.5, 0.75]), [np.pi - 0.1, np.pi / 2 + 0.2])
    np.testing.assert_allclose(calibration.joint_to_motor_revs([np.pi - 0.1, np.pi / 2 + 0.2]), [1.5, 0.75])


def test_krpm_to_joint_rate() -> None:
    # 1 krpm = 1000 * 2 pi / 60 rad/s at the motor = 104.7198 rad/s, / 3 = 34.9066 rad/s
    np.testing.assert_allclose(cv.krpm_to_joint_rate([1.0, -0.5]), [34.906585, -17.4532925], rtol=1e-7)
    np.testing.assert_allclose(cv.joint_rate_to_krpm(cv.krpm_to_joint_rate([2.5, 0.1])), [2.5, 0.1])


def test_optoforce_counts_to_newtons() -> None:
    np.testing.assert_allclose(cv.counts_to_newtons([16037, 1000, -16037]), [40.0, 2.494232, -40.0], rtol=1e-6)
    np.testing.assert_array_equal(cv.newtons_to_counts([40.0, 2.494232, 1e6]), [16037, 1000, 32767])


def test_adc_volts_to_rail_height() -> None:
    # h = 1.0701 - 0.017 - 1.0276 V: 0 V -> 1.0531 m, 0.5 V -> 0.5393 m
    calibration = cv.Calibration()
    np.testing.assert_allclose(calibration.volts_to_height([0.0, 0.5]), [1.0531, 0.5393])
    np.testing.assert_allclose(calibration.height_to_volts(0.5393), 0.5)
    with pytest.raises(ValueError, match="height_slope"):
        cv.Calibration(height_slope=0.0)
    with pytest.raises(ValueError, match="joint_offsets"):
        cv.Calibration(joint_offsets=(0.0, float("inf")))
