"""Cost of /tf per state on the publishing thread (sim_node's simulation thread, driver_node's loop):
JointTfPublisher.publish (three joint frames, refilled and serialized), against JointState's publish
as the reference the nodes already pay per state.

    source scripts/env.sh && python benchmarks/bench_tf.py [--states 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

from hopper_common.testing.domains import claim_domain_id, isolate  # noqa: E402

_DOMAIN = claim_domain_id()  # a ROS domain id of the tests' range, held for this process's life
isolate(os.environ, _DOMAIN)  # DDS on 127.0.0.1 only (the profile scripts/env.sh sets)


import rclpy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from hopper_common.robot import SIM  # noqa: E402
from hopper_common.state import JOINT_NAMES  # noqa: E402
from hopper_common.tf_ros import JointTfPublisher  # noqa: E402


def per_call_us(call, states: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(states):
            call()
        times.append((time.perf_counter() - start) / states * 1e6)
    return statistics.median(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--states", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rclpy.init()
    node = rclpy.create_node("bench_tf")
    tf = JointTfPublisher(node, SIM)
    joints_pub = node.create_publisher(JointState, "/joint_states", 10)
    stamp = node.get_clock().now().to_msg()

    def joint_state() -> None:
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = list(JOINT_NAMES)
        msg.position, msg.velocity, msg.effort = [0.2, 1.3, 2.3], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        joints_pub.publish(msg)

    tf_us = per_call_us(lambda: tf.publish(stamp, 0.2, 1.3, 2.3), args.states, args.repeats)
    js_us = per_call_us(joint_state, args.states, args.repeats)
    print(f"/tf publish: median {tf_us:.1f} us per state; /joint_states publish: {js_us:.1f} us "
          f"(ratio {tf_us / js_us:.2f}); load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
