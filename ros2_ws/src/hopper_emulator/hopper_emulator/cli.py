"""Console script ``emulator``: the emulated robot on its own, on any python-can interface, in real time.

``ros2 run hopper_emulator emulator --interface udp_multicast`` puts it on a bus another process's
``driver_node`` (or any CAN tool) can reach; ``--help`` lists the floor, test stand and hidden-truth options.
"""

from __future__ import annotations

import argparse
import math
import signal
import threading
from typing import Sequence

from hopper_common.state import H_DOT, H, initial_state
from hopper_driver.can_link import open_bus
from hopper_sim.moving_floor import MovingFloor

from .emulator import Emulator
from .physics import EmulatorConfig


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``emulator``: the emulated robot on a python-can interface."""
    parser = argparse.ArgumentParser(description="Emulated hopper (BLMC board + OptoForce) on a CAN bus.")
    parser.add_argument("--interface", default="udp_multicast", help="python-can interface (udp_multicast, socketcan, virtual, ...)")
    parser.add_argument("--channel", default="239.74.163.2", help="python-can channel")
    parser.add_argument("--robot", default="real", choices=("real", "sim"))
    parser.add_argument("--initial-state", type=int, default=1, choices=(1, 2), help="paper initial state x0^i")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None, help="seconds to run (default: until interrupted)")
    parser.add_argument("--floor-height", type=float, default=0.0, help="[m] where the rail meets the floor "
                        "(with --moving-floor-hz: the height of the floor's fixed side)")
    parser.add_argument("--slope-deg", type=float, default=0.0, help="floor slope [deg], rising towards the knee side")
    parser.add_argument("--moving-floor-hz", type=float, default=0.0,
                        help="> 0: the paper's moving slope (-5..15 deg, hopper_sim.moving_floor) at this frequency")
    parser.add_argument("--joint-damping", type=float, nargs=2, default=None, metavar=("HIP", "KNEE"),
                        help="[N m s/rad] the robot's true damping (default: the parameter set's)")
    parser.add_argument("--torque-scale", type=float, default=1.0, help="the motors' true torque constant / kt")
    parser.add_argument("--test-stand", type=float, default=0.0, help="> 0: base clamped at this height [m], joints free")
    args = parser.parse_args(argv)
    try:
        config = EmulatorConfig(robot=args.robot, seed=args.seed, torque_scale=args.torque_scale,
                                joint_damping=None if args.joint_damping is None else tuple(args.joint_damping))
    except ValueError as error:
        parser.error(str(error))
    bus = open_bus(args.interface, args.channel)
    state = initial_state(args.initial_state)
    if args.test_stand > 0:
        state[H], state[H_DOT] = args.test_stand, 0.0
    emulator = Emulator(bus, config, state=state)
    try:
        if args.test_stand > 0:
            emulator.test_stand(args.test_stand)
        if args.moving_floor_hz > 0:
            emulator.set_moving_floor(MovingFloor(args.moving_floor_hz, pivot_height=args.floor_height))
        else:
            emulator.set_terrain(args.floor_height, math.radians(args.slope_deg))
    except ValueError as error:
        bus.shutdown()
        parser.error(f"floor or test stand: {error}")
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(f"emulator: {args.robot} hopper on {args.interface}:{args.channel}", flush=True)
    try:
        overruns = emulator.run_realtime(stop, args.duration)
    finally:
        bus.shutdown()
    print(f"emulator: stopped at t = {emulator.time:.3f} s, {emulator.frames_sent} frames sent, {overruns} overruns", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
