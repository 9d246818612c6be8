"""Binds a :class:`DriverCore` to a python-can bus: receiving, sending and bus-state checks.

Two ways to run it: ``poll(now)`` drains the bus without blocking (lockstep tests, benchmarks), or
``start_receiver()`` runs a thread that feeds every frame to the core as it arrives (the ROS node).
All access to the core goes through one lock, so the node's timer and service callbacks may call
in from other threads.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Iterable, Sequence

import can

from .driver_core import Diagnostics, DriverCore, HopperReading, Mode

Clock = Callable[[], float]


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000, **kwargs: object) -> can.BusABC:
    """A python-can bus with a clear error naming interface and channel when it cannot be opened."""
    options = dict(kwargs)
    if interface not in ("virtual", "udp_multicast"):
        options.setdefault("bitrate", bitrate)
    try:
        return can.Bus(interface=interface, channel=channel, **options)
    except (can.CanError, OSError, ValueError, ImportError) as error:
        raise RuntimeError(f"cannot open CAN bus interface={interface!r} channel={channel!r}: {error}") from error


class CanLink:
    """One driver core on one bus.

    The core's clock is ``clock`` (wall time by default) for ticks and commands, and a frame's own
    ``timestamp`` for the frame: the kernel's receive time on socketcan, the send time on a virtual
    bus, the emulated time in lockstep. So a host stall that queues frames and then reads them at
    once does not squeeze their intervals (rates and stuck-sensor checks stay right), while their
    age at the next tick still shows the stall. A timestamp on another clock (more than
    ``max_clock_skew_s`` away) is replaced by the read time.
    """

    def __init__(self, bus: can.BusABC, core: DriverCore, clock: Clock = time.time, max_clock_skew_s: float = 1.0) -> None:
        self.bus = bus
        self.core = core
        self.clock = clock
        self.lock = threading.RLock()
        self.frames_sent = 0
        self.send_failures = 0
        self.max_clock_skew_s = max_clock_skew_s
        self.foreign_timestamps = 0
        self._receiver: threading.Thread | None = None
        self._stop = threading.Event()
        self.on_frame_hook: Callable[[can.Message, float], None] | None = None

    # ---------------------------------------------------------------- sending
    def _send(self, frames: Iterable[can.Message], now: float) -> None:
        for frame in frames:
            try:
                self.bus.send(frame, timeout=0.002)
                self.frames_sent += 1
            except can.CanError as error:
                self.send_failures += 1
                # A failed send is itself bus trouble; the zero-torque frames the fault produces may
                # fail too, which is why the board's own receive timeout backs the driver up.
                for retry in self.core.on_bus_error(f"send of frame 0x{frame.arbitration_id:03X} failed: {error}", now):
                    try:
                        self.bus.send(retry, timeout=0.002)
                    except can.CanError:
                        pass

    def _now(self, now: float | None) -> float:
        return self.clock() if now is None else now

    # ---------------------------------------------------------------- driver operations
    def start(self, now: float | None = None) -> None:
        with self.lock:
            t = self._now(now)
            self._send(self.core.start(t), t)

    def tick(self, now: float | None = None) -> HopperReading | None:
        """Bus-state check, core tick; returns the fresh reading (None while stale or incomplete)."""
        with self.lock:
            t = self._now(now)
            state = getattr(self.bus, "state", can.BusState.ACTIVE)
            if state == can.BusState.ERROR and self.core.mode == Mode.ACTIVE:
                self._send(self.core.on_bus_error("controller is bus-off (BusState.ERROR)", t), t)
            self._send(self.core.tick(t), t)
            return self.core.fresh_reading(t)

    def command(self, hip: float, knee: float, now: float | None = None) -> None:
        with self.lock:
            t = self._now(now)
            self._send(self.core.command(hip, knee, t), t)

    def estop(self, reason: str = "e-stop requested", now: float | None = None) -> None:
        with self.lock:
            t = self._now(now)
            self._send(self.core.estop(reason), t)

    def rearm(self, now: float | None = None) -> tuple[bool, str]:
        with self.lock:
            t = self._now(now)
            ok, message, frames = self.core.rearm(t)
            self._send(frames, t)
            return ok, message

    def hold_posture(self, angles: Sequence[float], now: float | None = None) -> tuple[bool, str]:
        with self.lock:
            t = self._now(now)
            ok, message, frames = self.core.hold_posture(angles, t)
            self._send(frames, t)
            return ok, message

    def release_posture(self, now: float | None = None) -> tuple[bool, str]:
        with self.lock:
            t = self._now(now)
            ok, message, frames = self.core.release_posture(t)
            self._send(frames, t)
            return ok, message

    def shutdown(self, now: float | None = None) -> None:
        self.stop_receiver()
        with self.lock:
            t = self._now(now)
            self._send(self.core.shutdown(), t)

    def diagnostics(self, now: float | None = None) -> Diagnostics:
        with self.lock:
            return self.core.diagnostics(self._now(now))

    def reading(self, now: float | None = None) -> HopperReading | None:
        with self.lock:
            return self.core.fresh_reading(self._now(now))

    # ---------------------------------------------------------------- receiving
    def feed(self, msg: can.Message, now: float | None = None) -> None:
        with self.lock:
            t = self._now(now)
            if msg.timestamp:
                if abs(msg.timestamp - t) <= self.max_clock_skew_s:
                    t = min(msg.timestamp, t)
                else:
                    self.foreign_timestamps += 1
            if self.on_frame_hook is not None:
                self.on_frame_hook(msg, t)
            self._send(self.core.on_frame(msg, t), t)

    def poll(self, now: float | None = None) -> int:
        """Feed every frame waiting on the bus; returns how many."""
        count = 0
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                return count
            self.feed(msg, now)
            count += 1

    def start_receiver(self) -> None:
        if self._receiver is not None:
            return
        self._stop.clear()
        self._receiver = threading.Thread(target=self._receive_loop, name="can-receiver", daemon=True)
        self._receiver.start()

    def stop_receiver(self) -> None:
        if self._receiver is None:
            return
        self._stop.set()
        self._receiver.join(timeout=1.0)
        self._receiver = None

    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except can.CanError as error:
                with self.lock:
                    t = self.clock()
                    self._send(self.core.on_bus_error(f"receive failed: {error}", t), t)
                time.sleep(0.01)
                continue
            if msg is not None:
                self.feed(msg)
