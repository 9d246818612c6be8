"""What the Foxglove app is shown, on any Foxglove sink (the live WebSocket server or an MCAP file).

Two kinds of channels, the same live and from a bag, so one layout serves both:

* the stack's ROS topics, passed through untouched (CDR bytes, ``ros2msg`` schemas from the same
  typestore the bags are written with): plots read ``/hopper/state.h``,
  ``/hopper/policy_output.x_desired[0]`` ... exactly as in a recorded bag;
* the leg in 3D, derived here: ``/hopper/transforms`` (foxglove.FrameTransforms, one tree from the
  URDF and ``/joint_states``, and a ``desired/`` tree posed at the policy's x̂ angles) and
  ``/hopper/scene`` (foxglove.SceneUpdate: the URDF's visuals on those frames, and the floor).

No rclpy here: the node and the bag converter hand over bytes, decoded values and log times.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import foxglove
from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from hopper_common import topics
from hopper_common.state import JOINT_NAMES, PHI_H, PHI_K

from .urdf_model import IDENTITY, RobotModel, Transform, Visual, axis_angle

WORLD_FRAME = "world"  # the frame_id of /hopper/state
DESIRED_PREFIX = "desired/"
TRANSFORMS_TOPIC = "/hopper/transforms"
SCENE_TOPIC = "/hopper/scene"

# The ROS topics the viewer serves, and the bags carry, with their types.
ROS_TOPICS: Mapping[str, str] = {
    topics.STATE: "hopper_msgs/msg/HopperState",
    topics.COMMAND: "hopper_msgs/msg/TorqueCommand",
    topics.POLICY_OUTPUT: "hopper_msgs/msg/PolicyOutput",
    topics.TERRAIN: "hopper_msgs/msg/Terrain",
    topics.JOINT_STATES: "sensor_msgs/msg/JointState",
    topics.ROBOT_DESCRIPTION: "std_msgs/msg/String",
    topics.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}

FLOOR_SIZE = (2.0, 0.6, 0.01)  # [m]: wide along x (the knee's side), thin
FLOOR_COLOR = Color(r=0.45, g=0.42, b=0.38, a=1.0)
DESIRED_ALPHA = 0.35


def ros2msg_schemas(type_names: Sequence[str]) -> dict[str, bytes]:
    """The ``ros2msg`` schema text of each type, as the bags carry it."""
    from hopper_common.bag.rollout import hopper_typestore

    store = hopper_typestore()
    return {name: store.generate_msgdef(name, ros_version=2)[0].encode() for name in type_names}


def _timestamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _vector(v: Sequence[float]) -> Vector3:
    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quaternion(q: Sequence[float]) -> Quaternion:
    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _pose(position: Sequence[float], rotation: Sequence[float] = IDENTITY) -> Pose:
    return Pose(position=_vector(position), orientation=_quaternion(rotation))


def floor_placement(floor_height: float, slope: float) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Centre and orientation of the floor slab: its top face is the plane through (0, floor_height)
    rising towards +x, as :class:`hopper_sim.geometry.Terrain` defines the floor."""
    half = FLOOR_SIZE[2] / 2.0
    normal = (-math.sin(slope), 0.0, math.cos(slope))
    centre = (-half * normal[0], 0.0, floor_height - half * normal[2])
    return centre, axis_angle((0.0, 1.0, 0.0), -slope)  # rotating about +y by -slope lifts +x


class HopperView:
    """Channels on one Foxglove context; call the ``on_*`` methods with what arrives."""

    def __init__(self, model: RobotModel, context: foxglove.Context | None = None) -> None:
        self.context = context or foxglove.Context.default()
        schemas = ros2msg_schemas(list(ROS_TOPICS.values()))
        self.ros_channels = {
            topic: foxglove.Channel(topic, schema=foxglove.Schema(name=type_name, encoding="ros2msg", data=schemas[type_name]),
                                    message_encoding="cdr", context=self.context)
            for topic, type_name in ROS_TOPICS.items()
        }
        self.transforms = FrameTransformsChannel(TRANSFORMS_TOPIC, context=self.context)
        self.scene_channel = SceneUpdateChannel(SCENE_TOPIC, context=self.context)
        self.model = model
        self.terrain = (0.0, 0.0)
        self.positions: dict[str, float] = {}

    def close(self) -> None:
        for channel in (*self.ros_channels.values(), self.transforms, self.scene_channel):
            channel.close()

    # -- what arrives -------------------------------------------------------------------------

    def on_ros_message(self, topic: str, cdr: bytes, log_time_ns: int) -> None:
        self.ros_channels[topic].log(cdr, log_time=log_time_ns)

    def on_joint_state(self, names: Sequence[str], positions: Sequence[float], log_time_ns: int) -> None:
        self.positions = dict(zip(names, (float(p) for p in positions)))
        tree = self._frame_transforms(self.model.transforms(self.positions), "", log_time_ns)
        self.transforms.log(FrameTransforms(transforms=tree), log_time=log_time_ns)

    def on_policy_output(self, x_desired: Sequence[float], log_time_ns: int) -> None:
        """A second leg at the policy's desired joint angles x̂ (on the measured base height: the
        desired base height carries no gain, so it is not meaningful)."""
        rail, hip, knee = JOINT_NAMES
        desired = {rail: self.positions.get(rail, 0.0), hip: float(x_desired[PHI_H]), knee: float(x_desired[PHI_K])}
        tree = self._frame_transforms(self.model.transforms(desired), DESIRED_PREFIX, log_time_ns)
        self.transforms.log(FrameTransforms(transforms=tree), log_time=log_time_ns)

    def on_terrain(self, floor_height: float, slope: float, log_time_ns: int) -> None:
        self.terrain = (float(floor_height), float(slope))
        self.publish_scene(log_time_ns)

    def set_model(self, model: RobotModel, log_time_ns: int) -> None:
        self.model = model
        self.publish_scene(log_time_ns)

    # -- what is sent ---------------------------------------------------------------------------

    def _frame_transforms(self, transforms: Sequence[Transform], prefix: str, log_time_ns: int) -> list[FrameTransform]:
        stamp = _timestamp(log_time_ns)
        root = FrameTransform(timestamp=stamp, parent_frame_id=WORLD_FRAME, child_frame_id=prefix + self.model.root,
                              translation=_vector((0.0, 0.0, 0.0)), rotation=_quaternion(IDENTITY))
        return [root] + [
            FrameTransform(timestamp=stamp, parent_frame_id=prefix + t.parent, child_frame_id=prefix + t.child,
                           translation=_vector(t.translation), rotation=_quaternion(t.rotation))
            for t in transforms
        ]

    def scene(self, log_time_ns: int) -> SceneUpdate:
        stamp = _timestamp(log_time_ns)
        floor = SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="floor", cubes=[
            CubePrimitive(pose=_pose(*floor_placement(*self.terrain)), size=_vector(FLOOR_SIZE), color=FLOOR_COLOR)])
        entities = [floor]
        for prefix, alpha in (("", 1.0), (DESIRED_PREFIX, DESIRED_ALPHA)):
            links = sorted({v.link for v in self.model.visuals})
            for link in links:
                shapes = [v for v in self.model.visuals if v.link == link]
                if prefix and link == self.model.root:
                    continue  # the rail is drawn once
                entities.append(_link_entity(prefix + link, shapes, alpha, stamp))
        return SceneUpdate(entities=entities)

    def publish_scene(self, log_time_ns: int) -> None:
        self.scene_channel.log(self.scene(log_time_ns), log_time=log_time_ns)


def _link_entity(frame: str, visuals: Sequence[Visual], alpha: float, stamp: Timestamp) -> SceneEntity:
    spheres, cylinders, cubes = [], [], []
    for v in visuals:
        color = Color(r=v.rgba[0], g=v.rgba[1], b=v.rgba[2], a=v.rgba[3] * alpha)
        kind = {"sphere": (SpherePrimitive, spheres), "cylinder": (CylinderPrimitive, cylinders),
                "box": (CubePrimitive, cubes)}[v.shape]
        extra = {"bottom_scale": 1.0, "top_scale": 1.0} if v.shape == "cylinder" else {}  # 0 would draw a cone
        kind[1].append(kind[0](pose=_pose(v.origin), size=_vector(v.size), color=color, **extra))
    # frame_locked: the shapes follow their link as new transforms arrive.
    return SceneEntity(timestamp=stamp, frame_id=frame, id=frame, frame_locked=True,
                       spheres=spheres, cylinders=cylinders, cubes=cubes)
