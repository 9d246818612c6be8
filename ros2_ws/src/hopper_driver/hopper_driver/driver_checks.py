"""The driver core's checks over the state it keeps: streams gone stale, joints beyond their limits,
the start-up's conditions, a frozen velocity stream; and the diagnostics it reports.

:class:`DriverChecks` is a mixin of :class:`hopper_driver.driver_core.DriverCore`, which owns the state
read here (set up in its constructor) and :meth:`~hopper_driver.driver_core.DriverCore._fault`, through
which every failed check latches safe mode. Pure: no bus, no thread, no rclpy.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import can
import numpy as np

from . import protocol as p
from .conversions import Calibration, FloatArray, krpm_to_joint_rate
from .driver_config import DriverConfig, Mode

STREAMS = ("status", "position", "velocity", "adc", "optoforce")
JOINTS = ("hip", "knee")


@dataclass(frozen=True)
class HopperReading:
    """One assembled state: x in the :mod:`hopper_common.state` order and the foot force [N]."""

    x: FloatArray
    foot_force: float
    oldest_frame_time: float  # arrival time of the oldest frame that went into x [s]
    newest_frame_time: float
    applied_torque: FloatArray  # (hip, knee) torque of the last current references sent [N m]


@dataclass(frozen=True)
class Diagnostics:
    level: int  # 0 OK, 1 WARN, 2 ERROR (diagnostic_msgs/DiagnosticStatus levels)
    message: str
    values: dict[str, str] = field(default_factory=dict)


class DriverChecks:
    """What :class:`~hopper_driver.driver_core.DriverCore` checks on every frame and tick.

    DriverCore provides the state annotated here and ``_fault``, ``_send_currents``, ``command_fresh``
    and ``applied_torque``.
    """

    config: DriverConfig
    calibration: Calibration
    mode: Mode
    reason: str
    faults: list[str]
    frames_received: int
    frames_rejected: int
    max_position_gap_s: float
    _arrival: dict[str, float]
    _status: p.Status | None
    _position: FloatArray
    _velocity: FloatArray
    _hold: FloatArray | None
    _encoder_zero_lost: bool
    _started_at: float
    _bad_packets: int
    _last_packet_error: str
    _opto_counter: int | None
    _opto_counter_repeats: int
    _velocity_changed_at: float
    _recent_positions: deque[tuple[float, FloatArray]]

    def diagnostics(self, now: float) -> Diagnostics:
        values = {
            "mode": self.mode.value,
            "reason": self.reason,
            "faults": " | ".join(self.faults),
            "command_fresh": str(self.command_fresh(now)),
            "holding_posture": "no" if self._hold is None else f"hip {self._hold[0]:.3f} knee {self._hold[1]:.3f} rad",
            "applied_torque": f"{self.applied_torque[0]:.4f} {self.applied_torque[1]:.4f}",
            "calibrated": str(self.calibration.offsets_calibrated),
            "encoder_zero_lost": str(self._encoder_zero_lost),
            "frames_received": str(self.frames_received),
            "frames_rejected": str(self.frames_rejected),
            "max_position_gap_ms": f"{self.max_position_gap_s * 1e3:.2f}",
        }
        for name in STREAMS:
            age = now - self._arrival[name]
            values[f"{name}_age_ms"] = f"{age * 1e3:.2f}" if math.isfinite(age) else "never"
        if self._status is not None:
            values["board_status"] = f"0x{self._status.to_byte():02X} ({self._status.error_text})"
        if self.mode == Mode.ACTIVE:
            if self._hold is not None:
                return Diagnostics(0, "active, holding the start posture (commands wait)", values)
            if not self.command_fresh(now):
                return Diagnostics(1, "active, no fresh command: zero torque (watchdog)", values)
            if not self.calibration.offsets_calibrated:
                return Diagnostics(1, "active with uncalibrated encoder offsets", values)
            return Diagnostics(0, "active", values)
        if self.mode in (Mode.SAFE, Mode.ESTOP):
            return Diagnostics(2, f"{self.mode.value}: {self.reason}", values)
        return Diagnostics(1, f"{self.mode.value}: {self.reason}", values)

    def _stale_streams(self, now: float) -> dict[str, str]:
        arrival = self._arrival
        oldest = min(arrival["status"], arrival["position"], arrival["velocity"], arrival["adc"])
        if now - oldest <= self.config.stale_timeout_s and now - arrival["optoforce"] <= self.config.optoforce_stale_timeout_s:
            return {}  # the common case, without building any message
        stale = {}
        for name in STREAMS:
            limit = self.config.optoforce_stale_timeout_s if name == "optoforce" else self.config.stale_timeout_s
            age = now - self._arrival[name]
            if age > limit:
                what = "OptoForce packets" if name == "optoforce" else f"{name} frames"
                stale[name] = (
                    f"{what} stale: none for {age * 1e3:.1f} ms (limit {limit * 1e3:.1f} ms)"
                    if math.isfinite(age) else f"no {what} received"
                )
                if name == "optoforce":
                    stale[name] += self._optoforce_trouble()
        return stale

    def _optoforce_trouble(self) -> str:
        """Why the OptoForce went quiet, when its packets told (appended to the stale message)."""
        if self._bad_packets:
            return f"; {self._bad_packets} bad packets in a row (last: {self._last_packet_error})"
        if self._opto_counter_repeats:
            return (f"; OptoForce stuck: sample counter frozen at {self._opto_counter} "
                    f"for {self._opto_counter_repeats} packets")
        return ""

    def _widened_limits(self, margin: float) -> tuple[tuple[float, float], tuple[float, float]]:
        return tuple((lo - margin, hi + margin) for lo, hi in (self.config.hip_limits, self.config.knee_limits))  # type: ignore[return-value]

    def outward_clamped(self, torque: np.ndarray) -> np.ndarray:
        """``torque`` with the outward part of each joint past its limit zeroed (``joint_limit_action:
        clamp``; unchanged under "trip" and without calibrated offsets)."""
        if self.config.joint_limit_action != "clamp" or not self.calibration.offsets_calibrated:
            return torque
        angles = self.calibration.motor_revs_to_joint(self._position, self.config.gear)
        out = np.array(torque, dtype=float)
        for i, (lo, hi) in enumerate((self.config.hip_limits, self.config.knee_limits)):
            if (angles[i] < lo and out[i] < 0) or (angles[i] > hi and out[i] > 0):
                out[i] = 0.0
        return out

    def _limit_violations(self, torque: np.ndarray | None = None) -> list[str]:
        """Joint angles beyond their limits while ``torque`` (default: the torque on the motors) pushes
        them further out, and joint rates beyond theirs.

        The angle limits keep a controller from driving a joint into its mechanical stop. A joint
        that came to rest beyond a limit under zero torque (the leg folding after a controller
        stopped) is no fault of the commands: it must not latch safe mode and lock out the next
        controller, whose torque back inside is what brings the joint home."""
        if torque is None:
            torque = self.applied_torque
        angles = self.calibration.motor_revs_to_joint(self._position, self.config.gear)
        rates = krpm_to_joint_rate(self._velocity, self.config.gear)
        problems = []
        # "clamp": the driver itself keeps outward torque off a joint past its limit (outward_clamped), so
        # only a joint carried hard_limit_margin further still latches.
        margin = self.config.hard_limit_margin if self.config.joint_limit_action == "clamp" else 0.0
        for i, (name, (lo, hi)) in enumerate(zip(JOINTS, self._widened_limits(margin))):
            # Without calibrated offsets the angles are relative to the board-reset pose: no limits.
            outward = (angles[i] < lo and torque[i] < 0) or (angles[i] > hi and torque[i] > 0)
            if self.calibration.offsets_calibrated and outward:
                problems.append(f"{name} angle {angles[i]:.3f} rad outside limits [{lo:.3f}, {hi:.3f}] "
                                f"with {torque[i]:+.3f} N m pushing it further out")
            if abs(rates[i]) > self.config.joint_velocity_limit:
                problems.append(f"{name} rate {rates[i]:.1f} rad/s beyond limit {self.config.joint_velocity_limit:.1f}")
        return problems

    def _check(self, now: float) -> list[can.Message]:
        if self.mode == Mode.STARTING:
            return self._check_startup(now)
        if self.mode != Mode.ACTIVE:
            return []
        stale = self._stale_streams(now)
        if stale:
            # Every board stream at once is the board (or the bus), whether the OptoForce's packets have
            # outlived their own, longer timeout yet or not: which one a tick sees first is timing.
            if len(stale.keys() - {"optoforce"}) >= 4:
                return self._fault("board stopped streaming: " + "; ".join(stale.values()), now)
            return self._fault("; ".join(stale.values()), now)
        return []

    def _check_startup(self, now: float) -> list[can.Message]:
        missing = []
        status = self._status
        if status is None or not math.isfinite(self._arrival["status"]):
            missing.append("no status frame")
        else:
            if status.error_code:
                missing.append(f"board reports error {status.error_code} ({status.error_text})")
            for flag, text in ((status.system_enabled, "system not enabled"),
                               (status.motor1_enabled and status.motor1_ready, "motor 1 not ready"),
                               (status.motor2_enabled and status.motor2_ready, "motor 2 not ready")):
                if not flag:
                    missing.append(text)
        stale = self._stale_streams(now)
        missing.extend(text for name, text in stale.items() if name != "status")
        if not missing:
            problems = self._limit_violations()
            if problems:
                return self._startup_failed("; ".join(problems), now)
            self.mode = Mode.ACTIVE
            self.reason = "running"
            return self._send_currents(np.zeros(2))
        if now - self._started_at > self.config.startup_timeout_s:
            return self._startup_failed("; ".join(missing), now)
        return []

    def _startup_failed(self, why: str, now: float) -> list[can.Message]:
        return self._fault(f"start-up failed after {(now - self._started_at) * 1e3:.0f} ms: {why}", now)

    def _check_velocity_stuck(self, now: float) -> list[can.Message]:
        """Velocity frames frozen while the encoder moves faster than the frozen value says.

        Run when a velocity frame arrives: the board computes it from the same encoder counts as
        the position frame just before it, so a real change of motion shows in both at once.
        """
        window = self.config.encoder_stuck_time_s
        revs = self._position
        frozen_for = now - self._velocity_changed_at
        if frozen_for < window:
            return []
        # Encoder rate over the last window (velocity frozen all along it).
        t0, revs0 = next(((t, r) for t, r in self._recent_positions if t >= now - window - 1e-9), (now, revs))
        if now - t0 < 0.5 * window:
            return []
        gear = self.config.gear
        moved = (revs - revs0) * (2 * math.pi / gear) / (now - t0)
        reported = krpm_to_joint_rate(self._velocity, gear)
        for i in np.flatnonzero(np.abs(moved - reported) >= self.config.encoder_stuck_min_rate):
            return self._fault(
                f"velocity of motor {i + 1} ({JOINTS[i]}) stuck at {reported[i]:.2f} rad/s for {frozen_for * 1e3:.1f} ms "
                f"while its encoder moved at {moved[i]:.2f} rad/s", now)
        return []
