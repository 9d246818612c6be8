"""Fault injection of the emulated board: dropped and delayed frames, stuck sensors, OptoForce
checksum errors, an error code in the status and CAN error frames, and the board's way out to the bus.

A mixin of :class:`hopper_emulator.emulator.Emulator`, which owns the state it reads and writes (set up
in its constructor) and draws every random number from the emulator's one seeded Generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import can
import numpy as np

from hopper_driver.conversions import FloatArray

SENSORS = ("position", "velocity", "adc", "optoforce", "current")


@dataclass
class _Frame:
    release_time: float
    msg: can.Message


class FaultInjection:
    """What a test or benchmark injects into the emulated board, and where frames leave it."""

    bus: can.BusABC
    rng: np.random.Generator
    time: float
    frames_sent: int
    drop_probability: dict[int | None, float]
    delay_s: dict[int | None, float]
    stuck: set[str]
    _stuck_values: dict[str, object]
    checksum_error_probability: float
    forced_error_code: int | None
    _delayed: list[_Frame]

    def inject_drop(self, frame_id: int | None = None, probability: float = 1.0) -> None:
        """Drop frames of ``frame_id`` (None: every frame) with ``probability``."""
        self.drop_probability[frame_id] = float(probability)

    def inject_delay(self, frame_id: int | None = None, delay_s: float = 0.02) -> None:
        """Hold frames of ``frame_id`` (None: every frame) for ``delay_s`` before they reach the bus."""
        self.delay_s[frame_id] = float(delay_s)

    def inject_stuck(self, sensor: str) -> None:
        """Freeze a sensor: ``position``, ``velocity``, ``adc``, ``current`` or ``optoforce`` (repeats its packet)."""
        if sensor not in SENSORS:
            raise ValueError(f"unknown sensor {sensor!r}; choose one of {SENSORS}")
        self.stuck.add(sensor)

    def inject_checksum_errors(self, probability: float = 1.0) -> None:
        self.checksum_error_probability = float(probability)

    def inject_board_error(self, code: int) -> None:
        """Report error ``code`` (1-7) in the status byte until cleared."""
        if not 1 <= code <= 7:
            raise ValueError(f"board error code must be 1-7, not {code}")
        self.forced_error_code = code

    def inject_error_frames(self, count: int = 1) -> None:
        for _ in range(count):
            self._put(can.Message(arbitration_id=0, is_error_frame=True, is_extended_id=False, dlc=0))


    def clear_faults(self) -> None:
        self.drop_probability.clear()
        self.delay_s.clear()
        self.stuck.clear()
        self._stuck_values.clear()
        self.checksum_error_probability = 0.0
        self.forced_error_code = None


    def _maybe_stuck(self, sensor: str, values: FloatArray) -> FloatArray:
        if sensor in self.stuck:
            return self._stuck_values.setdefault(sensor, np.array(values, dtype=float))  # type: ignore[return-value]
        return np.asarray(values, dtype=float)


    def _put(self, msg: can.Message) -> None:
        fid = None if msg.is_error_frame else msg.arbitration_id
        drop = self.drop_probability.get(fid, self.drop_probability.get(None, 0.0))
        if drop > 0 and self.rng.random() < drop:
            return
        delay = self.delay_s.get(fid, self.delay_s.get(None, 0.0))
        if delay > 0:
            self._delayed.append(_Frame(self.time + delay, msg))
            return
        self._send(msg)

    def _release_delayed(self) -> None:
        if not self._delayed:
            return
        due = [f for f in self._delayed if f.release_time <= self.time + 1e-12]
        self._delayed = [f for f in self._delayed if f.release_time > self.time + 1e-12]
        for frame in due:
            self._send(frame.msg)

    def _send(self, msg: can.Message) -> None:
        # The emulated time; a bus that does not preserve timestamps puts its own send time there.
        msg.timestamp = self.time
        try:
            self.bus.send(msg)
            self.frames_sent += 1
        except can.CanError:
            pass  # a full or closed bus loses the frame, as a real one would

