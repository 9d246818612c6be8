"""The ROS messages driver_node publishes, built from the driver core's readings and diagnostics.

``/hopper/state`` and ``/joint_states`` exactly as sim_node fills them (frame_id ``world``, the rail,
hip and knee joints, effort = applied torques); ``/diagnostics`` with the core's values and the
command matcher's counters. No rclpy: message types only.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Header

from hopper_common.state import CONTACT, JOINT_NAMES
from hopper_msgs.msg import HopperState

from .command_matching import CommandMatcher
from .conversions import FloatArray
from .driver_checks import Diagnostics
from .driver_settings import NODE_NAME


def to_time(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def hopper_state(x: FloatArray, foot_force: float, header: Header) -> HopperState:
    """The state vector ``x`` (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c) as a HopperState."""
    msg = HopperState()
    msg.header = header
    msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot = (float(v) for v in x[:6])
    msg.contact = bool(x[CONTACT] > 0.5)
    msg.foot_force = float(foot_force)
    return msg


def joint_state(x: FloatArray, applied_torque: FloatArray, header: Header) -> JointState:
    joints = JointState()
    joints.header = header
    joints.name = list(JOINT_NAMES)
    joints.position = [float(x[0]), float(x[2]), float(x[4])]
    joints.velocity = [float(x[1]), float(x[3]), float(x[5])]
    joints.effort = [0.0, float(applied_torque[0]), float(applied_torque[1])]
    return joints


def diagnostic_array(diagnostics: Diagnostics, matcher: CommandMatcher, published: int, stamp: Time) -> DiagnosticArray:
    status = DiagnosticStatus()
    status.level = bytes([diagnostics.level])
    status.name = f"{NODE_NAME}: hopper CAN driver"
    status.hardware_id = "blmc+optoforce"
    status.message = diagnostics.message
    values = {**diagnostics.values, "states_published": str(published),
              "commands_received": str(matcher.commands_received), "stale_commands": str(matcher.stale_commands),
              "ahead_commands": str(matcher.ahead_commands),
              "answer_timeouts": str(matcher.answer_timeouts),
              "max_answer_wait_ms": f"{matcher.max_answer_wait_s * 1e3:.2f}"}
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    array = DiagnosticArray()
    array.header.stamp = stamp
    array.status = [status]
    return array
