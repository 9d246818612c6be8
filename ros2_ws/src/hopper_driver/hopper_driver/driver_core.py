"""The hopper driver as a pure state machine over CAN frames and an explicit clock.

The core owns no bus and no thread: every input (:meth:`DriverCore.on_frame`,
:meth:`DriverCore.command`, :meth:`DriverCore.tick`, ...) takes the current time ``now`` [s] and
returns the frames to put on the bus right away. :class:`hopper_driver.can_link.CanLink` binds it
to a python-can bus; tests drive it in lockstep with the emulated robot.

Life cycle: ``OFF`` -> :meth:`start` sends the reference start-up (enable system, send all, enable
motor 1, enable motor 2, CAN receive timeout; OptoForce configured and zeroed) -> ``STARTING`` until
the board reports both motors ready and every stream (status, position, velocity, ADC, OptoForce)
delivers -> ``ACTIVE``: commands become current references. Any fault latches ``SAFE`` (zero torque,
or light damping when only a limit was crossed) with a reason string until :meth:`rearm`; the
e-stop latches ``ESTOP``. :meth:`shutdown` zeroes the currents and disables the system.

Posture hold (the robot's reset between runs, which a simulator does by itself): in ``ACTIVE``,
:meth:`hold_posture` drives the joints to given angles with a joint PD of its own, its torque
bounded by ``hold_torque_limit``, and ignores torque commands until :meth:`release_posture`; the
operator places the base at the run's start height meanwhile. A fault, the e-stop and the watchdog
rules are unchanged (SAFE/ESTOP never hold), and a re-arm does not resume a hold. The rail-ADC
stuck check, which reads a still base in the air as a frozen sensor, waits while the base is held.

The checks (stale streams, joint limits, the start-up, a frozen velocity) and the diagnostics are
:class:`hopper_driver.driver_checks.DriverChecks`'s, over the state this class keeps.

The assembled state is the paper's 7-D x = (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c) in the
order of :mod:`hopper_common.state`, plus the foot force, from the freshest frame of each stream.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Iterable

import can
import numpy as np

from hopper_common.robot import robot_parameters
from hopper_common.state import CONTACT, H_DOT, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, STATE_DIM, H

from . import protocol as p
from .adc_stuck import AdcStuckCheck
from .conversions import Calibration, FloatArray, counts_to_newtons, krpm_to_joint_rate
from .driver_checks import JOINTS, STREAMS, Diagnostics, DriverChecks, HopperReading
from .driver_config import DriverConfig, Mode
from .height_filter import HeightFilter

# HopperReading, Diagnostics and the stream names are driver_checks', imported from here too.
__all__ = ["JOINTS", "NEWTONS_PER_COUNT", "STREAMS", "Calibration", "Diagnostics", "DriverConfig", "DriverCore",
           "HeightFilter", "HopperReading", "Mode", "frames_summary"]

NEWTONS_PER_COUNT = float(counts_to_newtons(1.0))


class DriverCore(DriverChecks):
    """The driver's state machine; see the module docstring."""

    def __init__(self, config: DriverConfig | None = None, calibration: Calibration | None = None) -> None:
        self.config = config if config is not None else DriverConfig()
        self.calibration = calibration if calibration is not None else Calibration()
        self._motor = self.config.motor
        self.mode = Mode.OFF
        self.reason = "not started"
        self.faults: list[str] = []  # every fault since the last re-arm, first = root cause
        self._damp_in_safe = False
        self._encoder_zero_lost = False
        self._started_at = -math.inf
        self._arrival: dict[str, float] = {name: -math.inf for name in STREAMS}
        self._status: p.Status | None = None
        self._position = np.zeros(2)
        self._velocity = np.zeros(2)
        self._measured_current = np.zeros(2)
        self._adc = np.zeros(2)
        self._force_counts = np.zeros(3)
        self._optoforce_status = 0
        self._opto = p.OptoForceDataAssembler()
        self._bad_packets = 0
        self._last_packet_error = ""
        self._opto_counter: int | None = None
        self._opto_counter_repeats = 0
        self._height_filter = HeightFilter(self.config, robot_parameters(self.config.robot))
        self._adc_stuck = AdcStuckCheck(self.config.adc_stuck_travel_m, self.config.contact_flag_lag_s,
                                        height_noise_m=self.config.height_noise_m)
        self._position_changed_at = np.full(2, -math.inf)
        self._velocity_changed_at = -math.inf
        self._recent_positions: deque[tuple[float, FloatArray]] = deque(maxlen=64)
        self._position_arrival = -math.inf
        self._error_frames: deque[float] = deque()
        self._command = np.zeros(2)
        self._command_time = -math.inf
        self._applied_current = np.zeros(2)
        self._reference_sent_at = -math.inf
        self._hold: FloatArray | None = None  # joint angles (hip, knee) held, None: commands apply
        self.encoder_index: dict[int, float] = {}  # motor (0, 1) -> revs of the last index pulse
        self.frames_received = 0
        self.frames_rejected = 0
        self.max_position_gap_s = 0.0  # longest gap between position frames seen (bus/host jitter)

    # ------------------------------------------------------------------------ life cycle
    def start(self, now: float) -> list[can.Message]:
        """The reference start-up sequence, then the OptoForce configuration (zero now)."""
        if self.mode in (Mode.ACTIVE, Mode.STARTING):
            return []
        self.mode = Mode.STARTING
        self.reason = "start-up: waiting for the board and the sensors"
        self.faults = []
        self._started_at = now
        self._arrival = {name: -math.inf for name in STREAMS}
        self._status = None
        self._bad_packets = 0
        self._opto_counter = None
        self._opto_counter_repeats = 0
        self._opto.reset()
        self._height_filter.reset()
        self._adc_stuck.reset()
        self._command = np.zeros(2)
        self._command_time = -math.inf
        self._applied_current = np.zeros(2)
        cmd = p.CommandCode
        frames = [
            p.encode_command(cmd.ENABLE_SYSTEM, 1),
            p.encode_command(cmd.SEND_ALL, 1),
            p.encode_command(cmd.ENABLE_MOTOR_1, 1),
            p.encode_command(cmd.ENABLE_MOTOR_2, 1),
            p.encode_command(cmd.SET_CAN_RECV_TIMEOUT, self.config.can_receive_timeout_ms),
        ]
        frames.extend(p.encode_optoforce_config(self.config.optoforce_config))
        frames.append(p.encode_current_references(0.0, 0.0))
        return frames

    def shutdown(self) -> list[can.Message]:
        """Zero currents, then disable the system (command 1, value 0)."""
        self.mode = Mode.SHUTDOWN
        self.reason = "shut down"
        self._applied_current = np.zeros(2)
        return [p.encode_current_references(0.0, 0.0), p.encode_command(p.CommandCode.ENABLE_SYSTEM, 0)]

    def estop(self, reason: str = "e-stop requested") -> list[can.Message]:
        if self.mode in (Mode.OFF, Mode.SHUTDOWN):
            return []
        if self.mode != Mode.ESTOP:
            self.mode = Mode.ESTOP
            self.reason = f"e-stop: {reason}"
            self.faults.append(self.reason)
        return self._send_currents(np.zeros(2))

    def rearm(self, now: float) -> tuple[bool, str, list[can.Message]]:
        """Leave SAFE/ESTOP: (ok, message, frames). Re-runs the start-up if the board dropped out."""
        if self.mode == Mode.ACTIVE:
            return True, "already active", []
        if self.mode in (Mode.OFF, Mode.SHUTDOWN, Mode.STARTING):
            return False, f"cannot re-arm while {self.mode.value}", []
        if self._encoder_zero_lost:
            return False, "cannot re-arm: encoder zero lost in a board reset; run calibrate and load the new calibration", []
        status = self._status
        board_ok = (
            status is not None
            and now - self._arrival["status"] <= self.config.stale_timeout_s
            and status.system_enabled
            and status.motors_ready
            and status.error_code == 0
        )
        if not board_ok:
            # The start-up re-enables the board (which clears its error) and checks every stream again.
            return True, "board was disabled or silent: start-up sequence sent again", self.start(now)
        problems = list(self._stale_streams(now).values()) + self._limit_violations(np.zeros(2))
        if problems:
            return False, "cannot re-arm: " + "; ".join(problems), []
        self.mode = Mode.ACTIVE
        self.reason = "re-armed"
        self.faults = []
        self._hold = None
        self._command = np.zeros(2)
        self._command_time = -math.inf
        return True, "re-armed", self._send_currents(np.zeros(2))

    def set_calibration(self, calibration: Calibration) -> None:
        """New encoder offsets (after ``calibrate``); clears the board-reset latch."""
        self.calibration = calibration
        self._encoder_zero_lost = False

    def hold_posture(self, angles: Iterable[float], now: float) -> tuple[bool, str, list[can.Message]]:
        """Hold the joints at ``angles`` (hip, knee) [rad]: (ok, message, frames); commands wait meanwhile."""
        target = np.asarray(list(angles), dtype=float)
        if target.shape != (2,) or not np.all(np.isfinite(target)):
            return False, f"hold posture needs two finite joint angles (hip, knee), got {target.tolist()}", []
        if self.mode != Mode.ACTIVE:
            return False, f"cannot hold a posture while {self.mode.value}: {self.reason}", []
        if not self.calibration.offsets_calibrated:
            return False, "cannot hold a posture without calibrated encoder offsets (the angles would be relative to the " \
                          "board-reset pose): load a calibration_file", []
        for name, value, (lo, hi) in zip(JOINTS, target, (self.config.hip_limits, self.config.knee_limits)):
            if not lo <= value <= hi:
                return False, f"hold posture: {name} angle {value:.3f} rad outside limits [{lo:.3f}, {hi:.3f}]", []
        self._hold = target
        return True, f"holding hip {target[0]:.3f} rad, knee {target[1]:.3f} rad", self._send_currents(
            self._motor.torque_to_current(self._hold_torque()), now)

    def release_posture(self, now: float) -> tuple[bool, str, list[can.Message]]:
        """End a hold: the freshest command applies again (zero torque while none is fresh)."""
        if self._hold is None:
            return True, "no posture held", []
        self._hold = None
        self._adc_stuck.reset()  # its evidence of the held base is no evidence against the free one
        if self.mode != Mode.ACTIVE:
            return True, f"released (the driver is {self.mode.value})", []
        fresh = self.command_fresh(now)
        torque = self._command if fresh else np.zeros(2)
        return True, "released: commands apply" if fresh else "released: zero torque until a command", \
            self._send_currents(self._motor.torque_to_current(torque), now)

    @property
    def holding(self) -> bool:
        return self._hold is not None and self.mode == Mode.ACTIVE

    def _hold_torque(self) -> FloatArray:
        """tau = kp (q* - q) - kd q_dot, within +-hold_torque_limit."""
        assert self._hold is not None
        angles = self.calibration.motor_revs_to_joint(self._position, self.config.gear)
        rates = krpm_to_joint_rate(self._velocity, self.config.gear)
        tau = self.config.hold_kp * (self._hold - angles) - self.config.hold_kd * rates
        return np.clip(tau, -self.config.hold_torque_limit, self.config.hold_torque_limit)

    # ------------------------------------------------------------------------ inputs
    def command(self, hip: float, knee: float, now: float) -> list[can.Message]:
        """A torque command [N m]; sent at once as current references when ACTIVE."""
        tau = np.array([hip, knee], dtype=float)
        if not np.all(np.isfinite(tau)):
            return self._fault(f"non-finite torque command (hip {hip}, knee {knee})", now)
        self._command = np.clip(tau, -self.config.torque_limit, self.config.torque_limit)
        self._command_time = now
        if self.mode != Mode.ACTIVE:
            return []
        frames = self._check(now)
        if self.mode != Mode.ACTIVE or self._hold is not None:
            return frames
        return self._send_currents(self._motor.torque_to_current(self.outward_clamped(self._command)), now)

    def tick(self, now: float) -> list[can.Message]:
        """Once per control period: health checks, watchdog, keep-alive current references."""
        frames = self._check(now)
        if frames:
            return frames
        if self.mode == Mode.ACTIVE:
            if self._hold is not None:
                return self._send_currents(self._motor.torque_to_current(self._hold_torque()), now)
            if self.command_fresh(now):
                # Fresh commands went out as they came and keep the board's receive timeout fed:
                # a repeat would only load the bus (at 1 kHz control it doubles the host's frames).
                keep_alive = 0.5e-3 * self.config.can_receive_timeout_ms
                if now - self._reference_sent_at < max(keep_alive, self.config.control_period_s):
                    return []
                return self._send_currents(self._motor.torque_to_current(self.outward_clamped(self._command)), now)
            return self._send_currents(np.zeros(2))
        if self.mode in (Mode.SAFE, Mode.ESTOP):
            return self._send_currents(self._safe_currents(now))
        return []

    def on_bus_error(self, reason: str, now: float) -> list[can.Message]:
        """Bus trouble seen by the link (bus-off, failed send, ...)."""
        return self._fault(f"CAN bus: {reason}", now)

    def on_frame(self, msg: can.Message, now: float) -> list[can.Message]:
        """Feed one received frame (arrival time ``now``); returns frames to send (zero torque on a fault)."""
        self.frames_received += 1
        if msg.is_error_frame:
            return self._on_error_frame(now)
        fid = msg.arbitration_id
        try:
            if fid == p.FrameId.OPTOFORCE_DATA:
                return self._on_optoforce(msg, now)
            if fid in (p.FrameId.STATUS, p.FrameId.POSITION, p.FrameId.VELOCITY, p.FrameId.ADC,
                       p.FrameId.MEASURED_CURRENT, p.FrameId.ENCODER_INDEX):
                return self._on_board(p.decode_board_frame(msg), now)
        except p.ProtocolError as error:
            self.frames_rejected += 1
            return self._fault(f"malformed frame: {error}", now)
        return []  # host -> device frames (ours, or another host's) and foreign ids

    # ------------------------------------------------------------------------ outputs
    def command_fresh(self, now: float) -> bool:
        return now - self._command_time <= self.config.watchdog_periods * self.config.control_period_s

    @property
    def applied_torque(self) -> FloatArray:
        return self._motor.current_to_torque(self._applied_current)

    def reading(self, now: float) -> HopperReading | None:
        """The freshest assembled state, or None until every stream has delivered once."""
        arrivals = [self._arrival[name] for name in ("position", "velocity", "adc", "optoforce")]
        if not all(math.isfinite(t) for t in arrivals):
            return None
        cal, gear = self.calibration, self.config.gear
        angles = cal.motor_revs_to_joint(self._position, gear)
        rates = krpm_to_joint_rate(self._velocity, gear)
        force = self._foot_force()
        contact = force > self.config.contact_force_threshold
        x = np.empty(STATE_DIM)
        x[H], x[H_DOT] = self._height_filter.estimate(now, contact)
        x[PHI_H], x[PHI_K] = angles
        x[PHI_H_DOT], x[PHI_K_DOT] = rates
        x[CONTACT] = 1.0 if contact else 0.0
        return HopperReading(
            x=x, foot_force=force, oldest_frame_time=min(arrivals), newest_frame_time=max(arrivals),
            applied_torque=self.applied_torque,
        )

    def fresh_reading(self, now: float) -> HopperReading | None:
        """The reading if every stream is within its stale timeout, else None."""
        if self._stale_streams(now):
            return None
        return self.reading(now)

    # ------------------------------------------------------------------------ internals
    def _send_currents(self, currents: FloatArray, now: float | None = None) -> list[can.Message]:
        self._applied_current = np.asarray(currents, dtype=float)
        if now is not None:
            self._reference_sent_at = now
        return [p.encode_current_references(float(currents[0]), float(currents[1]))]

    def _safe_currents(self, now: float) -> FloatArray:
        if self.mode == Mode.SAFE and self._damp_in_safe and self.config.safe_damping > 0 and not self._stale_streams(now):
            rates = krpm_to_joint_rate(self._velocity, self.config.gear)
            torque = np.clip(-self.config.safe_damping * rates, -self.config.torque_limit, self.config.torque_limit)
            return self._motor.torque_to_current(torque)
        return np.zeros(2)

    def _fault(self, reason: str, now: float, sensors_ok: bool = False) -> list[can.Message]:
        """Latch SAFE with ``reason`` (the first fault stays the reported cause) and zero torque."""
        if self.mode in (Mode.OFF, Mode.SHUTDOWN):
            self.reason = reason
            return []
        if reason not in self.faults:
            self.faults.append(reason)
        if self.mode in (Mode.SAFE, Mode.ESTOP):
            self._damp_in_safe = self._damp_in_safe and sensors_ok
            return []
        self.mode = Mode.SAFE
        self.reason = reason
        self._damp_in_safe = sensors_ok
        return self._send_currents(self._safe_currents(now))

    def _on_error_frame(self, now: float) -> list[can.Message]:
        window = self.config.error_frame_window_s
        self._error_frames.append(now)
        while self._error_frames and self._error_frames[0] < now - window:
            self._error_frames.popleft()
        if len(self._error_frames) >= self.config.error_frame_limit:
            return self._fault(f"CAN bus: {len(self._error_frames)} error frames within {window * 1e3:.0f} ms", now)
        return []

    def _on_board(self, record: p.BoardFrame, now: float) -> list[can.Message]:
        frames: list[can.Message] = []
        if isinstance(record, p.Status):
            frames = self._on_status(record, now)
        elif isinstance(record, p.Position):
            frames = self._on_position(np.array([record.motor1, record.motor2]), now)
        elif isinstance(record, p.Velocity):
            velocity = np.array([record.motor1, record.motor2])
            if np.any(velocity != self._velocity) or self.mode != Mode.ACTIVE:
                self._velocity_changed_at = now
            self._velocity = velocity
            self._arrival["velocity"] = now
            frames = self._check_velocity_stuck(now) if self.mode == Mode.ACTIVE else []
        elif isinstance(record, p.Adc):
            frames = self._on_adc(np.array([record.a, record.b]), now)
        elif isinstance(record, p.MeasuredCurrent):
            self._measured_current = np.array([record.motor1, record.motor2])
        elif isinstance(record, p.EncoderIndex):
            self.encoder_index[record.motor] = record.position
        if frames:
            return frames
        # Once per board cycle is often enough to notice another stream stalling.
        return self._check(now) if isinstance(record, p.Position) else []

    def _on_adc(self, volts: FloatArray, now: float) -> list[can.Message]:
        channel = 0 if self.config.height_adc_channel == "a" else 1
        self._adc = volts
        self._arrival["adc"] = now
        cal = self.calibration
        value = float(volts[channel])
        height = cal.height_intercept + cal.height_slope * value
        gear = self.config.gear
        angles = cal.motor_revs_to_joint(self._position, gear)
        contact = self._contact()
        filter_ = self._height_filter
        kinematic = filter_.kinematic_height(angles)
        stuck = self._adc_stuck.update(now, value, height, contact, kinematic,
                                       filter_.lowest_point_depth(angles, kinematic))
        filter_.update(now, height, contact, angles, krpm_to_joint_rate(self._velocity, gear))
        # A held posture means a held base (the operator's hand): no free fall to miss, as on a clamp.
        if stuck is not None and self.mode == Mode.ACTIVE and self.config.check_adc_stuck and self._hold is None:
            return self._fault(f"rail height ADC stuck: {value:.5f} V in {stuck}", now)
        return []

    def _on_status(self, status: p.Status, now: float) -> list[can.Message]:
        self._status = status
        self._arrival["status"] = now
        # Also in SAFE/ESTOP: later faults are recorded (the first one stays the reason).
        if self.mode not in (Mode.ACTIVE, Mode.SAFE, Mode.ESTOP):
            return []
        if status.error_code:
            return self._fault(f"board reports error {status.error_code}: {status.error_text}", now)
        if not status.system_enabled:
            self._encoder_zero_lost = True
            return self._fault(
                "board reset: status reports the system disabled without a disable command "
                "(encoder zero moved; recalibrate before re-arming)", now)
        for motor, enabled, ready in ((1, status.motor1_enabled, status.motor1_ready), (2, status.motor2_enabled, status.motor2_ready)):
            if not (enabled and ready):
                return self._fault(f"board dropped motor {motor} (status 0x{status.to_byte():02X}: enabled {enabled}, ready {ready})", now)
        return []

    def _on_position(self, revs: FloatArray, now: float) -> list[can.Message]:
        previous, dt = self._position, now - self._position_arrival
        rates = krpm_to_joint_rate(self._velocity, self.config.gear)
        # The encoder-stuck timer runs only while the velocity says the joint moves.
        restart = (revs != previous) | (np.abs(rates) < self.config.encoder_stuck_min_rate)
        self._position_changed_at[restart] = now
        self._position = revs
        self._position_arrival = now
        if math.isfinite(dt):
            self.max_position_gap_s = max(self.max_position_gap_s, dt)
        self._arrival["position"] = now
        if self.mode != Mode.ACTIVE:
            self._position_changed_at[:] = now
            return []
        gear = self.config.gear
        jump = np.abs(revs - previous) * (2 * math.pi / gear)
        allowed = self.config.joint_velocity_limit * max(dt, 1e-3) * 2.0 + 0.01
        for i in np.flatnonzero(jump > allowed):
            self._encoder_zero_lost = True
            return self._fault(
                f"position of motor {i + 1} jumped {revs[i] - previous[i]:+.4f} rev in {dt * 1e3:.1f} ms "
                "(board reset? recalibrate before re-arming)", now)
        for i in range(2):
            frozen_for = now - self._position_changed_at[i]
            if frozen_for >= self.config.encoder_stuck_time_s and abs(rates[i]) >= self.config.encoder_stuck_min_rate:
                return self._fault(
                    f"encoder of motor {i + 1} ({JOINTS[i]}) stuck: position unchanged for {frozen_for * 1e3:.1f} ms "
                    f"while its velocity reads {rates[i]:.1f} rad/s", now)
        self._recent_positions.append((now, revs))
        problems = self._limit_violations()
        if problems:
            return self._fault("; ".join(problems), now, sensors_ok=True)
        if self.config.joint_limit_action == "clamp" and self._hold is None and self.command_fresh(now):
            # A joint crossed its limit (or came back) since the command went out: 1 kHz, not 100 Hz.
            clamped = self.outward_clamped(self._command)
            if not np.allclose(clamped, self.applied_torque, atol=1e-6, rtol=0.0):
                return self._send_currents(self._motor.torque_to_current(clamped), now)
        return []

    def _on_optoforce(self, msg: can.Message, now: float) -> list[can.Message]:
        try:
            sample = self._opto.feed(msg)
        except p.ProtocolError as error:
            self._bad_packets += 1
            self._last_packet_error = str(error)
            if self._bad_packets >= self.config.max_bad_optoforce_packets and self.mode in (Mode.ACTIVE, Mode.STARTING):
                return self._fault(
                    f"OptoForce: {self._bad_packets} bad packets in a row (last: {error})", now)
            return []
        if sample is None:
            return []
        self._bad_packets = 0
        if sample.counter == self._opto_counter:
            self._opto_counter_repeats += 1
            if self._opto_counter_repeats >= self.config.optoforce_stuck_packets and self.mode == Mode.ACTIVE:
                return self._fault(
                    f"OptoForce stuck: sample counter frozen at {sample.counter} for {self._opto_counter_repeats} packets", now)
            return []  # a repeated sample is not fresh data
        self._opto_counter = sample.counter
        self._opto_counter_repeats = 0
        if sample.sensor_error or sample.daq_error:
            if self.mode == Mode.ACTIVE:
                return self._fault(
                    f"OptoForce reports sensor error {sample.sensor_error}, DAQ error {sample.daq_error} "
                    f"(status 0x{sample.status:04X})", now)
            return []
        self._force_counts = np.array([sample.fx, sample.fy, sample.fz], dtype=float)
        self._optoforce_status = sample.status
        self._arrival["optoforce"] = now
        self._height_filter.observe_contact(now, self._contact())
        return self._check(now)

    def _foot_force(self) -> float:
        """|F| of the OptoForce: the whole contact force whatever the sensor's mounting angle."""
        fx, fy, fz = self._force_counts
        return math.sqrt(fx * fx + fy * fy + fz * fz) * NEWTONS_PER_COUNT

    def _contact(self) -> bool:
        return self._foot_force() > self.config.contact_force_threshold


def frames_summary(frames: Iterable[can.Message]) -> list[str]:
    """Human-readable one-liners of frames (for logs and test failure messages)."""
    return [f"0x{m.arbitration_id:03X} {bytes(m.data).hex(' ')}" for m in frames]
