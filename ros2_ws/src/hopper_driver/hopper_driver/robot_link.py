"""The robot driver_node drives: the real one on a python-can bus, or the emulated one.

:func:`open_robot` builds either from the node's settings. Both answer the same calls: ``core`` and
``link`` (the :class:`~hopper_driver.driver_core.DriverCore` and its :class:`~hopper_driver.can_link.CanLink`),
``start``, ``period`` (one control period: the driver's tick and, stepped emulation, the board's
cycles), ``close``; ``stepped`` says whether the robot's time is emulated (then ``now`` is it).
:func:`control_periods` is the loop's schedule, :class:`SubscriberWait` its wait for the first
subscribers, :class:`StateStamps` the stamps of its states, :class:`ModeChanges` the core's mode changes
it reports, :func:`set_operator_hold` the hold service's sequence on either robot, and
:func:`start_failure_lines` what the node says when the robot cannot be opened. Pure: no rclpy.
The emulated robot is :class:`hopper_emulator.emulated_link.EmulatedLink`, imported only when
``emulate`` is true: the real robot's install has neither hopper_emulator, hopper_sim nor PyBullet.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Iterator

from .can_link import CanLink, open_bus
from .conversions import Calibration
from .driver_core import DriverConfig, DriverCore, HopperReading, Mode
from .driver_settings import NODE_NAME, DriverNodeSettings


class RealRobot:
    """The driver on the robot's CAN bus (``interface``/``channel``/``bitrate``); its time is the wall's."""

    stepped = False
    emulator = None

    def __init__(self, settings: DriverNodeSettings, config: DriverConfig, calibration: Calibration | None) -> None:
        self.bus = open_bus(settings.interface, settings.channel, settings.bitrate)
        self.core = DriverCore(config, calibration if calibration is not None else Calibration())
        self.link = CanLink(self.bus, self.core)

    def start(self) -> str | None:
        self.link.start_receiver()
        self.link.start()
        return None

    def period(self, period_s: float) -> HopperReading | None:
        return self.link.tick()

    def release_initial_hold(self) -> bool:
        return False

    def operator_hold(self, holding: bool) -> None:
        """The real robot's operator holds its base by hand: nothing to emulate."""

    def close(self) -> None:
        time.sleep(0.005)  # the disable frames leave before the bus closes
        self.bus.shutdown()


def open_robot(settings: DriverNodeSettings, config: DriverConfig) -> Any:
    """The real or (``emulate``) the emulated robot, with the ``calibration_file``'s offsets if one is named."""
    calibration = None
    if settings.calibration_file:
        from .calibrate import load_calibration

        calibration = load_calibration(settings.calibration_file)
    if not settings.emulate:
        return RealRobot(settings, config, calibration)
    try:
        from hopper_emulator.emulated_link import EmulatedLink
    except ImportError as error:
        raise RuntimeError(
            f"emulate:=true needs the emulated robot (hopper_emulator, with hopper_sim and PyBullet), not importable here: {error}"
        ) from None
    return EmulatedLink(settings, config, calibration)


def start_failure_lines(error: Exception) -> list[str]:
    """driver_node's stderr when it cannot start: the error, and after a bus that would not open
    (:func:`~hopper_driver.can_link.open_bus`) the way to the emulated robot."""
    lines = [f"{NODE_NAME}: {error}"]
    if "cannot open CAN bus" in str(error):
        lines.append(f"{NODE_NAME}: for the emulated robot run with -p emulate:=true")
    return lines


def set_operator_hold(robot: Any, holding: bool, angles: tuple[float, ...]) -> tuple[bool, str, bool]:
    """The hold service on ``robot``: hold the joints at ``angles`` (or release them); the start-up hold
    lets go either way (the operator's hold takes over from it); the emulated operator's hands follow a
    hold that took. Returns (ok, message, whether the start-up hold let go)."""
    ok, message = robot.link.hold_posture(angles) if holding else robot.link.release_posture()
    released = robot.release_initial_hold()
    if ok:
        robot.operator_hold(holding)
    return ok, message, released


class SubscriberWait:
    """``wait_for_subscribers``: nothing is published until that many subscribers matched the states
    (e.g. the policy and a recorder, so a recorded episode starts with an answered state); once they
    did, the loop never waits again."""

    def __init__(self, wanted: int) -> None:
        self.wanted = wanted

    def waiting(self, matched: Callable[[], int]) -> bool:
        """Whether to wait this period; ``matched`` (the count of subscribers) is asked only while waiting."""
        if self.wanted > 0 and matched() >= self.wanted:
            self.wanted = 0
        return self.wanted > 0


class StateStamps:
    """The stamps of the published states, strictly increasing: ``steps`` counts control periods from 0
    (0, 10 ms, 20 ms, ... like sim_node's clock), ``ros_time`` takes the node's clock."""

    def __init__(self, period_ns: int, source: str) -> None:
        if source not in ("steps", "ros_time"):
            raise ValueError(f"stamp source must be 'steps' or 'ros_time', not {source!r}")
        self.period_ns = period_ns
        self.from_steps = source == "steps"
        self.published = 0
        self.last_ns = -1

    def next(self, now_ns: int) -> int:
        """The stamp of the next state, ``now_ns`` being the node clock's time."""
        stamp_ns = self.published * self.period_ns if self.from_steps else now_ns
        self.last_ns = max(stamp_ns, self.last_ns + 1)
        self.published += 1
        return self.last_ns


class ModeChanges:
    """The core's mode as the loop last reported it."""

    def __init__(self, core: DriverCore) -> None:
        self.core = core
        self.last = core.mode

    def changed(self) -> tuple[str, bool] | None:
        """Once per change of mode: the line naming the new mode and its reason, and whether it is an
        error (SAFE, ESTOP); None while the mode stays."""
        if self.core.mode == self.last:
            return None
        self.last = self.core.mode
        return f"driver {self.core.mode.value}: {self.core.reason}", self.core.mode in (Mode.SAFE, Mode.ESTOP)


def control_periods(period_s: float, stop: threading.Event) -> Iterator[None]:
    """Once per ``period_s`` of the monotonic clock until ``stop`` is set; after a stall of more than
    five periods the schedule restarts instead of bursting to catch up."""
    deadline = time.monotonic()
    while not stop.is_set():
        deadline += period_s
        delay = deadline - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -5 * period_s:
            deadline = time.monotonic()
        yield
