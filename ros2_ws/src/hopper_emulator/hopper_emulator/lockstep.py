"""The driver and the emulated robot on one in-process ``virtual`` CAN bus, stepped in emulated time.

Deterministic: the emulator's board cycle (1 ms) is the clock; after each cycle the driver drains
the bus, and every control period it ticks and (given a controller) answers the fresh state with a
command that reaches the board in the next cycle, like a real host with a 1 ms bus round trip.
Used by the tests, the benchmark and ``calibrate --emulate``.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass, field
from typing import Callable, Sequence

import can
import numpy as np

from hopper_driver.can_link import CanLink
from hopper_driver.conversions import Calibration, FloatArray
from hopper_driver.driver_core import DriverConfig, DriverCore, HopperReading, Mode

from .emulator import Emulator, EmulatorConfig
from .inprocess_bus import InProcessBus

Controller = Callable[[HopperReading], Sequence[float]]

_channel_counter = itertools.count()


def unique_virtual_channel(prefix: str = "hopper") -> str:
    """A virtual-bus channel name no other rig in this process uses."""
    return f"{prefix}-{os.getpid()}-{next(_channel_counter)}"


@dataclass
class RigTrace:
    """What a run produced, one row per control period."""

    time: list[float] = field(default_factory=list)
    readings: list[HopperReading | None] = field(default_factory=list)
    true_states: list[FloatArray] = field(default_factory=list)
    commands: list[FloatArray] = field(default_factory=list)
    modes: list[Mode] = field(default_factory=list)


class LockstepRig:
    """Emulator + :class:`CanLink` + :class:`DriverCore` on one virtual channel.

    ``calibration="oracle"`` gives the driver the offsets the emulator's encoder zero implies
    (what a perfect ``calibrate`` run finds); pass a :class:`Calibration` to use another.
    ``transport="virtual"``: python-can's virtual bus on ``channel``, where any other virtual bus
    on that channel sees the frames (tests sniff it); ``"in_process"``: an
    :class:`~hopper_emulator.inprocess_bus.InProcessBus` pair, the same frames without python-can's
    copies (driver_node's stepped emulation).
    """

    def __init__(
        self,
        driver_config: DriverConfig | None = None,
        emulator_config: EmulatorConfig | None = None,
        initial_state: Sequence[float] | None = None,
        calibration: Calibration | str = "oracle",
        channel: str | None = None,
        transport: str = "virtual",
    ) -> None:
        self.channel = channel or unique_virtual_channel()
        # Frames keep the emulator's time stamps: the driver reads emulated, not wall, time.
        if transport == "virtual":
            self.emulator_bus: can.BusABC = can.Bus(interface="virtual", channel=self.channel, preserve_timestamps=True)
            self.driver_bus: can.BusABC = can.Bus(interface="virtual", channel=self.channel, preserve_timestamps=True)
        elif transport == "in_process":
            self.emulator_bus, self.driver_bus = InProcessBus.pair(self.channel)
        else:
            raise ValueError(f"transport must be 'virtual' or 'in_process', not {transport!r}")
        self.emulator = Emulator(self.emulator_bus, emulator_config, state=initial_state)
        if isinstance(calibration, str):
            if calibration != "oracle":
                raise ValueError(f"calibration must be a Calibration or 'oracle', not {calibration!r}")
            calibration = Calibration().with_offsets(self.emulator.true_joint_offsets())
        self.core = DriverCore(driver_config, calibration)
        self.link = CanLink(self.driver_bus, self.core, clock=lambda: self.emulator.time)
        self.control_period = self.core.config.control_period_s
        self._cycles_per_period = int(round(self.control_period / self.emulator.dt))
        self._cycle = 0
        self.last_reading: HopperReading | None = None

    @property
    def now(self) -> float:
        return self.emulator.time

    def cycle(self) -> None:
        """One board cycle and the driver's reception of its frames."""
        self.emulator.step()
        self.link.poll(self.now)
        self._cycle += 1

    def start(self, timeout_s: float = 0.5) -> bool:
        """Run the start-up sequence until the driver is ACTIVE (True) or gives up (False)."""
        self.link.start(self.now)
        for _ in range(int(round(timeout_s / self.emulator.dt)) + 1):
            self.cycle()
            if self._cycle % self._cycles_per_period == 0:
                self.last_reading = self.link.tick(self.now)
            if self.core.mode != Mode.STARTING:
                break
        return self.core.mode == Mode.ACTIVE

    def run(self, duration_s: float, controller: Controller | None = None, trace: RigTrace | None = None) -> RigTrace:
        """Advance ``duration_s``; each control period tick, and command ``controller(reading)``."""
        trace = trace if trace is not None else RigTrace()
        for _ in range(int(round(duration_s / self.emulator.dt))):
            self.cycle()
            if self._cycle % self._cycles_per_period:
                continue
            reading = self.link.tick(self.now)
            self.last_reading = reading
            command = np.zeros(2)
            if controller is not None and reading is not None:
                command = np.asarray(controller(reading), dtype=float)
                self.link.command(float(command[0]), float(command[1]), self.now)
            trace.time.append(self.now)
            trace.readings.append(reading)
            trace.true_states.append(self.emulator.state)
            trace.commands.append(command)
            trace.modes.append(self.core.mode)
        return trace

    def period(self, reading_age_cycles: int = 0) -> HopperReading | None:
        """One control period of board cycles as driver_node's stepped loop runs it: the driver ticks
        ``reading_age_cycles`` cycles before the period ends, so the reading the loop then publishes is
        that old, and a controller's answer, applied after the period, acts that much later than on a
        fresh reading. The tick is placed from this period's start, not from the board's power-on
        count, so the age does not depend on how many cycles the start-up took."""
        cycles = self._cycles_per_period
        if not 0 <= reading_age_cycles < cycles:
            raise ValueError(f"reading_age_cycles must be in [0, {cycles - 1}], not {reading_age_cycles!r}")
        for i in range(cycles):
            self.cycle()
            if i == cycles - 1 - reading_age_cycles:
                self.last_reading = self.link.tick(self.now)
        return self.last_reading

    def close(self) -> None:
        self.emulator_bus.shutdown()
        self.driver_bus.shutdown()
        self.emulator.physics.sim.close()

    def __enter__(self) -> "LockstepRig":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
