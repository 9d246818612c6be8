"""foxglove_view: the running stack in the Foxglove app, from a process of its own.

Serves :class:`hopper_viz.view.HopperView`'s channels on the Foxglove SDK's WebSocket server
(``ws://127.0.0.1:8765`` by default; open it in the Foxglove app with "Open connection" ->
"Foxglove WebSocket", and the layout ``share/hopper_viz/layouts/hopper.json``). It subscribes, and
publishes one thing: a client's call of the ``/hopper/estop/trigger`` service (the only request it
serves, :mod:`hopper_viz.estop_service`) puts True on /hopper/estop. The control loop runs in
policy_node's process and never waits for this one (see ``benchmarks/bench_controller.py``).

The SDK's server speaks the ``foxglove.sdk.v1`` WebSocket subprotocol only (no option to add
``foxglove.websocket.v1``): Foxglove app releases that connect to foxglove_bridge 3.x work; clients
that offer only ``foxglove.websocket.v1`` (Foxglove Studio before the SDK, Lichtblick before its
``foxglove.sdk.v1`` support) get HTTP 400.

Parameters (defaults in ``config/foxglove_view.yaml``): ``host``, ``port``, ``robot`` (the URDF
drawn until a ``/robot_description`` arrives), ``scene_period_s`` (how often the scene and the
description are re-sent for apps that connect later), ``niceness`` (added to the process's nice
value, 10 by default, so that the scheduler serves the control loop first).
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

import foxglove
import rclpy
from foxglove.websocket import Capability
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Bool

from hopper_common import topics
from hopper_common.node_parameters import ParameterError, param
from hopper_common.node_parameters_ros import EXIT_CONFIG_ERROR, declare_node_parameters
from hopper_common.robot import PARAMETER_SETS, robot_parameters
from hopper_common.urdf import hopper_urdf

from .estop_service import estop_service
from .urdf_model import UrdfError, parse_urdf
from .view import ROS_TOPICS, HopperView

NODE_NAME = "foxglove_view"
LATCHED = (topics.TERRAIN, topics.ROBOT_DESCRIPTION)
ESTOP_CONFIRM_TIMEOUT_S = 2.0  # for policy_node's report of the latch; the topic acted already
CONTROLLER_STATUS = "hopper_controller: policy_node"  # its /diagnostics status name


class ConfigError(ValueError):
    """The server cannot start as configured (the address cannot be bound)."""


@dataclass(frozen=True)
class ViewSettings:
    """The node's parameters (``config/foxglove_view.yaml`` writes out these defaults)."""

    host: str = param("127.0.0.1", "the WebSocket server's address; 127.0.0.1 keeps it on this machine")
    port: int = param(8765, "WebSocket port; 0 picks a free port (the log line names it)", minimum=0, maximum=65535)
    robot: str = param("sim", "parameter set whose URDF is drawn until /robot_description arrives",
                       choices=sorted(PARAMETER_SETS))
    scene_period_s: float = param(0.5, "terrain, robot description and scene are re-sent this often [s]",
                                  minimum=0.0, exclusive_minimum=True, maximum=3600.0)
    niceness: int = param(10, "nice increment: the scheduler serves the control loop before the viewer",
                          minimum=0, maximum=19)


def lower_priority(niceness: int) -> None:
    """Below the control loop: on a busy machine the scheduler serves policy_node first.

    Linux keeps a nice value per thread, and DDS and the WebSocket server have started theirs by
    now: every thread of the process gets it (threads started later inherit it)."""
    base = os.getpriority(os.PRIO_PROCESS, 0)
    for tid in os.listdir("/proc/self/task"):
        try:
            os.setpriority(os.PRIO_PROCESS, int(tid), min(19, base + niceness))
        except (ProcessLookupError, PermissionError):
            pass  # a thread that just ended; or lowering was refused (never for a nice increase)


def _message_class(type_name: str) -> type:
    import importlib

    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class FoxgloveView(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        (settings,) = declare_node_parameters(self, ViewSettings)
        host, port = settings.host, settings.port
        robot = robot_parameters(settings.robot)

        self.view = HopperView(parse_urdf(hopper_urdf(robot, visuals=True)))
        self._estop_pub = self.create_publisher(Bool, topics.ESTOP, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self._estop_latched = threading.Event()
        self._estop_report = ""
        try:
            # The e-stop is the only request a client may make (see estop_service).
            self.server = foxglove.start_server(name="hopper", host=host, port=port,
                                                capabilities=[Capability.Services],
                                                supported_encodings=["json"], services=[estop_service(self._estop)])
        except Exception as error:  # the SDK raises its own error types for bind failures
            raise ConfigError(f"cannot serve on {host}:{port}: {error}") from None
        self._latched: dict[str, bytes] = {}
        self._classes = {topic: _message_class(type_name) for topic, type_name in ROS_TOPICS.items()}
        for topic in ROS_TOPICS:
            durable = topic in LATCHED
            qos = QoSProfile(depth=1 if durable else 10, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)
            self.create_subscription(self._classes[topic], topic, self._handler(topic), qos, raw=True)
        self.create_timer(settings.scene_period_s, self._republish)
        lower_priority(settings.niceness)
        self.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.server.port} "
                               f"(open it in the Foxglove app: Open connection -> Foxglove WebSocket)")

    def _estop(self) -> tuple[bool, str]:
        """On the server's thread: publish, then wait for policy_node to report the latch on
        /diagnostics (it reports every transition at once). Watching instead of calling its trigger
        service: a second request could arrive after an operator's reset and latch again."""
        self._estop_latched.clear()
        self._estop_pub.publish(Bool(data=True))
        subscribers = self._estop_pub.get_subscription_count()
        self.get_logger().warn(f"e-stop requested from a Foxglove client: published on {topics.ESTOP} "
                               f"({subscribers} subscriber(s))")
        published = f"e-stop published on {topics.ESTOP} to {subscribers} subscriber(s)"
        if not self._estop_latched.wait(ESTOP_CONFIRM_TIMEOUT_S):
            return False, (f"{published}, but policy_node reported no e-stop within {ESTOP_CONFIRM_TIMEOUT_S:g} s: "
                           "is it running in this ROS domain?")
        return True, f"{published}; policy_node reports: {self._estop_report}"

    def _watch_estop(self, cdr: bytes) -> None:
        for status in deserialize_message(cdr, self._classes[topics.DIAGNOSTICS]).status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name == CONTROLLER_STATUS and values.get("mode") == "estop":
                self._estop_report = status.message
                self._estop_latched.set()

    def _handler(self, topic: str) -> Any:
        def on_message(cdr: bytes) -> None:
            now = time.time_ns()
            self.view.on_ros_message(topic, cdr, now)
            if topic == topics.DIAGNOSTICS:
                self._watch_estop(cdr)
            elif topic == topics.JOINT_STATES:
                msg = deserialize_message(cdr, self._classes[topic])
                self.view.on_joint_state(msg.name, msg.position, now)
            elif topic == topics.POLICY_OUTPUT:
                self.view.on_policy_output(deserialize_message(cdr, self._classes[topic]).x_desired, now)
            elif topic == topics.TERRAIN:
                self._latched[topic] = cdr
                msg = deserialize_message(cdr, self._classes[topic])
                self.view.on_terrain(msg.floor_height, msg.slope, now)
            elif topic == topics.ROBOT_DESCRIPTION:
                self._latched[topic] = cdr
                try:
                    self.view.set_model(parse_urdf(deserialize_message(cdr, self._classes[topic]).data), now)
                except UrdfError as error:
                    self.get_logger().error(f"{topics.ROBOT_DESCRIPTION}: {error}; drawing the previous model")

        return on_message

    def _republish(self) -> None:
        """Apps that connect later get the (latched) terrain, description and scene within a period."""
        now = time.time_ns()
        for topic, cdr in self._latched.items():
            self.view.on_ros_message(topic, cdr, now)
        self.view.publish_scene(now)

    def stop(self) -> None:
        self.server.stop()
        self.view.close()


def main(args: list[str] | None = None) -> int:
    stop: list[int] = []
    # Our own SIGINT/SIGTERM handlers, checked between spins: rclpy's would shut the context down
    # under a spinning EventsExecutor, which then never returns (as in policy_node).
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    node = None
    try:
        node = FoxgloveView()
        # The C++ executor: a fraction of the Python one's CPU per callback, so the viewer takes
        # less of the cores the control loop runs on.
        executor = EventsExecutor()
        executor.add_node(node)
        while not stop and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except (ConfigError, ParameterError) as error:
        print(f"{NODE_NAME}: cannot start: {error}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
