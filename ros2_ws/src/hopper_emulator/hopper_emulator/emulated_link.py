"""The emulated robot behind ``driver_node emulate:=true``: the board, its bus and the driver's core built
from the node's parameters, the floor and the operator's hands set up, and the emulated time stepped.

``emulator_clock: stepped`` is a :class:`~hopper_emulator.lockstep.LockstepRig` on an in-process bus:
the driver's 100 Hz loop advances the board 10 x 1 ms per period, so the robot's time is immune to host
stalls. Each period's state is read ``emulator_latency_ms`` before the period ends and the controller's
answer acts from the period's end on, so the stepped robot has that much latency on top of the bus's
1 ms, a hidden truth like the damping (a real host's bus, DDS and controller time). ``threaded``: the
board runs on its own thread against the wall clock on a ``virtual`` bus (true concurrency; it jitters
with host load). Without a ``calibration_file`` the driver gets the offsets a
perfect ``calibrate`` run finds on the emulated board.

driver_node imports this module only when ``emulate`` is true: the real robot's driver runs without it
(and without hopper_sim and PyBullet).
"""

from __future__ import annotations

import sys
import threading
import time

import can

from hopper_common.node_parameters import ParameterError
from hopper_driver.can_link import CanLink
from hopper_driver.conversions import Calibration
from hopper_driver.driver_core import DriverConfig, DriverCore, HopperReading
from hopper_driver.driver_settings import NODE_NAME, DriverNodeSettings
from hopper_sim.moving_floor import MovingFloor

from .emulator import Emulator, EmulatorConfig
from .lockstep import LockstepRig, unique_virtual_channel


def emulator_config(settings: DriverNodeSettings) -> EmulatorConfig:
    """The emulated robot's hidden truths from the node's ``emulator_*`` parameters."""
    damping = tuple(float(v) for v in settings.emulator_joint_damping)
    return EmulatorConfig(robot=str(settings.emulator_robot), seed=int(settings.emulator_seed),
                          joint_damping=None if min(damping) < 0 else damping,  # type: ignore[arg-type]
                          torque_scale=float(settings.emulator_torque_scale))


class EmulatedLink:
    """The emulated robot, its bus and the driver's core and link on it, as driver_node runs them."""

    def __init__(self, settings: DriverNodeSettings, config: DriverConfig, calibration: Calibration | None) -> None:
        self.settings = settings
        self.rig: LockstepRig | None = None
        self.stepped = settings.emulator_clock == "stepped"
        # The board cycle is 1 ms (EmulatorConfig.physics_substep_s), so the latency's milliseconds are cycles.
        self._reading_age_cycles = int(settings.emulator_latency_ms)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._published_terrain: tuple[float, float] | None = None
        state = [float(v) for v in settings.emulator_initial_state]
        if self.stepped:
            self.rig = LockstepRig(config, emulator_config(settings), initial_state=state,
                                   calibration=calibration if calibration is not None else "oracle", transport="in_process")
            self.core, self.link, self.bus, self.emulator = self.rig.core, self.rig.link, self.rig.driver_bus, self.rig.emulator
        else:
            self.bus, oracle = self._threaded(settings, state)
            self.core = DriverCore(config, calibration if calibration is not None else oracle)
            self.link = CanLink(self.bus, self.core)
        self._set_up_floor(settings)
        self._set_up_hold(settings)

    def _threaded(self, settings: DriverNodeSettings, state: list[float]) -> tuple[can.BusABC, Calibration]:
        # The board thread must run every millisecond: shorten the interpreter's 5 ms GIL slice.
        sys.setswitchinterval(0.0005)
        channel = unique_virtual_channel("driver_node")
        self._emulator_bus = can.Bus(interface="virtual", channel=channel)
        self.emulator = Emulator(self._emulator_bus, emulator_config(settings), state=state)
        self.emulator.hold(state)  # from its first cycle on (see _set_up_hold)
        self._thread = threading.Thread(target=self.emulator.run_realtime, args=(self._stop,), name="emulator", daemon=True)
        self._thread.start()
        return can.Bus(interface="virtual", channel=channel), Calibration().with_offsets(self.emulator.true_joint_offsets())

    def _set_up_floor(self, p: DriverNodeSettings) -> None:
        try:
            if p.emulator_moving_floor_hz > 0:
                self.emulator.set_moving_floor(MovingFloor(
                    p.emulator_moving_floor_hz, tuple(p.emulator_moving_floor_slopes), p.emulator_moving_floor_pivot_x,
                    p.emulator_floor_height, p.emulator_moving_floor_phase))
            else:
                self.emulator.set_terrain(p.emulator_floor_height, p.emulator_slope)
        except ValueError as error:  # nothing runs yet: close what the set-up opened
            if self.rig is not None:
                self.rig.close()
            else:
                self._close_emulator()
                self.bus.shutdown()
            raise ParameterError(f"{NODE_NAME} parameters emulator_floor_height/emulator_slope/emulator_moving_floor_*: "
                                 f"{error}") from None

    def _set_up_hold(self, p: DriverNodeSettings) -> None:
        """The test stand if asked for; and the operator's hands hold the emulated robot in its initial state
        until a controller's first command (or the hold service) takes over, so it never drops uncontrolled."""
        if p.emulator_test_stand > 0:
            try:
                self.emulator.test_stand(p.emulator_test_stand)
            except ValueError as error:
                self._close_emulator()
                raise ParameterError(f"{NODE_NAME} parameter emulator_test_stand: {error}") from None
        held = list(p.emulator_initial_state)
        if p.emulator_test_stand > 0:
            held[0], held[1] = p.emulator_test_stand, 0.0
        self.emulator.hold(held)

    @property
    def now(self) -> float:
        """The emulated time [s]."""
        return self.emulator.time

    def new_terrain(self) -> tuple[float, float] | None:
        """The floor (height, slope) when it differs from the one this last returned, else None."""
        terrain = self.emulator.terrain
        current = (float(terrain.floor_height), float(terrain.slope))
        if current == self._published_terrain:
            return None
        self._published_terrain = current
        return current

    def release_initial_hold(self) -> bool:
        """The start-up hold lets go (True if it held): a controller answered or the operator took over."""
        if self.emulator.held_state is None:
            return False
        self.emulator.hold(None)
        return True

    def operator_hold(self, holding: bool) -> None:
        """The emulated operator holds the base at the start height while the leg is held, lets go at the release."""
        if self.settings.emulator_operator:
            self.emulator.clamp_base(float(self.settings.emulator_initial_state[0]) if holding else None)

    def start(self) -> str | None:
        """Start the driver on the emulated board; the reason when the stepped start-up failed."""
        if self.rig is not None:
            return None if self.rig.start() else self.core.reason
        self.link.start_receiver()
        self.link.start()
        return None

    def period(self, period_s: float) -> HopperReading | None:
        """One control period: the stepped board's ten cycles and the driver's tick; the threaded one's tick."""
        if self.rig is not None:
            if abs(period_s - self.rig.control_period) > 1e-12:
                raise ValueError(f"the stepped robot runs whole control periods ({self.rig.control_period} s), not {period_s} s")
            return self.rig.period(self._reading_age_cycles)
        return self.link.tick()

    def close(self) -> None:
        """After the link shut down: the board takes the disable frames, then everything closes."""
        if self.rig is not None:
            self.rig.cycle()
            self.rig.close()
            return
        time.sleep(0.005)  # let the emulated board take the disable frames
        self._close_emulator()
        self.bus.shutdown()

    def _close_emulator(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._emulator_bus.shutdown()
            self.emulator.physics.sim.close()
