"""driver_node: the real hopper (or its CAN-level emulation) behind the simulator's topics.

Publishes ``/hopper/state``, ``/joint_states`` (100 Hz, as sim_node), the latched ``/robot_description``,
``/tf`` and ``/diagnostics``; applies ``/hopper/command`` (refusing one older than the watchdog window
or ahead of the newest state: :mod:`hopper_driver.command_matching`), latches the e-stop on
``/hopper/estop`` and serves the driver's e-stop, rearm and hold services. Only translation lives here:
the logic is :mod:`~hopper_driver.driver_core`'s, the parameters :mod:`~hopper_driver.driver_settings`'s,
the messages :mod:`~hopper_driver.driver_messages`'s, the robot and its loop's decisions (schedule,
subscriber wait, stamps, mode reports, hold sequence) :mod:`~hopper_driver.robot_link`'s.

``emulate: true`` (:class:`hopper_emulator.emulated_link.EmulatedLink`): ``/hopper/set_terrain``,
the latched ``/hopper/terrain`` and ``/hopper/emulator/true_state`` (evaluation only) as well; the stepped
emulated time waits for each state's answer and is published on ``/clock`` before each state, so
policy_node's watchdog counts the robot's time. The real robot's time is the wall's: no ``/clock``.
"""

from __future__ import annotations

import sys
import threading

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Header, String
from std_srvs.srv import SetBool, Trigger

from hopper_common import topics
from hopper_common.node_parameters_ros import EXIT_CONFIG_ERROR, declare_node_parameters, given_parameters
from hopper_common.robot import robot_parameters
from hopper_common.robot_claim import ROBOT, check_robot_id, robot_service
from hopper_common.robot_claim_ros import RobotClaimGuard, say_stopping
from hopper_common.ros_init import init_or_exit
from hopper_common.terrain_service import answer_set_terrain
from hopper_common.tf_ros import JointTfPublisher
from hopper_common.urdf import hopper_urdf
from hopper_msgs.msg import HopperState, TorqueCommand
from hopper_msgs.msg import Terrain as TerrainMsg
from hopper_msgs.srv import SetTerrain

from .command_matching import ANSWER_WAIT_S, CommandMatcher
from .driver_core import DriverConfig, HopperReading
from .driver_messages import diagnostic_array, hopper_state, joint_state, to_time
from .driver_settings import NODE_NAME, DriverNodeSettings, check_hold_angles, config_file_parameters, describe_robot
from .robot_link import ModeChanges, StateStamps, SubscriberWait, control_periods, open_robot, set_operator_hold, start_failure_lines


class DriverNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        from_file = config_file_parameters(given_parameters(self).get("config_file"))
        settings, self.config = declare_node_parameters(self, DriverNodeSettings, DriverConfig, extra=from_file)
        self.settings: DriverNodeSettings = settings
        check_hold_angles(settings.hold_angles, self.config)
        self.robot_id = check_robot_id(settings.robot_id)
        self.claim = RobotClaimGuard(self, self.robot_id, ROBOT)  # before the bus opens: ClaimRefused while
        self.claim.settle()  # another node is this robot
        self.period_ns = int(round(self.config.control_period_s * 1e9))
        self.subscribers = SubscriberWait(settings.wait_for_subscribers)
        self.robot = open_robot(settings, self.config)
        self.core, self.link, self.stepped = self.robot.core, self.robot.link, self.robot.stepped
        self.emulated = self.robot if settings.emulate else None
        if not self.core.calibration.offsets_calibrated:
            self.get_logger().warning("no calibration_file: joint angles are relative to the board-reset pose")

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.state_pub = self.create_publisher(HopperState, topics.STATE, reliable)
        self.joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, reliable)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.command_sub = self.create_subscription(TorqueCommand, topics.COMMAND, self._on_command, reliable)
        self.create_subscription(Bool, topics.ESTOP, self._on_estop_topic, 10)
        self.create_service(Trigger, robot_service(topics.DRIVER_ESTOP_SERVICE, self.robot_id), self._on_estop_service)
        self.create_service(Trigger, robot_service(topics.DRIVER_REARM_SERVICE, self.robot_id), self._on_rearm_service)
        self.create_service(SetBool, robot_service(topics.DRIVER_HOLD_SERVICE, self.robot_id), self._on_hold_service)
        self.create_timer(settings.diagnostics_period_s, self._publish_diagnostics)
        # As robot_state_publisher does: the URDF of the parameter set the driver runs, latched.
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.description_pub = self.create_publisher(String, topics.ROBOT_DESCRIPTION, latched)
        robot = robot_parameters(self.config.robot)
        self.description_pub.publish(String(data=hopper_urdf(robot, visuals=True, limits=True)))
        self.tf = JointTfPublisher(self, robot)
        self.terrain_pub = self.true_state_pub = None
        if self.emulated is not None:
            self.terrain_pub = self.create_publisher(TerrainMsg, topics.TERRAIN, latched)
            self.true_state_pub = self.create_publisher(HopperState, topics.EMULATOR_TRUE_STATE, reliable)
            self.create_service(SetTerrain, robot_service(topics.SET_TERRAIN_SERVICE, self.robot_id), self._on_set_terrain)
            self._publish_terrain()
        # The stepped emulated robot's time (it waits for each command): what a guard of it must count.
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, reliable) if self.stepped else None
        self.published = 0
        self.commands = CommandMatcher(self.config.watchdog_periods * self.period_ns)
        self.stamps = StateStamps(self.period_ns, settings.stamp_source)
        self.modes = ModeChanges(self.core)
        self._stop = threading.Event()
        self._loop_thread = threading.Thread(target=self._loop, name="driver_loop", daemon=True)
        self.get_logger().info(f"driver on {describe_robot(settings)}, torque limit {self.config.torque_limit:g} N m")

    def _said_released(self, released: bool) -> None:
        if released:  # the start-up hold let go
            self.get_logger().info("emulated robot released: a controller answered")

    def start(self) -> None:
        if (failure := self.robot.start()) is not None:
            self.get_logger().error(f"emulated robot: {failure}")
        self._loop_thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.commands.release()
        if self._loop_thread.is_alive():
            self._loop_thread.join(timeout=1.0)
        self.link.shutdown()
        self.robot.close()

    # ------------------------------------------------------------------ 100 Hz loop
    def _loop(self) -> None:
        try:
            self._run_loop()
        except Exception as error:  # the context goes away under us at Ctrl-C
            if rclpy.ok(context=self.context) and not self._stop.is_set():
                self.get_logger().error(f"driver loop stopped: {error!r}")
                raise

    def _run_loop(self) -> None:
        period = self.config.control_period_s
        for _ in control_periods(period, self._stop):
            waiting = self.subscribers.waiting(self.state_pub.get_subscription_count)
            if self.stepped:
                if waiting:
                    continue
                # Emulated time waits for the answer to the last state (see command_matching).
                if self.command_sub.get_publisher_count() > 0:
                    self.commands.wait_for_answer(ANSWER_WAIT_S)
            reading = self.robot.period(period)
            if waiting:
                continue
            if reading is not None:
                stamp_ns = self.stamps.next(self.get_clock().now().nanoseconds)
                if self.terrain_pub is not None:
                    self._publish_terrain()
                if self.clock_pub is not None:
                    self.clock_pub.publish(Clock(clock=to_time(int(round(self.emulated.now * 1e9)))))
                self._publish(reading, stamp_ns)
            if (change := self.modes.changed()) is not None:
                text, error = change
                if error:  # two call sites: rclpy refuses a second severity at one
                    self.get_logger().error(text)
                else:
                    self.get_logger().info(text)
                self._publish_diagnostics()

    def _publish(self, reading: HopperReading, stamp_ns: int) -> None:
        x = reading.x
        header = Header(stamp=to_time(stamp_ns), frame_id="world")
        self.commands.state_published(stamp_ns)
        self.state_pub.publish(hopper_state(x, reading.foot_force, header, self.robot_id))
        if self.true_state_pub is not None:
            self.true_state_pub.publish(hopper_state(self.emulated.emulator.state, self.emulated.emulator.foot_force, header,
                                                     self.robot_id))
        self.joint_pub.publish(joint_state(x, reading.applied_torque, header))
        self.tf.publish(header.stamp, float(x[0]), float(x[2]), float(x[4]))
        self.published += 1

    def _publish_terrain(self) -> None:
        """/hopper/terrain when the emulated floor differs from the last one published."""
        if (terrain := self.emulated.new_terrain()) is not None:
            self.terrain_pub.publish(TerrainMsg(floor_height=terrain[0], slope=terrain[1]))

    # ------------------------------------------------------------------ callbacks
    def _on_set_terrain(self, request: SetTerrain.Request, response: SetTerrain.Response) -> SetTerrain.Response:
        return answer_set_terrain(
            response, lambda: self.emulated.emulator.set_terrain(request.terrain.floor_height, request.terrain.slope),
            self._publish_terrain)

    def _on_command(self, msg: TorqueCommand) -> None:
        stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        hip, knee = float(msg.hip), float(msg.knee)
        def apply() -> None:
            # Before the command: the loop may step the board as soon as it is applied.
            self._said_released(self.robot.release_initial_hold())
            self.link.command(hip, knee)

        if not self.commands.receive(stamp_ns, apply):
            self.get_logger().warn(f"command refused: {self.commands.last_refusal}", throttle_duration_sec=1.0)

    def _on_estop_topic(self, msg: Bool) -> None:
        if msg.data:
            self.link.estop(f"{topics.ESTOP} topic")

    def _on_estop_service(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.link.estop(f"{topics.DRIVER_ESTOP_SERVICE} service")
        response.success, response.message = True, "e-stop latched: zero torque"
        return response

    def _on_rearm_service(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success, response.message = self.link.rearm()
        return response

    def _on_hold_service(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        angles = tuple(float(v) for v in self.settings.hold_angles)
        ok, message, released = set_operator_hold(self.robot, request.data, angles)
        self._said_released(released)
        if ok:
            self.get_logger().info(f"{topics.DRIVER_HOLD_SERVICE}: {message}")
        response.success, response.message = ok, message
        return response

    def _publish_diagnostics(self) -> None:
        stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(diagnostic_array(self.link.diagnostics(), self.commands, self.published, stamp))


def main(args: list[str] | None = None) -> None:
    init_or_exit(args, [NODE_NAME])
    node = None
    refusal = None
    try:
        try:
            node = DriverNode()
        except (ValueError, RuntimeError, OSError) as error:
            print("\n".join(start_failure_lines(error)), file=sys.stderr)
            raise SystemExit(EXIT_CONFIG_ERROR) from None
        node.start()
        # The 100 Hz loop has its own thread; the callbacks are short. A MultiThreadedExecutor busy-waits
        # while its one callback group is taken and starved the loop of the GIL (28-52 states/s instead of
        # 100 with policy_node and the recorder; rclpy issue 1452 on its overhead).
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        refusal = node.claim.spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if refusal is not None:  # an older node of this robot appeared (two graphs joined)
        say_stopping(NODE_NAME, refusal)
        raise SystemExit(EXIT_CONFIG_ERROR)


if __name__ == "__main__":
    main()
