"""The emulated robot's physical side: its configuration, its body (hopper_sim's PyBullet simulator
advanced one 1 ms substep per board cycle) and the mechanical joint stops the simulator lacks.

The stops are stiff one-sided springs with a little damping, so the ``calibrate`` routine can find them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from hopper_common.robot import RobotParameters, robot_parameters
from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT
from hopper_driver.conversions import DEFAULT_GEAR, DEFAULT_HEIGHT_INTERCEPT, DEFAULT_HEIGHT_SLOPE, FloatArray, MotorModel
from hopper_sim.simulator import HopperSimulator


@dataclass(frozen=True)
class EmulatorConfig:
    robot: str = "real"
    physics_substep_s: float = 0.001  # one board cycle = one physics substep
    seed: int = 0
    kt: float = MotorModel.kt
    gear: float = DEFAULT_GEAR
    current_limit: float = MotorModel.current_limit
    encoder_counts_per_rev: int = 5000
    velocity_window: int = 4  # board cycles over which encoder counts are differenced
    index_phase: tuple[float, float] = (0.37, 0.81)  # motor-rev fraction of each encoder's index mark
    motor_ready_delay_s: float = 0.004  # enable -> ready (the board aligns the motor)
    height_intercept: float = DEFAULT_HEIGHT_INTERCEPT  # the sensor's true line, m at 0 V
    height_slope: float = DEFAULT_HEIGHT_SLOPE  # m / V
    height_adc_channel: str = "a"
    adc_bits: int = 12
    adc_full_scale_v: float = 3.3
    adc_noise_v: float = 0.0004
    idle_adc_v: float = 1.65  # the other, unconnected input
    current_noise_a: float = 0.01
    force_noise_n: float = 0.01
    hip_stops: tuple[float, float] = (-1.0, 2.8)  # mechanical stops [rad]
    knee_stops: tuple[float, float] = (-0.5, 3.0)
    stop_stiffness: float = 50.0  # N m / rad
    stop_damping: float = 0.02  # N m s / rad (explicit: keep dt * d / I well below 2)
    reset_silence_s: float = 0.003  # a resetting board is silent this long
    # The torque, reference and host-frame logs hold at most history_s / (board cycle) entries each
    # (the torque log, one per cycle: the last history_s). At 200 000 entries they grew a soaking
    # driver_node by 11 MB in the minute after its first.
    history_s: float = 2.0
    # The emulated robot's hidden truths, never told to the learning side: its joint damping
    # [N m s / rad] (hip, knee; None: the parameter set's) and the motors' true torque constant
    # relative to the kt the driver assumes (torque = torque_scale * kt * gear * Iq).
    joint_damping: tuple[float, float] | None = None
    torque_scale: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.torque_scale) and 0.5 <= self.torque_scale <= 2.0):
            raise ValueError(f"emulator torque_scale must be in [0.5, 2], not {self.torque_scale!r}")
        if self.joint_damping is not None:
            robot_parameters(self.robot).with_overrides({"joint_damping": self.joint_damping})  # raises naming the value
        if self.height_adc_channel not in ("a", "b"):
            raise ValueError(f"emulator height_adc_channel must be 'a' or 'b', not {self.height_adc_channel!r}")
        if not self.history_s > 0:
            raise ValueError(f"emulator history_s must be > 0, not {self.history_s!r}")
        if self.encoder_counts_per_rev < 1 or self.velocity_window < 1:
            raise ValueError("emulator encoder_counts_per_rev and velocity_window must be >= 1")
        for name in ("hip_stops", "knee_stops"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"emulator {name} must be [lower, upper] with lower < upper, not {(lo, hi)}")


def emulated_robot(config: EmulatorConfig) -> RobotParameters:
    """The physical robot the emulator simulates: its parameter set with the hidden true damping."""
    robot = robot_parameters(config.robot)
    if config.joint_damping is None:
        return robot
    return robot.with_overrides({"joint_damping": config.joint_damping, "damping_source": "known"})


class SimulatorPhysics:
    """The simulator advanced by single physics substeps: one board cycle is one substep."""

    def __init__(self, sim: HopperSimulator) -> None:
        if sim.config.substeps_per_step != 1:
            raise ValueError(
                "the emulated board advances the physics one substep per cycle: build its simulator with "
                f"SimConfig(substeps_per_step=1), not substeps_per_step={sim.config.substeps_per_step!r}")
        self.sim = sim
        self.dt = sim.config.substep_s

    def advance(self, torque: FloatArray) -> None:
        self.sim.step(torque)

    @property
    def state(self) -> FloatArray:
        return self.sim.state

    @property
    def foot_force(self) -> float:
        return self.sim.foot_force

    def reset(self, state: Sequence[float]) -> None:
        self.sim.reset(state)


def mechanical_stop_torque(x: FloatArray, cfg: EmulatorConfig) -> FloatArray:
    """Hip and knee torque [N m] of the joint stops in state ``x``: zero between them, a spring pushing back beyond."""
    torque = np.zeros(2)
    for i, (q, v, (lo, hi)) in enumerate(((x[PHI_H], x[PHI_H_DOT], cfg.hip_stops), (x[PHI_K], x[PHI_K_DOT], cfg.knee_stops))):
        if q < lo:
            torque[i] = max(0.0, cfg.stop_stiffness * (lo - q) - cfg.stop_damping * v)
        elif q > hi:
            torque[i] = min(0.0, -cfg.stop_stiffness * (q - hi) - cfg.stop_damping * v)
    return torque
