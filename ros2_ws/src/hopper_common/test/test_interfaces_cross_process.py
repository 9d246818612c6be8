"""Every hopper_msgs type crosses from one process to another over DDS (isolated on localhost).

A child process publishes one message of each type with distinctive values and serves both
services; this process receives the messages and calls the services, then compares field by field.
"""

from __future__ import annotations

import signal
import sys
import textwrap

import pytest

# The test process's own DDS domain, loopback-only, comes from the harness (hopper_common.testing).
rclpy = pytest.importorskip("rclpy")
pytestmark = [pytest.mark.ros, pytest.mark.multiprocess]

from rclpy.qos import DurabilityPolicy, QoSProfile  # noqa: E402

from hopper_common.testing import wait_until  # noqa: E402
from hopper_msgs.msg import HopperState, PolicyOutput, Terrain, TorqueCommand  # noqa: E402
from hopper_msgs.srv import ResetState, SetTerrain  # noqa: E402

# Transient-local so a late subscriber still gets the message the child published.
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)

CHILD = textwrap.dedent(
    """
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from hopper_msgs.msg import HopperState, PolicyOutput, Terrain, TorqueCommand
    from hopper_msgs.srv import ResetState, SetTerrain
    latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    rclpy.init()
    node = rclpy.create_node("interfaces_publisher")
    state = HopperState(h=0.2, h_dot=-0.5, phi_h=1.3, phi_h_dot=0.25, phi_k=2.3, phi_k_dot=-7.5,
                        contact=True, foot_force=3.25)
    state.header.stamp.sec = 12; state.header.stamp.nanosec = 340000000; state.header.frame_id = "rail"
    command = TorqueCommand(hip=0.5, knee=-1.25); command.header.stamp.sec = 12
    output = PolicyOutput(k=[0.1, -0.2], gains=[float(i) for i in range(14)],
                          x_desired=[0.2, 0.0, 1.3, 0.0, 2.3, 0.0, 1.0], u=[0.3, -0.4], policy="feedback_net:test")
    terrain = Terrain(floor_height=-0.05, slope=0.2)
    for topic, msg in (("state", state), ("command", command), ("output", output), ("terrain", terrain)):
        node.create_publisher(type(msg), "/test/" + topic, latched).publish(msg)

    def reset(request, response):
        response.success = True
        response.message = "reset"
        response.state.h = request.h
        response.state.phi_k = request.phi_k
        return response

    def set_terrain(request, response):
        response.success = request.terrain.slope == 0.2
        response.message = "terrain %.2f" % request.terrain.floor_height
        return response

    node.create_service(ResetState, "/test/reset", reset)
    node.create_service(SetTerrain, "/test/set_terrain", set_terrain)
    print("ready", flush=True)
    import time
    end = time.monotonic() + 90  # the parent terminates us; this only bounds an orphan
    while rclpy.ok() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    """
)


@pytest.fixture()
def publisher_process(processes):
    child = processes([sys.executable, "-c", CHILD], "interfaces_publisher")
    wait_until(lambda: "ready" in child.output(), 60.0, what="the publisher's services", alive=[child])
    yield child
    child.stop(signal.SIGTERM)


def _receive(node, msg_type, topic, timeout_s=20.0):
    received = []
    node.create_subscription(msg_type, topic, received.append, LATCHED)
    wait_until(lambda: received, timeout_s, lambda t: rclpy.spin_once(node, timeout_sec=t), f"a {msg_type.__name__} on {topic}")
    return received[0]


def test_every_message_and_service_crosses_processes(publisher_process):
    rclpy.init()
    try:
        node = rclpy.create_node("interfaces_subscriber")
        state = _receive(node, HopperState, "/test/state")
        assert (state.h, state.h_dot, state.phi_h, state.phi_h_dot, state.phi_k, state.phi_k_dot) == (
            0.2, -0.5, 1.3, 0.25, 2.3, -7.5)
        assert state.contact is True and state.foot_force == 3.25
        assert (state.header.stamp.sec, state.header.stamp.nanosec, state.header.frame_id) == (12, 340000000, "rail")

        command = _receive(node, TorqueCommand, "/test/command")
        assert (command.hip, command.knee, command.header.stamp.sec) == (0.5, -1.25, 12)

        output = _receive(node, PolicyOutput, "/test/output")
        assert list(output.k) == [0.1, -0.2]
        assert list(output.gains) == [float(i) for i in range(14)]
        assert list(output.x_desired) == [0.2, 0.0, 1.3, 0.0, 2.3, 0.0, 1.0]
        assert list(output.u) == [0.3, -0.4] and output.policy == "feedback_net:test"

        terrain = _receive(node, Terrain, "/test/terrain")
        assert (terrain.floor_height, terrain.slope) == (-0.05, 0.2)

        reset = node.create_client(ResetState, "/test/reset")
        assert reset.wait_for_service(timeout_sec=20.0)
        future = reset.call_async(ResetState.Request(h=0.3, phi_k=1.55))
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        assert future.result().success and future.result().state.h == 0.3 and future.result().state.phi_k == 1.55

        set_terrain = node.create_client(SetTerrain, "/test/set_terrain")
        assert set_terrain.wait_for_service(timeout_sec=20.0)
        future = set_terrain.call_async(SetTerrain.Request(terrain=Terrain(floor_height=0.1, slope=0.2)))
        rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
        assert future.result().success and future.result().message == "terrain 0.10"
    finally:
        rclpy.shutdown()
