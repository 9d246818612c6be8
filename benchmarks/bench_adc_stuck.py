#!/usr/bin/env python3
"""Rail-ADC-stuck check on the emulated robot: false trips at rest and detections of a frozen ADC.

1. Stop/kill cycles (lockstep, emulated time): the PD hop for ``--hop`` s from a drop, then the
   controller stops and the base comes to rest for ``--rest`` s; odd cycles send nothing (a killed
   controller: the driver's command goes stale, zero torque), even ones send zero torque every
   period (an e-stopped policy_node). Every stuck verdict of the check after the stop is a false
   trip, counted also when another fault (a joint limit of the folding leg) latched the driver first.
2. Detections: the same hop with the emulated ADC frozen at a random moment of it; counts the runs
   where the driver latched "rail height ADC stuck" within ``--detect-window`` s, and the delay.
3. Resting ADC replay: the emulated ADC model (noise, 12-bit codes) of a still base fed straight to
   the check for ``--replay`` s at heights spread over one code, with no foot contact.
4. Falls: ``--falls`` runs of 20 s from the start posture, each a random torque (80 %) or zero held
   for ~0.3 s at a time, the driver's joint limits opened so the leg folds and the base lands on its
   hip or knee sphere again and again; every stuck verdict of the check is a false trip.

Run: OMP_NUM_THREADS=1 PYTHONPATH=ros2_ws/src/hopper_common:ros2_ws/src/hopper_sim:ros2_ws/src/hopper_driver:ros2_ws/src/hopper_emulator \\
     python benchmarks/bench_adc_stuck.py [--cycles 20] [--detections 20]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from hopper_common.policy.pd_hop import PdHopPolicy
from hopper_common.robot import REAL
from hopper_driver.adc_stuck import AdcStuckCheck
from hopper_driver.conversions import DEFAULT_HEIGHT_INTERCEPT, DEFAULT_HEIGHT_SLOPE
from hopper_driver.driver_core import DriverConfig, Mode
from hopper_emulator.emulator import EmulatorConfig
from hopper_emulator.lockstep import LockstepRig

DROP = [0.2, 0.0, 1.3, 0.0, 2.3, 0.0]
ADC_WORDS = "rail height ADC stuck"


def hop_controller():
    policy = PdHopPolicy.for_robot(REAL)
    return lambda reading: np.clip(policy.output(reading.x).u, -REAL.max_torque, REAL.max_torque)


def count_verdicts(rig: LockstepRig) -> list[float]:
    """Times the ADC check itself reports a stuck ADC, in any driver mode (a SAFE driver from another
    fault still feeds it every sample but would not latch on it); the check restarts after each."""
    check, verdicts = rig.core._adc_stuck, []
    update = check.update

    def counted(t: float, *args: float) -> str | None:
        reason = update(t, *args)
        if reason is not None:
            verdicts.append(t)
            check.reset()
        return reason

    check.update = counted  # type: ignore[method-assign]
    return verdicts


def stop_cycles(cycles: int, hop_s: float, rest_s: float) -> tuple[int, int, list[str]]:
    """(stuck verdicts of the check at rest, other latched faults, their reasons)."""
    false_trips, other, reasons = 0, 0, []
    for cycle in range(cycles):
        with LockstepRig(emulator_config=EmulatorConfig(seed=cycle), initial_state=DROP) as rig:
            verdicts = count_verdicts(rig)
            assert rig.start(), rig.core.reason
            rig.run(hop_s + 0.01 * cycle, hop_controller())
            if rig.core.mode != Mode.ACTIVE:
                other += 1
                reasons.append(f"cycle {cycle} during the hop: {rig.core.reason}")
                continue
            stopped_at = rig.now
            rig.run(rest_s, None if cycle % 2 else (lambda reading: [0.0, 0.0]))
            false_trips += sum(t > stopped_at for t in verdicts)
            if rig.core.mode != Mode.ACTIVE:
                other += ADC_WORDS not in rig.core.reason
                reasons.append(f"cycle {cycle} after the stop: {rig.core.reason}")
    return false_trips, other, reasons


def detections(runs: int, hop_s: float, window_s: float, rng: np.random.Generator) -> tuple[int, list[float]]:
    found, delays = 0, []
    for run in range(runs):
        with LockstepRig(emulator_config=EmulatorConfig(seed=100 + run), initial_state=DROP) as rig:
            assert rig.start(), rig.core.reason
            controller = hop_controller()
            rig.run(float(rng.uniform(0.1, hop_s)), controller)
            t0 = rig.now
            rig.emulator.inject_stuck("adc")
            while rig.now - t0 < window_s and rig.core.mode == Mode.ACTIVE:
                rig.run(0.01, controller)
            if ADC_WORDS in rig.core.reason:
                found += 1
                delays.append(rig.now - t0)
    return found, delays


def resting_replay(seconds: float, rng: np.random.Generator) -> tuple[int, int]:
    """(samples, trips) of the check on a still base's emulated ADC."""
    config, emulator = DriverConfig(), EmulatorConfig()
    lsb = emulator.adc_full_scale_v / (1 << emulator.adc_bits)
    samples, trips = 0, 0
    n = int(seconds * 1000 / 10)
    for k in range(10):
        check = AdcStuckCheck(config.adc_stuck_travel_m, config.contact_flag_lag_s, height_noise_m=config.height_noise_m)
        volts = (0.02 + k * lsb / 10 * abs(DEFAULT_HEIGHT_SLOPE) - DEFAULT_HEIGHT_INTERCEPT) / DEFAULT_HEIGHT_SLOPE
        codes = np.round((volts + rng.normal(0.0, emulator.adc_noise_v, n)) / lsb) * lsb
        for i, value in enumerate(codes):
            height = DEFAULT_HEIGHT_INTERCEPT + DEFAULT_HEIGHT_SLOPE * float(value)
            if check.update(i * 1e-3, float(value), height, False, 0.02) is not None:
                trips += 1
                check.reset()
        samples += n
    return samples, trips


def falls(runs: int, seconds: float, rng: np.random.Generator) -> tuple[int, int]:
    """(runs, stuck verdicts) of the check while random torques fold the leg under the base."""
    config = DriverConfig(hip_limits=(-9.0, 9.0), knee_limits=(-9.0, 9.0))
    trips = 0
    for run in range(runs):
        with LockstepRig(config, EmulatorConfig(seed=200 + run), initial_state=DROP) as rig:
            verdicts = count_verdicts(rig)
            assert rig.start(), rig.core.reason
            torque = [np.zeros(2)]

            def controller(reading: object) -> np.ndarray:
                if rng.random() < 0.03:  # a new torque every ~0.3 s
                    torque[0] = rng.uniform(-REAL.max_torque, REAL.max_torque, 2) * (rng.random() < 0.8)
                return torque[0]

            rig.run(seconds, controller)
            trips += len(verdicts)
    return runs, trips


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=20)
    parser.add_argument("--hop", type=float, default=1.0, help="[s] of hopping before each stop")
    parser.add_argument("--rest", type=float, default=4.0, help="[s] at rest after each stop")
    parser.add_argument("--detections", type=int, default=20)
    parser.add_argument("--detect-window", type=float, default=0.5)
    parser.add_argument("--replay", type=float, default=600.0, help="[s] of resting ADC fed to the check")
    parser.add_argument("--falls", type=int, default=20, help="runs of 20 s of random torques folding the leg")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    print(f"load average at start: {' '.join(f'{v:.2f}' for v in os.getloadavg())} ({os.cpu_count()} CPUs)")
    start = time.monotonic()
    false_trips, other, reasons = stop_cycles(args.cycles, args.hop, args.rest)
    print(f"stop/kill cycles: {args.cycles} x ({args.hop:.1f} s hop + {args.rest:.1f} s rest): "
          f"{false_trips} ADC-stuck verdicts after the stop (false trips), {other} other latched faults")
    for reason in reasons:
        print(f"  {reason}")
    found, delays = detections(args.detections, args.hop, args.detect_window, rng)
    median = f"{np.median(delays) * 1e3:.0f} ms median, {max(delays) * 1e3:.0f} ms worst" if delays else "-"
    print(f"frozen ADC during the hop: {found}/{args.detections} caught within {args.detect_window:.2f} s ({median})")
    samples, trips = resting_replay(args.replay, rng)
    print(f"resting ADC replay: {samples} samples ({samples / 1000:.0f} s at 1 kHz), {trips} false trips")
    runs, fall_trips = falls(args.falls, 20.0, rng)
    print(f"falls onto the hip or knee: {runs} x 20 s of random torques, {fall_trips} false trips")
    print(f"wall time {time.monotonic() - start:.0f} s; load average at end: "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
