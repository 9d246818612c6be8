"""/tf and /tf_static for the nodes that publish joint states (sim_node, driver_node): the ROS side of
:func:`hopper_common.urdf.joint_frames`, as robot_state_publisher would publish them.

/tf_static (latched) carries world -> rail_anchor once; /tf carries rail_anchor -> base, base -> thigh
and thigh -> shank with every state, stamped like it, so RViz and Foxglove's 3D panel draw the leg
from the standard topics and the published /robot_description.
"""

from __future__ import annotations

from typing import Any

from geometry_msgs.msg import TransformStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from tf2_msgs.msg import TFMessage

from . import topics
from .robot import RobotParameters
from .urdf import ROOT_LINK, WORLD_FRAME, joint_frames

TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)  # as tf2's TransformBroadcaster
TF_STATIC_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _transform(stamp: Any, parent: str, child: str, translation: tuple, rotation: tuple) -> TransformStamped:
    t = TransformStamped()
    t.header.stamp = stamp
    t.header.frame_id = parent
    t.child_frame_id = child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = translation
    r = t.transform.rotation
    r.x, r.y, r.z, r.w = rotation
    return t


class JointTfPublisher:
    """Publishes /tf_static at construction and /tf on :meth:`publish`."""

    def __init__(self, node: Node, robot: RobotParameters) -> None:
        self.robot = robot
        self._message: TFMessage | None = None
        self._tf = node.create_publisher(TFMessage, topics.TF, TF_QOS)
        self._static = node.create_publisher(TFMessage, topics.TF_STATIC, TF_STATIC_QOS)
        stamp = node.get_clock().now().to_msg()
        self._static.publish(TFMessage(transforms=[
            _transform(stamp, WORLD_FRAME, ROOT_LINK, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))]))

    def publish(self, stamp: Any, h: float, phi_h: float, phi_k: float) -> None:
        # One message refilled per state: publish() serializes before it returns, and building the
        # three TransformStamped afresh cost about twice the refill on the simulator's thread.
        frames = joint_frames(self.robot, h, phi_h, phi_k)
        if self._message is None:
            self._message = TFMessage(transforms=[
                _transform(stamp, f.parent, f.child, f.translation, f.rotation) for f in frames])
        for t, f in zip(self._message.transforms, frames):
            t.header.stamp = stamp
            t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = f.translation
            r = t.transform.rotation
            r.x, r.y, r.z, r.w = f.rotation
        self._tf.publish(self._message)
