"""The robot driver_node drives: the real one on a python-can bus, or the emulated one.

:func:`open_robot` builds either from the node's settings. Both answer the same calls: ``core`` and
``link`` (the :class:`~hopper_driver.driver_core.DriverCore` and its :class:`~hopper_driver.can_link.CanLink`),
``start``, ``period`` (one control period: the driver's tick and, stepped emulation, the board's
cycles), ``close``; ``stepped`` says whether the robot's time is emulated (then ``now`` is it).
The emulated robot is :class:`hopper_emulator.emulated_link.EmulatedLink`, imported only when
``emulate`` is true: the real robot's install has neither hopper_emulator, hopper_sim nor PyBullet.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Iterator

from .can_link import CanLink, open_bus
from .conversions import Calibration
from .driver_core import DriverConfig, DriverCore, HopperReading
from .driver_settings import DriverNodeSettings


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
