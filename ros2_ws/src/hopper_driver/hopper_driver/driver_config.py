"""The driver's configuration and modes: every field of :class:`DriverConfig` is a parameter of
``driver_node`` of the same name (see :mod:`hopper_driver.driver_node`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from enum import Enum
from typing import Any, Mapping

from hopper_common.robot import HIP_LIMITS, KNEE_LIMITS, REAL, robot_parameters
from hopper_common.state import CONTROL_PERIOD_S

from . import protocol as p
from .conversions import MotorModel


class Mode(str, Enum):
    OFF = "off"
    STARTING = "starting"
    ACTIVE = "active"
    SAFE = "safe"
    ESTOP = "estop"
    SHUTDOWN = "shutdown"


@dataclass(frozen=True)
class DriverConfig:
    """Everything the driver can be told; ``from_mapping`` reads the flat YAML/ROS parameter form."""

    kt: float = MotorModel.kt
    gear: float = MotorModel.gear
    current_limit: float = MotorModel.current_limit
    torque_limit: float = REAL.max_torque  # N m, commands are clamped to +-this
    height_adc_channel: str = "a"  # the ADC input ("a" or "b") the rail height sensor is wired to
    contact_force_threshold: float = REAL.contact_force_threshold  # N
    control_period_s: float = CONTROL_PERIOD_S
    can_receive_timeout_ms: int = 100
    optoforce_rate_hz: float = 333.0  # 1 kHz with the board's 1 kHz streams fills ~87 % of the bus
    optoforce_filter_hz: float = 150.0
    zero_optoforce_on_start: bool = True  # the foot must be unloaded at start-up
    hip_limits: tuple[float, float] = HIP_LIMITS  # rad
    knee_limits: tuple[float, float] = KNEE_LIMITS  # rad
    # At a joint limit: "trip" latches safe mode (zero torque: a hopper then folds onto its knee);
    # "clamp" zeroes the joint's outward torque at each 1 kHz position frame and latches only
    # hard_limit_margin beyond the limit, short of the mechanical stops.
    joint_limit_action: str = "trip"
    hard_limit_margin: float = 0.1  # rad, "clamp" only
    joint_velocity_limit: float = 350.0  # rad/s (the knee passes 200 rad/s in flight)
    safe_damping: float = 0.0  # N m s/rad applied in safe mode after a limit violation
    watchdog_periods: int = 3  # control periods without a fresh command -> zero current
    startup_timeout_s: float = 0.5
    stale_timeout_s: float = 0.005  # board streams (1 kHz): older frames are a stream stall
    optoforce_stale_timeout_s: float = 0.008  # 2.7 periods at 333 Hz
    max_bad_optoforce_packets: int = 3  # consecutive broken packets -> fault
    optoforce_stuck_packets: int = 4  # packets with a frozen sample counter -> fault (12 ms at 333 Hz)
    encoder_stuck_time_s: float = 0.008  # position frozen this long while the velocity says it moves
    encoder_stuck_min_rate: float = 3.0  # rad/s
    adc_stuck_travel_m: float = 0.003  # ADC frozen while the model puts the base this far away (adc_stuck.py)
    check_adc_stuck: bool = True  # off when the base is clamped (calibration): no free fall then
    error_frame_limit: int = 3  # CAN error frames within error_frame_window_s -> fault
    error_frame_window_s: float = 0.1
    robot: str = "real"  # hopper_common parameter set: leg lengths for the stance kinematics
    height_noise_m: float = 0.0006  # ADC height noise (1 sigma) seen by the height filter
    flight_accel_noise: float = 2.0  # m/s^2, deviation from free fall in flight
    stance_accel_noise: float = 40.0  # m/s^2, the base acceleration is not modelled in stance
    kinematic_rate_noise: float = 0.03  # m/s, h_dot from the joint rates with the foot on the floor
    joint_rate_window_s: float = 0.004  # the board's velocity frames difference the encoder over this span
    # Posture hold between runs (driver_core.hold_posture): a joint PD, gentle enough to hold the leg
    # against gravity and an operator's hand, never a run's torques.
    hold_kp: float = 1.0  # N m/rad
    hold_kd: float = 0.02  # N m s/rad
    hold_torque_limit: float = 0.3  # N m, and at most torque_limit

    def __post_init__(self) -> None:
        positive = (
            "kt", "gear", "current_limit", "torque_limit", "control_period_s", "startup_timeout_s",
            "stale_timeout_s", "optoforce_stale_timeout_s", "joint_velocity_limit", "error_frame_window_s",
            "encoder_stuck_time_s", "height_noise_m", "flight_accel_noise", "stance_accel_noise",
            "kinematic_rate_noise", "adc_stuck_travel_m", "joint_rate_window_s", "hold_kp", "hold_torque_limit",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"driver parameter {name} must be a positive number, not {value!r}")
        for name in ("watchdog_periods", "max_bad_optoforce_packets", "optoforce_stuck_packets", "error_frame_limit"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"driver parameter {name} must be an integer >= 1, not {value!r}")
        if not (isinstance(self.can_receive_timeout_ms, int) and 0 <= self.can_receive_timeout_ms < 2**31):
            raise ValueError(f"driver parameter can_receive_timeout_ms must be an integer >= 0, not {self.can_receive_timeout_ms!r}")
        robot_parameters(self.robot)  # raises naming the valid sets
        if self.height_adc_channel not in ("a", "b"):
            raise ValueError(f"driver parameter height_adc_channel must be 'a' or 'b', not {self.height_adc_channel!r}")
        if self.joint_limit_action not in ("trip", "clamp"):
            raise ValueError(f"driver parameter joint_limit_action must be 'trip' or 'clamp', not {self.joint_limit_action!r}")
        if not (math.isfinite(self.hard_limit_margin) and self.hard_limit_margin >= 0):
            raise ValueError(f"driver parameter hard_limit_margin must be >= 0 [rad], not {self.hard_limit_margin!r}")
        for name in ("hip_limits", "knee_limits"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 2 or not value[0] < value[1]:
                raise ValueError(f"driver parameter {name} must be [lower, upper] with lower < upper, not {value!r}")
            object.__setattr__(self, name, value)
        if self.safe_damping < 0 or self.contact_force_threshold < 0 or not (math.isfinite(self.hold_kd) and self.hold_kd >= 0):
            raise ValueError("driver parameters safe_damping, contact_force_threshold and hold_kd must be >= 0")
        if self.hold_torque_limit > self.torque_limit:
            raise ValueError(f"driver parameter hold_torque_limit {self.hold_torque_limit} N m exceeds torque_limit "
                             f"{self.torque_limit} N m")
        if self.torque_limit > self.motor.max_torque + 1e-12:
            raise ValueError(
                f"driver parameter torque_limit {self.torque_limit} N m exceeds what the board can give, "
                f"kt * gear * current_limit = {self.motor.max_torque:.4g} N m"
            )
        # Both raise a ProtocolError naming the valid choices.
        p.sample_rate_code(self.optoforce_rate_hz)
        p.filter_code(self.optoforce_filter_hz)

    @property
    def contact_flag_lag_s(self) -> float:
        """How long the contact flag may lag the foot: one OptoForce period plus two time constants
        of its filter (the filtered force of a landing or leaving foot crosses the threshold within
        them). 5.1 ms at 333 Hz / 150 Hz; the emulated robot's largest lag measured is 5 ms."""
        cutoff = self.optoforce_config.filter_hz
        return 1.0 / self.optoforce_rate_hz + (2.0 / (2.0 * math.pi * cutoff) if cutoff > 0 else 0.0)

    @property
    def motor(self) -> MotorModel:
        return MotorModel(kt=self.kt, gear=self.gear, current_limit=self.current_limit)

    @property
    def optoforce_config(self) -> p.OptoForceConfig:
        return p.OptoForceConfig(
            sample_rate_code=p.sample_rate_code(self.optoforce_rate_hz),
            filter_code=p.filter_code(self.optoforce_filter_hz),
            zero=p.OPTOFORCE_ZERO_NOW if self.zero_optoforce_on_start else p.OPTOFORCE_UNZERO,
        )

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], source: str = "driver parameters") -> "DriverConfig":
        """A config from flat key/value pairs; unknown keys and wrong types name the key and source."""
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f"{source}: unknown driver parameter(s) {unknown}; known: {sorted(known)}")
        converted: dict[str, Any] = {}
        defaults = cls()
        for name, value in values.items():
            default = getattr(defaults, name)
            try:
                if isinstance(default, bool):
                    if not isinstance(value, bool):
                        raise TypeError("expected true or false")
                    converted[name] = value
                elif isinstance(default, int):
                    if isinstance(value, bool) or int(value) != value:
                        raise TypeError("expected an integer")
                    converted[name] = int(value)
                elif isinstance(default, float):
                    converted[name] = float(value)
                elif isinstance(default, tuple):
                    converted[name] = tuple(float(v) for v in value)
                else:
                    converted[name] = str(value)
            except (TypeError, ValueError) as error:
                raise ValueError(f"{source}: {name} = {value!r} is invalid ({error})") from None
        try:
            return replace(defaults, **converted)
        except ValueError as error:
            raise ValueError(f"{source}: {error}") from None

