"""Units of the bus <-> units of the hopper state, per the robot constants of the CAN spec.

Motor 1 drives the hip, motor 2 the knee, both through a gear of 3:
  joint angle [rad]  = motor revolutions * 2 pi / gear - calibration offset
  joint rate [rad/s] = krpm * 1000 * 2 pi / 60 / gear
  joint torque [N m] = kt * gear * Iq, with Iq clamped to the board's current limit
The default limit is the paper's real-robot torque limit (``hopper_common.robot.REAL.max_torque``,
0.675 N m = kt 0.025 N m/A x gear 3 x 9 A). Rail height from the ADC: h = 1.0701 - 0.017 - 1.0276 V
(calibrate per robot). Foot force: counts / 16037 x 40 N.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hopper_common.robot import REAL

from .protocol import OPTOFORCE_COUNTS_PER_FULL_SCALE, OPTOFORCE_FULL_SCALE_N

FloatArray = NDArray[np.float64]

TWO_PI: Final = 2.0 * np.pi
DEFAULT_KT: Final = 0.025  # N m / A, the paper's value (the prototype's scripts used 0.018)
DEFAULT_GEAR: Final = 3.0
DEFAULT_HEIGHT_INTERCEPT: Final = 1.0701 - 0.017  # m
DEFAULT_HEIGHT_SLOPE: Final = -1.0276  # m / V


@dataclass(frozen=True)
class MotorModel:
    """Torque <-> Iq through kt and the gear, clamped at the board's current limit."""

    kt: float = DEFAULT_KT
    gear: float = DEFAULT_GEAR
    current_limit: float = REAL.max_torque / (DEFAULT_KT * DEFAULT_GEAR)  # 9 A

    def __post_init__(self) -> None:
        for name in ("kt", "gear", "current_limit"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"motor model {name} must be a positive number, not {value!r}")

    @property
    def max_torque(self) -> float:
        """Joint torque at the current limit [N m]."""
        return self.kt * self.gear * self.current_limit

    def torque_to_current(self, torque: ArrayLike) -> FloatArray:
        """Iq references [A] for joint torques, clamped to +-current_limit (NaN raises)."""
        tau = np.asarray(torque, dtype=float)
        if not np.all(np.isfinite(tau)):
            raise ValueError(f"torque command {tau} is not finite")
        return np.clip(tau / (self.kt * self.gear), -self.current_limit, self.current_limit)

    def current_to_torque(self, current: ArrayLike) -> FloatArray:
        return np.asarray(current, dtype=float) * (self.kt * self.gear)


def krpm_to_joint_rate(krpm: ArrayLike, gear: float = DEFAULT_GEAR) -> FloatArray:
    """Joint rates [rad/s] from motor speeds in thousands of rpm."""
    return np.asarray(krpm, dtype=float) * (1000.0 * TWO_PI / 60.0 / gear)


def joint_rate_to_krpm(rate: ArrayLike, gear: float = DEFAULT_GEAR) -> FloatArray:
    return np.asarray(rate, dtype=float) / (1000.0 * TWO_PI / 60.0 / gear)


def counts_to_newtons(counts: ArrayLike) -> FloatArray:
    return np.asarray(counts, dtype=float) * (OPTOFORCE_FULL_SCALE_N / OPTOFORCE_COUNTS_PER_FULL_SCALE)


def newtons_to_counts(force: ArrayLike) -> NDArray[np.int64]:
    """Nearest int16 counts of a force; saturates at the int16 range as the sensor's ADC would."""
    counts = np.rint(np.asarray(force, dtype=float) * (OPTOFORCE_COUNTS_PER_FULL_SCALE / OPTOFORCE_FULL_SCALE_N))
    return np.clip(counts, -32768, 32767).astype(np.int64)


@dataclass(frozen=True)
class Calibration:
    """Per-robot constants found by ``calibrate``: encoder zero offsets and the height sensor line.

    ``joint_offsets`` (hip, knee) [rad] are subtracted from the geared motor angle; they hold only
    until the board resets (the encoder zero is where the motor was at board reset).
    """

    joint_offsets: tuple[float, float] = (0.0, 0.0)
    height_intercept: float = DEFAULT_HEIGHT_INTERCEPT  # m at 0 V
    height_slope: float = DEFAULT_HEIGHT_SLOPE  # m / V
    offsets_calibrated: bool = field(default=False)

    def __post_init__(self) -> None:
        offsets = tuple(float(v) for v in self.joint_offsets)
        if len(offsets) != 2 or not all(np.isfinite(offsets)):
            raise ValueError(f"calibration joint_offsets must be two finite numbers (hip, knee), not {self.joint_offsets!r}")
        object.__setattr__(self, "joint_offsets", offsets)
        if not np.isfinite(self.height_slope) or self.height_slope == 0.0:
            raise ValueError(f"calibration height_slope must be finite and non-zero, not {self.height_slope!r}")
        if not np.isfinite(self.height_intercept):
            raise ValueError(f"calibration height_intercept must be finite, not {self.height_intercept!r}")

    def motor_revs_to_joint(self, revs: ArrayLike, gear: float = DEFAULT_GEAR) -> FloatArray:
        """(hip, knee) angles [rad] from (motor 1, motor 2) revolutions since board reset."""
        return np.asarray(revs, dtype=float) * (TWO_PI / gear) - np.asarray(self.joint_offsets)

    def joint_to_motor_revs(self, angles: ArrayLike, gear: float = DEFAULT_GEAR) -> FloatArray:
        return (np.asarray(angles, dtype=float) + np.asarray(self.joint_offsets)) * (gear / TWO_PI)

    def volts_to_height(self, volts: ArrayLike) -> FloatArray:
        return self.height_intercept + self.height_slope * np.asarray(volts, dtype=float)

    def height_to_volts(self, height: ArrayLike) -> FloatArray:
        return (np.asarray(height, dtype=float) - self.height_intercept) / self.height_slope

    def with_offsets(self, offsets: ArrayLike) -> "Calibration":
        hip, knee = (float(v) for v in np.asarray(offsets, dtype=float).reshape(2))
        return Calibration(
            joint_offsets=(hip, knee),
            height_intercept=self.height_intercept,
            height_slope=self.height_slope,
            offsets_calibrated=True,
        )
