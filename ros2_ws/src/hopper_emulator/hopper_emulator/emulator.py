"""An emulated hopper on a CAN bus: BLMC board, encoders, rail-height ADC and OptoForce sensor.

The physics is :class:`hopper_sim.simulator.HopperSimulator` with the ``real`` parameter set,
advanced one physics substep (1 ms) per board cycle. Each cycle the board

* takes the host's frames (commands, current references, OptoForce configuration),
* disables its motors when no current reference came within the CAN receive timeout (error 2),
* applies torque = kt * gear * Iq (Iq clamped to the current limit) to enabled motors,
* streams status, measured current, position, velocity and ADC frames (and index pulses) as
  configured, and the OptoForce streams its packets at its configured rate and filter.

What is quantised as on the robot: motor positions to the encoder's 5000 counts per revolution
(relative to the encoder zero, the motor position at board reset), velocities as differences of
those counts over a short window, ADC volts to the converter's bits (plus noise), forces to
int16 counts (noise, then the sensor's first-order filter, then its zero), and everything on the
bus to Q24. The robot has mechanical joint stops (the simulator has none), modelled as stiff
one-sided springs so the ``calibrate`` routine can find them.

The floor is the simulator's (:meth:`Emulator.set_terrain`: height where the rail meets it, slope)
or the paper's moving slope (:meth:`Emulator.set_moving_floor`, :mod:`hopper_sim.moving_floor`), moved
every board cycle on the emulated clock. Both may be called from another thread than the one that
steps the board (a lock keeps them between two cycles).

Fault injection (:meth:`Emulator.inject_drop` and friends) covers dropped and delayed frames, a stuck
sensor, OptoForce checksum errors, a board reset (encoder zero moves, status drops), an error code
in the status and CAN error frames. All randomness comes from one seeded numpy Generator.

Run in-process with :meth:`Emulator.step` (lockstep with a driver on a ``virtual`` bus) or on its own
with :meth:`Emulator.run_realtime` / the ``emulator`` console script (:mod:`hopper_emulator.cli`) on any
python-can interface. The configuration, the simulator and the joint stops are in :mod:`hopper_emulator.physics`,
the fault injection in :mod:`hopper_emulator.faults`.
"""

from __future__ import annotations

import copy
import math
import threading
import time
from collections import deque
from typing import Sequence

import can
import numpy as np

from hopper_common.state import H_DOT, PHI_H, PHI_K, H, initial_state
from hopper_driver import protocol as p
from hopper_driver.conversions import TWO_PI, FloatArray, MotorModel, newtons_to_counts
from hopper_sim import stand
from hopper_sim.geometry import Terrain
from hopper_sim.moving_floor import MovingFloor, drive
from hopper_sim.simulator import HopperSimulator, SimConfig

from .faults import SENSORS, FaultInjection, _Frame
from .physics import EmulatorConfig, SimulatorPhysics, emulated_robot, mechanical_stop_torque

__all__ = ["SENSORS", "Emulator", "EmulatorConfig", "SimulatorPhysics", "emulated_robot"]


class Emulator(FaultInjection):
    """The emulated robot on ``bus``. Not thread-safe: one thread calls :meth:`step`."""

    def __init__(
        self,
        bus: can.BusABC,
        config: EmulatorConfig | None = None,
        state: Sequence[float] | None = None,
        sim: HopperSimulator | None = None,
    ) -> None:
        self.config = config if config is not None else EmulatorConfig()
        cfg = self.config
        self.bus = bus
        self.rng = np.random.default_rng(cfg.seed)
        self.physics = SimulatorPhysics(
            sim if sim is not None
            else HopperSimulator(SimConfig(robot=emulated_robot(cfg), substep_s=cfg.physics_substep_s, seed=cfg.seed,
                                           substeps_per_step=1))
        )
        self.dt = self.physics.dt
        self.motor = MotorModel(kt=cfg.kt, gear=cfg.gear, current_limit=cfg.current_limit)
        self.time = 0.0
        self.physics.reset(initial_state(1) if state is None else state)
        # The board powers up (resets) with the leg where it is: that is the encoder zero.
        self._zero_counts = self._absolute_counts()
        self._board_power_on()
        self._count_history: deque[np.ndarray] = deque(maxlen=cfg.velocity_window + 1)
        self._count_history.append(self._zero_counts * 0)
        self._index_turn = self._index_turns()
        # OptoForce: streams at its defaults from power-on.
        self.opto_config = p.OptoForceConfig()
        self._opto_filtered = np.zeros(3)
        self._opto_zero = np.zeros(3)
        self._opto_counter = 0
        self._opto_next = 0.0
        self._opto_config_rx = p.OptoForceConfigAssembler()
        self._last_opto_packet: tuple[can.Message, can.Message] | None = None
        # Fault injection state.
        self.drop_probability: dict[int | None, float] = {}
        self.delay_s: dict[int | None, float] = {}
        self.stuck: set[str] = set()
        self._stuck_values: dict[str, object] = {}
        self.checksum_error_probability = 0.0
        self.forced_error_code: int | None = None
        self._silent_until = -math.inf
        self._delayed: list[_Frame] = []
        # What happened, for tests and benchmarks.
        history = max(1, int(round(cfg.history_s / self.dt)))
        self.torque_log: deque[tuple[float, float, float]] = deque(maxlen=history)
        self.reference_log: deque[tuple[float, float, float]] = deque(maxlen=history)
        self.host_frames: deque[tuple[float, can.Message]] = deque(maxlen=history)
        self.frames_sent = 0
        self.stop_torque = np.zeros(2)
        self.applied_torque = np.zeros(2)
        self.base_clamp: float | None = None
        self.held_state: FloatArray | None = None
        self.moving_floor: MovingFloor | None = None
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ board state
    def _board_power_on(self) -> None:
        self.system_enabled = False
        self.motor_enabled = [False, False]
        self._motor_enable_time = [math.inf, math.inf]
        self.error_code = 0
        self.streams: set[str] = set()
        self.receive_timeout_ms = 0
        self.rollover_error_enabled = False
        self.current_reference = np.zeros(2)
        self._last_reference_time = -math.inf

    def motor_ready(self, motor: int) -> bool:
        return self.motor_enabled[motor] and self.time - self._motor_enable_time[motor] >= self.config.motor_ready_delay_s

    @property
    def status(self) -> p.Status:
        code = self.forced_error_code if self.forced_error_code is not None else self.error_code
        return p.Status(
            system_enabled=self.system_enabled,
            motor1_enabled=self.motor_enabled[0],
            motor1_ready=self.motor_ready(0),
            motor2_enabled=self.motor_enabled[1],
            motor2_ready=self.motor_ready(1),
            error_code=code,
        )

    # ------------------------------------------------------------------ geometry helpers
    def _motor_revs(self) -> FloatArray:
        """Absolute motor angles [rev]: joint angle * gear / 2 pi (joint zero = motor zero)."""
        x = self.physics.state
        return np.array([x[PHI_H], x[PHI_K]]) * (self.config.gear / TWO_PI)

    def _absolute_counts(self) -> np.ndarray:
        return np.floor(self._motor_revs() * self.config.encoder_counts_per_rev).astype(np.int64)

    def _index_turns(self) -> np.ndarray:
        return np.floor(self._motor_revs() - np.asarray(self.config.index_phase)).astype(np.int64)

    def true_joint_offsets(self) -> FloatArray:
        """The calibration offsets a perfect calibration finds: joint = revs * 2 pi / gear - offset."""
        return -self._zero_counts / self.config.encoder_counts_per_rev * (TWO_PI / self.config.gear)

    @property
    def state(self) -> FloatArray:
        """The true physical state (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c) of the simulator."""
        return self.physics.state

    @property
    def foot_force(self) -> float:
        return self.physics.foot_force

    @property
    def terrain(self) -> Terrain:
        """The floor in force (moving with :meth:`set_moving_floor`)."""
        return self.physics.sim.terrain

    def set_terrain(self, floor_height: float, slope: float = 0.0) -> Terrain:
        """Put a fixed floor under the robot (stopping a moving one); ValueError if it would bury the
        robot where it stands or leave the rail's range, and then nothing changes."""
        with self._lock:
            terrain = self.physics.sim.set_terrain(floor_height, slope, on_rail=True)
            self.moving_floor = None
            return terrain

    def set_moving_floor(self, floor: MovingFloor | None) -> Terrain:
        """Drive the floor as ``floor`` from now on (its clock is the emulated time); None holds it where it is."""
        with self._lock:
            self.moving_floor = floor
            return drive(self.physics.sim, floor, self.time) if floor is not None else self.terrain

    def test_stand(self, height: float | None) -> None:
        """Clamp the base on the rail at ``height`` [m] with the joints free (:mod:`hopper_sim.stand`),
        or take it off the stand (None). ValueError if the leg would reach the floor from there."""
        with self._lock:
            stand.hold_rail(self.physics.sim, height)

    def hold(self, state: Sequence[float] | None) -> None:
        """The operator's hands hold the whole robot still in ``state`` (6 entries; velocities kept as
        given) until released (None): the board runs and its sensors stream, the physics does not move."""
        with self._lock:
            self.held_state = None if state is None else np.array([*np.asarray(state, dtype=float)[:6], 0.0])

    def clamp_base(self, height: float | None) -> None:
        """Hold the base on the rail at ``height`` (a calibration stand), or release it (None)."""
        self.base_clamp = None if height is None else float(height)

    def reset(self, state: Sequence[float]) -> None:
        """Put the robot in ``state`` by hand; the encoders keep counting from their zero."""
        self.physics.reset(state)
        self._index_turn = self._index_turns()
        self._count_history.clear()
        self._count_history.append(self._absolute_counts() - self._zero_counts)

    def board_reset(self) -> None:
        """The board resets: silent for a moment, then streams again with everything disabled and
        the encoder zero at the current motor position (the streaming set-up survives, as in a
        power-stage brown-out)."""
        streams, timeout = self.streams, self.receive_timeout_ms
        self._board_power_on()
        self.streams = streams
        self.receive_timeout_ms = timeout
        self._zero_counts = self._absolute_counts()
        self._count_history.clear()
        self._count_history.append(self._zero_counts * 0)
        self._silent_until = self.time + self.config.reset_silence_s

    # ------------------------------------------------------------------ host frames
    def _handle_host_frame(self, msg: can.Message) -> None:
        fid = msg.arbitration_id
        if msg.is_error_frame or msg.is_extended_id:
            return
        if fid == p.FrameId.OPTOFORCE_CONFIG:
            try:
                config = self._opto_config_rx.feed(msg)
            except p.ProtocolError:
                return  # the sensor ignores a broken configuration packet
            if config is not None:
                self._configure_optoforce(config)
            return
        if fid not in (p.FrameId.COMMAND, p.FrameId.CURRENT_REFERENCES):
            return
        try:
            record = p.decode_board_frame(msg)
        except p.ProtocolError:
            return
        self.host_frames.append((self.time, msg))
        if isinstance(record, p.CurrentReferences):
            self.current_reference = np.array([record.motor1, record.motor2])
            self._last_reference_time = self.time
            self.reference_log.append((self.time, record.motor1, record.motor2))
        elif isinstance(record, p.Command):
            self._handle_command(record)

    def _handle_command(self, command: p.Command) -> None:
        code, on = command.code, command.value != 0
        c = p.CommandCode
        if code == c.ENABLE_SYSTEM:
            if on:
                self.system_enabled = True
                self.error_code = 0
            else:
                self.system_enabled = False
                self.motor_enabled = [False, False]
        elif code in (c.ENABLE_MOTOR_1, c.ENABLE_MOTOR_2):
            motor = 0 if code == c.ENABLE_MOTOR_1 else 1
            if on and self.system_enabled:
                if not self.motor_enabled[motor]:
                    self._motor_enable_time[motor] = self.time
                self.motor_enabled[motor] = True
                self._last_reference_time = max(self._last_reference_time, self.time)
            elif not on:
                self.motor_enabled[motor] = False
        elif code == c.SEND_ALL:
            names = {"status", "current", "position", "velocity", "adc", "index"}
            self.streams = self.streams | names if on else set()
        elif code in (c.SEND_CURRENT, c.SEND_POSITION, c.SEND_VELOCITY, c.SEND_ADC, c.SEND_ENCODER_INDEX):
            name = {c.SEND_CURRENT: "current", c.SEND_POSITION: "position", c.SEND_VELOCITY: "velocity",
                    c.SEND_ADC: "adc", c.SEND_ENCODER_INDEX: "index"}[c(code)]
            self.streams = (self.streams | {name, "status"}) if on else (self.streams - {name})
        elif code == c.SET_CAN_RECV_TIMEOUT:
            self.receive_timeout_ms = max(0, command.value)
            self._last_reference_time = self.time
        elif code == c.ENABLE_POS_ROLLOVER_ERROR:
            self.rollover_error_enabled = on
        # Codes 4, 5 (board-side virtual springs) are not emulated; unknown codes are ignored.

    def _configure_optoforce(self, config: p.OptoForceConfig) -> None:
        if config.zero == p.OPTOFORCE_ZERO_NOW:
            self._opto_zero = self._opto_filtered.copy()
        elif config.zero == p.OPTOFORCE_UNZERO:
            self._opto_zero = np.zeros(3)
        self.opto_config = config
        self._opto_next = self.time

    # ------------------------------------------------------------------ one board cycle
    def step(self) -> None:
        """One board cycle: host frames in, board logic, one physics substep, frames out."""
        with self._lock:
            self._step()

    def _step(self) -> None:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self._handle_host_frame(msg)
        if (
            self.receive_timeout_ms > 0
            and self.system_enabled
            and any(self.motor_enabled)
            and self.time - self._last_reference_time > self.receive_timeout_ms * 1e-3
        ):
            self.motor_enabled = [False, False]
            self.error_code = int(p.BoardError.CAN_RECV_TIMEOUT)
        current = np.where(
            [self.system_enabled and self.motor_ready(m) for m in (0, 1)],
            np.clip(self.current_reference, -self.motor.current_limit, self.motor.current_limit),
            0.0,
        )
        motor_torque = self.motor.current_to_torque(current) * self.config.torque_scale
        self.stop_torque = self._stop_torque()
        self.applied_torque = motor_torque
        if self.moving_floor is not None:
            drive(self.physics.sim, self.moving_floor, self.time)
        self.physics.advance(motor_torque + self.stop_torque)
        if self.held_state is not None:
            self._hold_physics(self.held_state.copy())
        elif self.base_clamp is not None:
            x = self.physics.state
            x[H], x[H_DOT] = self.base_clamp, 0.0
            self._hold_physics(x)
        self.time += self.dt
        self.torque_log.append((self.time, float(motor_torque[0]), float(motor_torque[1])))
        self._update_optoforce_filter()
        self._emit(current)
        self._release_delayed()

    def _hold_physics(self, x: FloatArray) -> None:
        """Put the physics back to ``x`` after a cycle (a hand holding it), on the test stand if it was."""
        stand_height = self.physics.sim.rail_hold
        try:
            self.physics.reset(x)
        except ValueError:  # a moving floor reached the held robot: the hands let go
            self.held_state = None
            self.base_clamp = None
            return
        if stand_height is not None:
            stand.hold_rail(self.physics.sim, stand_height)

    def _stop_torque(self) -> FloatArray:
        return mechanical_stop_torque(self.physics.state, self.config)
    def _sensor_force(self) -> FloatArray:
        """Ground force on the foot in the sensor frame (z from foot to knee along the shank).

        The force is along the floor's normal, tilted by the slope from the vertical: in the shank's
        frame it is at the shank angle minus the slope (on a flat floor, the shank angle).
        """
        x = self.physics.state
        alpha = x[PHI_H] - x[PHI_K] - self.terrain.slope  # shank angle from the floor normal
        normal = self.physics.foot_force
        return np.array([normal * math.sin(alpha), 0.0, normal * math.cos(alpha)])

    def _update_optoforce_filter(self) -> None:
        measured = self._sensor_force() + self.rng.normal(0.0, self.config.force_noise_n, size=3)
        cutoff = self.opto_config.filter_hz
        if cutoff <= 0:
            self._opto_filtered = measured
        else:
            alpha = 1.0 - math.exp(-TWO_PI * cutoff * self.dt)
            self._opto_filtered = self._opto_filtered + alpha * (measured - self._opto_filtered)

    # ------------------------------------------------------------------ frames out
    def _emit(self, current: FloatArray) -> None:
        if self.time < self._silent_until:
            return
        cfg = self.config
        counts = self._absolute_counts() - self._zero_counts
        self._count_history.append(counts)
        if self.streams:
            status = self.status
            self._put(p.encode_status(status))
            if "current" in self.streams:
                measured = current + self.rng.normal(0.0, cfg.current_noise_a, size=2) * (current != 0)
                self._put(p.encode_measured_current(*self._maybe_stuck("current", measured)))
            if "position" in self.streams:
                revs = counts / cfg.encoder_counts_per_rev
                wrapped = (revs + 128.0) % 256.0 - 128.0  # Q24 holds [-128, 128) revolutions
                if np.any(wrapped != revs) and self.rollover_error_enabled:
                    self.error_code = int(p.BoardError.POSITION_ROLLOVER)
                self._put(p.encode_position(*self._maybe_stuck("position", wrapped)))
            if "velocity" in self.streams:
                history = self._count_history
                span = (len(history) - 1) * self.dt
                revs_per_s = (history[-1] - history[0]) / cfg.encoder_counts_per_rev / span if span > 0 else np.zeros(2)
                self._put(p.encode_velocity(*self._maybe_stuck("velocity", revs_per_s * 60.0 / 1000.0)))
            if "adc" in self.streams:
                self._put(p.encode_adc(*self._maybe_stuck("adc", self._adc_volts())))
            if "index" in self.streams:
                turns = self._index_turns()
                for motor in np.flatnonzero(turns != self._index_turn):
                    mark = max(turns[motor], self._index_turn[motor]) + cfg.index_phase[motor]
                    position = mark - self._zero_counts[motor] / cfg.encoder_counts_per_rev
                    self._put(p.encode_encoder_index(float(position), int(motor)))
        self._index_turn = self._index_turns()
        self._emit_optoforce()

    def _adc_volts(self) -> FloatArray:
        cfg = self.config
        height_v = (self.physics.state[H] - cfg.height_intercept) / cfg.height_slope
        volts = np.array([height_v, cfg.idle_adc_v]) if cfg.height_adc_channel == "a" else np.array([cfg.idle_adc_v, height_v])
        volts = volts + self.rng.normal(0.0, cfg.adc_noise_v, size=2)
        lsb = cfg.adc_full_scale_v / (1 << cfg.adc_bits)
        return np.clip(np.round(volts / lsb), 0, (1 << cfg.adc_bits) - 1) * lsb

    def _emit_optoforce(self) -> None:
        rate = self.opto_config.sample_rate_hz
        if rate <= 0 or self.time + 1e-9 < self._opto_next:
            return
        self._opto_next += 1.0 / rate
        if "optoforce" in self.stuck and self._last_opto_packet is not None:
            # Copies: a bus that passes frame objects through must not see a sent frame change.
            frames = tuple(copy.copy(frame) for frame in self._last_opto_packet)
        else:
            counts = newtons_to_counts(self._opto_filtered - self._opto_zero)
            sample = p.OptoForceSample(counter=self._opto_counter & 0xFFFF, status=0,
                                       fx=int(counts[0]), fy=int(counts[1]), fz=int(counts[2]))
            self._opto_counter += 1
            checksum = None
            if self.checksum_error_probability > 0 and self.rng.random() < self.checksum_error_probability:
                checksum = p.optoforce_data_checksum(p.optoforce_data_packet(sample)) ^ 0x5A5A
            frames = p.encode_optoforce_sample(sample, checksum)
            self._last_opto_packet = frames
        for frame in frames:
            self._put(frame)

    # ------------------------------------------------------------------ running on its own
    def run_realtime(self, stop: threading.Event, duration_s: float | None = None) -> int:
        """Step at the physics rate against the monotonic clock until ``stop`` is set; returns overruns.

        A cycle that starts more than 5 cycles late is skipped instead of caught up, so a stall of
        the host process shows up on the bus as a gap (like a real one) rather than a burst.
        """
        period = self.dt
        start = time.monotonic()
        next_time = start
        overruns = 0
        while not stop.is_set():
            if duration_s is not None and next_time - start >= duration_s:
                break
            self.step()
            next_time += period
            delay = next_time - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -5 * period:
                overruns += 1
                next_time = time.monotonic()
        return overruns
