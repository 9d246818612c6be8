"""Encoder zero calibration: drive both joints slowly into their mechanical stops.

The encoder zero is wherever the motor was at board reset, so joint angle = motor revolutions x
2 pi / gear - offset needs the offset found again after every reset. With the base held still on
the rail (foot in the air), each joint is driven at a slow, torque-limited speed towards a stop
whose angle is known; when it has stalled there for ``stall_time_s`` the raw geared angle at the
stop gives offset = raw angle - stop angle. The offsets are written to a YAML file that
``driver_node`` loads (parameter ``calibration_file``).

``calibrate`` console script: ``--emulate`` runs against the in-process emulated robot (its base
clamped on a stand), otherwise against the board on ``--interface``/``--channel``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT

from .conversions import DEFAULT_HEIGHT_INTERCEPT, DEFAULT_HEIGHT_SLOPE, Calibration, FloatArray
from .driver_core import DriverConfig, HopperReading

CALIBRATION_KEYS = ("joint_offsets", "height_intercept", "height_slope")


@dataclass(frozen=True)
class CalibrationSettings:
    """How to find the stops. The stop angles are the robot's; measure them once per robot."""

    stop_angles: tuple[float, float] = (-1.0, -0.5)  # hip, knee at the stops driven into [rad]
    directions: tuple[int, int] = (-1, -1)  # -1: towards decreasing angle
    speed: float = 1.0  # rad/s
    max_torque: float = 0.3  # N m while searching
    rate_gain: float = 0.05  # N m per rad/s of speed error
    integral_gain: float = 0.5  # N m per rad of accumulated speed error (holds against gravity)
    stall_rate: float = 0.05  # rad/s
    stall_time_s: float = 0.3
    hold_torque: float = 0.12  # N m pressing on the stop while the angle is read (less squeeze)
    settle_time_s: float = 0.2
    timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if any(d not in (-1, 1) for d in self.directions):
            raise ValueError(f"calibration directions must be -1 or +1, not {self.directions}")
        for name in ("speed", "max_torque", "rate_gain", "integral_gain", "stall_rate", "stall_time_s", "hold_torque",
                     "settle_time_s", "timeout_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"calibration setting {name} must be > 0, not {getattr(self, name)!r}")


@dataclass
class StopSearch:
    """Controller of the search: reading (with zero offsets) -> torque; ``offsets`` when done."""

    settings: CalibrationSettings = field(default_factory=CalibrationSettings)
    control_period_s: float = 0.01
    elapsed_s: float = 0.0
    stalled_s: FloatArray = field(default_factory=lambda: np.zeros(2))
    raw_at_stop: list[float | None] = field(default_factory=lambda: [None, None])
    _moved: FloatArray = field(default_factory=lambda: np.zeros(2))
    _integral: FloatArray = field(default_factory=lambda: np.zeros(2))
    _settled_s: FloatArray = field(default_factory=lambda: np.full(2, -1.0))  # < 0: still searching

    @property
    def done(self) -> bool:
        return all(v is not None for v in self.raw_at_stop)

    @property
    def offsets(self) -> tuple[float, float]:
        if not self.done:
            raise RuntimeError("the stop search has not finished")
        return tuple(float(raw - stop) for raw, stop in zip(self.raw_at_stop, self.settings.stop_angles))  # type: ignore[return-value]

    def __call__(self, reading: HopperReading) -> FloatArray:
        s, dt = self.settings, self.control_period_s
        self.elapsed_s += dt
        if self.elapsed_s > s.timeout_s:
            missing = [name for name, v in zip(("hip", "knee"), self.raw_at_stop) if v is None]
            raise TimeoutError(f"calibration: no stall at the {' and '.join(missing)} stop within {s.timeout_s} s")
        x = reading.x
        angles, rates = np.array([x[PHI_H], x[PHI_K]]), np.array([x[PHI_H_DOT], x[PHI_K_DOT]])
        direction = np.asarray(s.directions, dtype=float)
        error = direction * s.speed - rates
        self._integral = np.clip(self._integral + s.integral_gain * error * dt, -s.max_torque, s.max_torque)
        torque = np.clip(s.rate_gain * error + self._integral, -s.max_torque, s.max_torque)
        self._moved += np.abs(rates) * dt
        for i in range(2):
            if self.raw_at_stop[i] is not None or self._settled_s[i] >= 0:
                # On its stop: press lightly (a stiff stop still gives a little) and read the angle.
                torque[i] = direction[i] * s.hold_torque
                if self.raw_at_stop[i] is None:
                    self._settled_s[i] += dt
                    if self._settled_s[i] >= s.settle_time_s:
                        self.raw_at_stop[i] = float(angles[i])
                continue
            stalled = abs(rates[i]) < s.stall_rate and self._moved[i] > 0.0
            self.stalled_s[i] = self.stalled_s[i] + dt if stalled else 0.0
            if self.stalled_s[i] >= s.stall_time_s:
                self._settled_s[i] = 0.0
        return torque


def calibration_driver_config(base: DriverConfig | None = None) -> DriverConfig:
    """The driver set-up for the search: the base sits on a stand, so it never falls freely."""
    base = base if base is not None else DriverConfig()
    from dataclasses import replace

    return replace(base, check_adc_stuck=False)


def save_calibration(path: str | os.PathLike[str], calibration: Calibration, note: str = "") -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    document = {
        "joint_offsets": [float(v) for v in calibration.joint_offsets],
        "height_intercept": float(calibration.height_intercept),
        "height_slope": float(calibration.height_slope),
        "note": note,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    with open(out, "w", encoding="utf-8") as f:
        f.write("# hopper_driver calibration: joint angle = motor revs * 2 pi / gear - joint_offsets[i]\n")
        yaml.safe_dump(document, f, sort_keys=False)
    return out


def load_calibration(path: str | os.PathLike[str]) -> Calibration:
    """A calibration written by :func:`save_calibration`; errors name the file and the field."""
    try:
        with open(path, encoding="utf-8") as f:
            document: Any = yaml.safe_load(f)
    except OSError as error:
        raise ValueError(f"calibration file {path}: cannot read it ({error})") from None
    except yaml.YAMLError as error:
        raise ValueError(f"calibration file {path}: not valid YAML ({error})") from None
    if not isinstance(document, dict) or "joint_offsets" not in document:
        raise ValueError(f"calibration file {path}: expected a mapping with joint_offsets [hip, knee]")
    offsets = document["joint_offsets"]
    numbers = isinstance(offsets, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in offsets)
    if not (numbers and len(offsets) == 2):
        raise ValueError(f"calibration file {path}: joint_offsets must be two numbers [hip, knee], not {offsets!r}")
    try:
        return Calibration(
            joint_offsets=(float(offsets[0]), float(offsets[1])),
            height_intercept=float(document.get("height_intercept", DEFAULT_HEIGHT_INTERCEPT)),
            height_slope=float(document.get("height_slope", DEFAULT_HEIGHT_SLOPE)),
            offsets_calibrated=True,
        )
    except (TypeError, ValueError) as error:
        raise ValueError(f"calibration file {path}: {error}") from None


def calibrate_emulated(
    settings: CalibrationSettings | None = None, seed: int = 0, stand_height: float = 0.4,
    start_pose: Sequence[float] = (0.4, 0.0, 1.0, 0.0, 1.55, 0.0, 0.0),
) -> tuple[Calibration, FloatArray]:
    """Run the search on the emulated robot on its stand: (calibration found, true offsets).

    Needs the hopper_emulator package (hopper_sim, PyBullet): not part of the robot's install.
    """
    from hopper_emulator.emulator import EmulatorConfig
    from hopper_emulator.lockstep import LockstepRig

    settings = settings if settings is not None else CalibrationSettings()
    with LockstepRig(calibration_driver_config(), EmulatorConfig(seed=seed), initial_state=start_pose,
                     calibration=Calibration()) as rig:
        rig.emulator.clamp_base(stand_height)
        if not rig.start():
            raise RuntimeError(f"calibration: driver start-up failed: {rig.core.reason}")
        search = StopSearch(settings, rig.control_period)
        while not search.done:
            rig.run(rig.control_period, search)
            if rig.core.mode.value != "active":
                raise RuntimeError(f"calibration: driver left active mode: {rig.core.reason}")
        rig.link.shutdown(rig.now)
        return Calibration().with_offsets(search.offsets), rig.emulator.true_joint_offsets()


def calibrate_on_bus(interface: str, channel: str, settings: CalibrationSettings | None = None) -> Calibration:
    """Run the search on a real bus in real time (the robot's base must be held on its stand)."""
    from .can_link import CanLink, open_bus
    from .driver_core import DriverCore

    settings = settings if settings is not None else CalibrationSettings()
    bus = open_bus(interface, channel)
    core = DriverCore(calibration_driver_config(), Calibration())
    link = CanLink(bus, core)
    try:
        link.start_receiver()
        link.start()
        period = core.config.control_period_s
        search = StopSearch(settings, period)
        deadline = time.monotonic()
        while not search.done:
            deadline += period
            time.sleep(max(0.0, deadline - time.monotonic()))
            reading = link.tick()
            if core.mode.value in ("safe", "estop"):
                raise RuntimeError(f"calibration: driver in safe mode: {core.reason}")
            if reading is not None and core.mode.value == "active":
                torque = search(reading)
                link.command(float(torque[0]), float(torque[1]))
        return Calibration().with_offsets(search.offsets)
    finally:
        link.shutdown()
        bus.shutdown()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Find the encoder zero offsets at the mechanical stops.")
    parser.add_argument("--output", default="hopper_calibration.yaml", help="YAML file to write")
    parser.add_argument("--emulate", action="store_true", help="calibrate the in-process emulated robot")
    parser.add_argument("--interface", default="socketcan")
    parser.add_argument("--channel", default="can0")
    parser.add_argument("--hip-stop", type=float, default=CalibrationSettings.stop_angles[0])
    parser.add_argument("--knee-stop", type=float, default=CalibrationSettings.stop_angles[1])
    parser.add_argument("--seed", type=int, default=0, help="emulator seed (with --emulate)")
    args = parser.parse_args(argv)
    settings = CalibrationSettings(stop_angles=(args.hip_stop, args.knee_stop))
    try:
        if args.emulate:
            calibration, truth = calibrate_emulated(settings, seed=args.seed)
            note = f"emulated robot (true offsets {truth[0]:.5f}, {truth[1]:.5f})"
        else:
            calibration = calibrate_on_bus(args.interface, args.channel, settings)
            note = f"{args.interface}:{args.channel}"
    except (RuntimeError, TimeoutError, ValueError) as error:
        print(f"calibrate: {error}", file=sys.stderr)
        return 1
    path = save_calibration(args.output, calibration, note=f"stops hip {args.hip_stop} rad, knee {args.knee_stop} rad; {note}")
    hip, knee = calibration.joint_offsets
    print(f"calibrate: offsets hip {hip:.5f} rad, knee {knee:.5f} rad -> {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
