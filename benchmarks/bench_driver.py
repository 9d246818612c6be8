#!/usr/bin/env python3
"""CAN driver figures: frames per control step, bus load at 1 Mbit/s, state age, CPU cost.

1. Bus load: the driver and the emulated robot run in lockstep (emulated time) on a virtual bus
   with a listener that sees every frame; each frame's length on the wire is counted exactly for a
   classic CAN data frame with an 11-bit id: the 34 + 8 DLC bits from SOF to the CRC carry bit
   stuffing (counted on the real bit stream, CRC-15 included), then 13 fixed bits (CRC delimiter,
   ACK slot and delimiter, 7 EOF) plus the 3-bit intermission. The worst case (one stuff bit per
   four bits) is printed beside it. For 100 Hz and 1 kHz control.
2. State age: the emulated board on its own thread against the wall clock at 1 kHz, the driver's
   receiver thread and a 100 Hz control loop, as in driver_node with ``emulator_clock: threaded``;
   age = tick time - arrival of the oldest frame in the state, and arrival -> core latency.
3. CPU seconds per second of robot time of the lockstep emulation (emulator + driver).

Run: OMP_NUM_THREADS=1 PYTHONPATH=ros2_ws/src/hopper_common:ros2_ws/src/hopper_sim:ros2_ws/src/hopper_driver:ros2_ws/src/hopper_emulator \\
     python benchmarks/bench_driver.py [--seconds 2]
"""

from __future__ import annotations

import argparse
import collections
import os
import threading
import time
from dataclasses import replace

import can
import numpy as np

from hopper_common.state import PHI_H, PHI_K, initial_state
from hopper_driver import protocol as p
from hopper_driver.can_link import CanLink
from hopper_driver.conversions import Calibration
from hopper_driver.driver_core import DriverConfig, DriverCore
from hopper_emulator.emulator import Emulator, EmulatorConfig
from hopper_emulator.lockstep import LockstepRig, unique_virtual_channel

BITRATE = 1_000_000
FIXED_TAIL_BITS = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, intermission


def crc15(bits: list[int]) -> list[int]:
    crc = 0
    for bit in bits:
        feedback = bit ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if feedback:
            crc ^= 0x4599
    return [(crc >> i) & 1 for i in range(14, -1, -1)]


def frame_bits(msg: can.Message) -> tuple[int, int]:
    """(exact bits on the wire, worst-case bits) of a classic standard data frame."""
    data = bytes(msg.data)
    bits = [0]  # SOF
    bits += [(msg.arbitration_id >> i) & 1 for i in range(10, -1, -1)]
    bits += [0, 0, 0]  # RTR, IDE, r0
    bits += [(len(data) >> i) & 1 for i in range(3, -1, -1)]
    for byte in data:
        bits += [(byte >> i) & 1 for i in range(7, -1, -1)]
    bits += crc15(bits)
    stuffed, run, last = 0, 0, None
    for bit in bits:
        run = run + 1 if bit == last else 1
        last = bit
        if run == 5:
            stuffed += 1
            last, run = 1 - bit, 1  # the stuff bit starts the next run
    worst = (len(bits) - 1) // 4
    return len(bits) + stuffed + FIXED_TAIL_BITS, len(bits) + worst + FIXED_TAIL_BITS


def hold(reading) -> list[float]:
    x = reading.x
    return [2.0 * (1.0 - x[PHI_H]), 2.0 * (1.55 - x[PHI_K])]


def bus_load(control_period_s: float, seconds: float, optoforce_hz: float) -> dict[str, float]:
    config = replace(DriverConfig(), control_period_s=control_period_s, optoforce_rate_hz=optoforce_hz)
    with LockstepRig(config, initial_state=initial_state(2)) as rig:
        listener = can.Bus(interface="virtual", channel=rig.channel)
        try:
            assert rig.start(), rig.core.reason
            rig.run(0.1, hold)
            while listener.recv(timeout=0.0) is not None:
                pass
            cpu = time.process_time()
            rig.run(seconds, hold)
            cpu = (time.process_time() - cpu) / seconds
            counts: collections.Counter[str] = collections.Counter()
            exact = worst = 0
            while (msg := listener.recv(timeout=0.0)) is not None:
                host = msg.arbitration_id in (p.FrameId.COMMAND, p.FrameId.CURRENT_REFERENCES, p.FrameId.OPTOFORCE_CONFIG)
                counts["host" if host else "device"] += 1
                e, w = frame_bits(msg)
                exact += e
                worst += w
        finally:
            listener.shutdown()
    steps = seconds / control_period_s
    return {
        "host_frames_per_step": counts["host"] / steps,
        "device_frames_per_step": counts["device"] / steps,
        "frames_per_s": (counts["host"] + counts["device"]) / seconds,
        "load": exact / seconds / BITRATE,
        "load_worst": worst / seconds / BITRATE,
        "cpu_per_robot_s": cpu,
    }


def state_age(seconds: float) -> dict[str, float]:
    channel = unique_virtual_channel("bench")
    emulator_bus = can.Bus(interface="virtual", channel=channel)
    driver_bus = can.Bus(interface="virtual", channel=channel)
    emulator = Emulator(emulator_bus, EmulatorConfig(), state=initial_state(2))
    # Host jitter here is not the bus's: generous stream timeouts keep the driver running.
    config = replace(DriverConfig(), stale_timeout_s=0.2, optoforce_stale_timeout_s=0.2)
    core = DriverCore(config, Calibration().with_offsets(emulator.true_joint_offsets()))
    link = CanLink(driver_bus, core)
    latencies: list[float] = []
    link.on_frame_hook = lambda msg, t: latencies.append(time.time() - msg.timestamp)
    stop = threading.Event()
    board = threading.Thread(target=emulator.run_realtime, args=(stop,), daemon=True)
    ages, spans = [], []
    try:
        board.start()
        link.start_receiver()
        link.start()
        period = config.control_period_s
        deadline = time.monotonic()
        end = deadline + seconds
        while time.monotonic() < end:
            deadline += period
            time.sleep(max(0.0, deadline - time.monotonic()))
            reading = link.tick()
            now = time.time()
            if reading is not None:
                ages.append(now - reading.oldest_frame_time)
                spans.append(reading.newest_frame_time - reading.oldest_frame_time)
                link.command(*hold(reading))
    finally:
        stop.set()
        board.join(timeout=2.0)
        link.shutdown()
        emulator_bus.shutdown()
        driver_bus.shutdown()
        emulator.physics.sim.close()
    a, lat = np.array(ages) * 1e3, np.array(latencies) * 1e3
    return {
        "states": len(a),
        "age_p50_ms": float(np.percentile(a, 50)),
        "age_p99_ms": float(np.percentile(a, 99)),
        "latency_p50_ms": float(np.percentile(lat, 50)),
        "latency_p99_ms": float(np.percentile(lat, 99)),
        "max_position_gap_ms": core.max_position_gap_s * 1e3,
        "mode": core.mode.value,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=2.0, help="robot seconds per measurement")
    args = parser.parse_args()

    empty = can.Message(arbitration_id=0x030, data=bytes(8), is_extended_id=False)
    print(f"frame length: 8-byte frame of zeros at id 0x030: {frame_bits(empty)[0]} bits exact, "
          f"{frame_bits(empty)[1]} worst case; 1-byte frame: {frame_bits(p.encode_optoforce_config(p.OptoForceConfig())[1])[0]} bits")
    print(f"\nbus load at 1 Mbit/s (board streams at 1 kHz; {args.seconds:g} s of robot time in lockstep)")
    print("control  OptoForce  host frames/step  device frames/step  frames/s  load (exact)  load (worst stuffing)  CPU s per robot s")
    results = {}
    for opto in (333.0, 1000.0):
        for rate, period in (("100 Hz", 0.01), ("1 kHz", 0.001)):
            r = bus_load(period, args.seconds, opto)
            results[rate, opto] = r
            print(f"{rate:>7}  {opto:6.0f} Hz  {r['host_frames_per_step']:16.2f}  {r['device_frames_per_step']:18.2f}  "
                  f"{r['frames_per_s']:8.0f}  {r['load'] * 100:11.1f} %  {r['load_worst'] * 100:20.1f} %  "
                  f"{r['cpu_per_robot_s']:17.3f}")
    for opto in (333.0, 1000.0):
        ratio = results["1 kHz", opto]["load"] / results["100 Hz", opto]["load"]
        print(f"OptoForce {opto:.0f} Hz: bus load ratio 1 kHz / 100 Hz control = {ratio:.3f}")

    print(f"\nhost load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (other processes delay the threads)")
    print(f"state age, threaded emulated board at 1 kHz wall clock, 100 Hz control, {args.seconds:g} s")
    s = state_age(args.seconds)
    print(f"states {s['states']}: age of the oldest frame in a state p50 {s['age_p50_ms']:.2f} ms, p99 {s['age_p99_ms']:.2f} ms; "
          f"frame send -> driver core p50 {s['latency_p50_ms']:.3f} ms, p99 {s['latency_p99_ms']:.3f} ms; "
          f"longest position-frame gap {s['max_position_gap_ms']:.1f} ms; driver {s['mode']}")


if __name__ == "__main__":
    main()
