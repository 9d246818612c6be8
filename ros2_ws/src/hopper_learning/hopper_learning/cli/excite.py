"""Drive the joints of a robot on the test stand with the identification's excitation, record a bag.

``excite --bag DIR [--duration 4]``: answers every state on /hopper/state with the excitation torque
(:class:`hopper_learning.identify.Excitation`: each joint tracks a sum of sines with a soft PD loop,
plus a square-wave torque; at most 0.35 N m) for ``--duration`` seconds of robot time (the states'
stamps), answers the last state with zero torque (the driver's watchdog keeps it there) and writes
the states and its commands as a rollout bag (the format ``recorder_node`` writes). The robot must
be on the stand: base clamped, leg free in the air (emulated: ``driver_node --ros-args -p
emulate:=true -p emulator_test_stand:=0.5``). Then ``identify --bags DIR --out robot.yaml``.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="excite", description=__doc__.split("\n\n")[0])
    parser.add_argument("--bag", required=True, help="bag folder to write (must not exist)")
    parser.add_argument("--duration", type=float, default=4.0, help="seconds of robot time (0.5-60)")
    parser.add_argument("--timeout", type=float, default=60.0, help="wall seconds to wait for the robot's states")
    args = parser.parse_args(argv)
    from hopper_learning.identify import Excitation

    try:
        excitation = Excitation(duration_s=args.duration)
    except ValueError as err:
        print(f"excite: {err}", file=sys.stderr)
        return 2
    bag = Path(args.bag)
    if bag.exists():
        print(f"excite: {bag} exists (bags are never overwritten)", file=sys.stderr)
        return 2
    from hopper_common.dds import loopback_only

    loopback_only(os.environ)
    import rclpy

    rclpy.init()
    try:
        states, commands, stamps = _run(excitation, args.timeout)
    except TimeoutError as err:
        print(f"excite: {err}", file=sys.stderr)
        return 1
    finally:
        rclpy.try_shutdown()
    from hopper_common.bag.rollout import write_rollout_bag

    write_rollout_bag(bag, states, commands, stamps, policy_name="excitation",
                      metadata={"excitation": {k: v for k, v in excitation.__dict__.items()}})
    print(f"excite: {len(commands)} commands over {(stamps[-1] - stamps[0]) * 1e-9:.2f} s of robot time -> {bag}")
    return 0


def _run(excitation, timeout_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Answer states until ``excitation.duration_s`` of their stamps passed; the states, commands, stamps."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from hopper_common import topics
    from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT
    from hopper_msgs.msg import HopperState, TorqueCommand

    node = Node("excite")
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(TorqueCommand, topics.COMMAND, reliable)
    rows: list[list[float]] = []
    answers: list[tuple[float, float]] = []
    stamps: list[int] = []
    start: list[np.ndarray] = []
    done = threading.Event()

    def on_state(msg: HopperState) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        x = [msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot, float(msg.contact)]
        if done.is_set():
            return
        rows.append(x)
        stamps.append(stamp)
        t = (stamp - stamps[0]) * 1e-9
        if t >= excitation.duration_s:
            done.set()  # this state is the last one: it stays unanswered by the excitation
            pub.publish(TorqueCommand(header=msg.header, hip=0.0, knee=0.0))
            return
        q, qd = np.array([x[PHI_H], x[PHI_K]]), np.array([x[PHI_H_DOT], x[PHI_K_DOT]])
        if not start:
            start.append(q)
        u = excitation.torque(t, q, qd, start[0])
        answers.append((float(u[0]), float(u[1])))
        pub.publish(TorqueCommand(header=msg.header, hip=answers[-1][0], knee=answers[-1][1]))

    node.create_subscription(HopperState, topics.STATE, on_state, reliable)
    deadline = time.monotonic() + timeout_s
    try:
        while not done.is_set():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{len(rows)} states in {timeout_s:g} s: is driver_node running (same ROS_DOMAIN_ID)?")
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
    return np.array(rows), np.array(answers), np.array(stamps, dtype=np.int64)


if __name__ == "__main__":
    raise SystemExit(main())
