"""driver_node: the real hopper (or its CAN-level emulation) behind the simulator's topics.

Publishes ``/hopper/state`` (hopper_msgs/HopperState) and ``/joint_states`` (rail, hip, knee) at
100 Hz exactly as sim_node does (same QoS, frame_id, field meaning, effort = applied torques),
publishes the latched ``/robot_description`` (URDF of the ``real`` set, or ``robot``'s, with its
limits) and the joint frames of every state on ``/tf`` (``/tf_static``: world -> rail_anchor),
applies ``/hopper/command``, latches the e-stop on ``/hopper/estop`` (True), reports the driver's
mode and safe-mode reason on ``/diagnostics``. All logic is in :mod:`hopper_driver.driver_core`;
this module only translates parameters and messages.

Parameters: ``interface``/``channel``/``bitrate`` pick the python-can bus (socketcan/can0 on the
robot); ``emulate: true`` runs the emulated robot in this process on a ``virtual`` bus (the only way
a virtual bus reaches the driver); ``calibration_file`` is the YAML written by ``calibrate``; every
:class:`~hopper_driver.driver_config.DriverConfig` field is a parameter of the same name. Declared and
checked by :mod:`hopper_common.node_parameters` (unknown names, types and ranges refused, exit 2);
``config/driver.yaml`` writes out the declared defaults; ``config_file`` names a parameter file
whose block applies under the command line.

Commands: one answering a state older than the watchdog window is refused (``stale_commands``),
and so is one stamped after the newest published state (``ahead_commands``: it answers no state).
With the stepped emulated robot, the emulated time waits after each state for the command
answering it (at most :data:`~hopper_driver.command_matching.ANSWER_WAIT_S` of wall time, and not
again until the controller answers: :mod:`hopper_driver.command_matching`); that emulated time is
published on ``/clock`` before each state, as sim_node does, so policy_node's watchdog counts the
robot's time, not the wall's. The real robot's time is the wall's: no ``/clock``.

Terrain of the emulated robot (``emulate: true`` only; a real floor is not the driver's): the
``emulator_floor_height``/``emulator_slope`` parameters, or the paper's moving slope with
``emulator_moving_floor_hz`` > 0 (:mod:`hopper_sim.moving_floor`, hinged at
``emulator_moving_floor_pivot_x`` at height ``emulator_floor_height``), the ``/hopper/set_terrain``
service (as sim_node's; it stops a moving floor) and the latched ``/hopper/terrain``, published again
whenever the floor moved (every period while it moves), before the state it shaped. With the
emulated robot, ``/hopper/emulator/true_state`` carries its true physical state with the stamp of
each ``/hopper/state`` (what the measurement should have said: evaluation only, never control).

Nothing here imports the emulator (PyBullet, hopper_sim) unless ``emulate`` is true.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import rclpy
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, String
from std_srvs.srv import SetBool, Trigger

from hopper_common import node_parameters, topics
from hopper_common.node_parameters import ParameterError, param
from hopper_common.node_parameters_ros import EXIT_CONFIG_ERROR, declare_node_parameters, given_parameters
from hopper_common.robot import PARAMETER_SETS, robot_parameters
from hopper_common.robot_claim import DEFAULT_ROBOT_ID, ROBOT, check_robot_id, robot_service
from hopper_common.robot_claim_ros import RobotClaimGuard
from hopper_common.ros_init import init_or_exit
from hopper_common.state import CONTACT, JOINT_NAMES, PHI_H, PHI_K, X0_1
from hopper_common.terrain_service import answer_set_terrain
from hopper_common.tf_ros import JointTfPublisher
from hopper_common.urdf import hopper_urdf
from hopper_msgs.msg import HopperState, TorqueCommand
from hopper_msgs.msg import Terrain as TerrainMsg
from hopper_msgs.srv import SetTerrain

from .can_link import CanLink, open_bus
from .command_matching import ANSWER_WAIT_S, CommandMatcher
from .conversions import Calibration
from .driver_core import DriverConfig, DriverCore, HopperReading, Mode

NODE_NAME = "driver_node"
# The policy node serves /hopper/estop/trigger and /hopper/estop/reset; the driver's own latch has
# its own services (to be listed in hopper_common.topics).
DRIVER_ESTOP_SERVICE = getattr(topics, "DRIVER_ESTOP_SERVICE", "/hopper/driver/estop")
DRIVER_REARM_SERVICE = getattr(topics, "DRIVER_REARM_SERVICE", "/hopper/driver/rearm")
DRIVER_HOLD_SERVICE = topics.DRIVER_HOLD_SERVICE


@dataclass(frozen=True)
class DriverNodeSettings:
    """driver_node's own parameters; every :class:`DriverConfig` field is one too (the two together
    are what ``config/driver.yaml`` writes out)."""

    config_file: str = param("", "a parameter file whose driver_node block applies under the command line")
    interface: str = param("socketcan", "python-can interface; the robot: socketcan on can0")
    channel: str = "can0"
    bitrate: int = param(1_000_000, minimum=10_000, maximum=8_000_000)
    calibration_file: str = param("", "YAML written by `ros2 run hopper_driver calibrate`")
    emulate: bool = param(False, "the emulated robot in this process on a virtual bus")
    emulator_robot: str = param("real", choices=sorted(PARAMETER_SETS))
    emulator_seed: int = param(0, minimum=0)
    # The emulated robot's hidden truths (the learning side never reads them, only the true-state topic).
    emulator_joint_damping: tuple[float, ...] = param((-1.0, -1.0), "[N m s/rad] the emulated robot's true hip, knee "
                                                      "damping; < 0: the emulator_robot set's", lengths=(2,))
    emulator_torque_scale: float = param(1.0, "the emulated motors' true torque constant / the driver's kt",
                                         minimum=0.5, maximum=2.0)
    emulator_test_stand: float = param(0.0, "> 0: the base clamped on the rail at this height [m], the joints free "
                                       "(the identification's excitation: hopper_learning excite)", minimum=0.0, maximum=1.0)
    emulator_initial_state: tuple[float, ...] = param(
        tuple(float(v) for v in X0_1[:6]), "h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot", lengths=(6,))
    emulator_floor_height: float = param(0.0, "[m] the emulated floor where the rail meets it "
                                         "(moving floor: the height of its fixed side)")
    emulator_slope: float = param(0.0, "[rad] the emulated floor, positive rises towards the knee side (+x)")
    # The defaults of hopper_sim.moving_floor (not imported: the robot's driver runs without hopper_sim);
    # test_driver_parameters holds them equal.
    emulator_moving_floor_hz: float = param(0.0, "> 0: the emulated floor is the paper's moving slope at this "
                                            "drive frequency [Hz]; 0: fixed", minimum=0.0, maximum=100.0)
    emulator_moving_floor_slopes: tuple[float, ...] = param((math.radians(-5.0), math.radians(15.0)),
                                                            "[rad] the range the moving floor's slope sweeps", lengths=(2,))
    emulator_moving_floor_pivot_x: float = param(-0.3, "[m] x of the moving floor's fixed side", minimum=-10.0, maximum=10.0)
    emulator_moving_floor_phase: float = param(0.0, "[rad] of the floor's drive at t = 0", minimum=-10.0, maximum=10.0)
    # stepped: the driver's 100 Hz loop advances the emulated board 10 x 1 ms per period (the
    # robot's time is immune to host stalls, like sim_node's realtime mode); threaded: the board
    # runs on its own thread against the wall clock (true concurrency; jitters with host load).
    emulator_clock: str = param("stepped", choices=("stepped", "threaded"))
    stamp_source: str = param("ros_time", "ros_time | steps (0, 10 ms, 20 ms, ... like sim_node's clock)",
                              choices=("ros_time", "steps"))
    diagnostics_period_s: float = param(1.0, minimum=0.0, exclusive_minimum=True, maximum=60.0)
    # Publish the first state only once this many subscribers matched /hopper/state (e.g. the
    # policy and a recorder), so a recorded episode starts with an answered state. The stepped
    # emulated robot waits frozen meanwhile; a real board keeps getting its keep-alive references.
    wait_for_subscribers: int = param(0, minimum=0, maximum=1000)
    emulator_operator: bool = param(True, "emulated robot: while the posture is held, the operator's hand holds "
                                    "the base at emulator_initial_state's height (the reset a robot run needs)")
    # What /hopper/driver/hold_posture holds between runs: x0^1's joint angles by default.
    hold_angles: tuple[float, ...] = param((float(X0_1[PHI_H]), float(X0_1[PHI_K])),
                                           "[rad] hip, knee held by /hopper/driver/hold_posture", lengths=(2,))
    robot_id: str = param(DEFAULT_ROBOT_ID, "this robot's id: in every state, the namespace of its services "
                          "(/<robot_id>/driver/estop); a second live driver_node or sim_node of it is refused")


def check_hold_angles(angles: tuple[float, ...], config: DriverConfig) -> None:
    """At start-up, not when the hold service is first called: a posture outside the joint limits."""
    for name, value, (lo, hi) in zip(("hip", "knee"), angles, (config.hip_limits, config.knee_limits)):
        if not lo <= value <= hi:
            raise ParameterError(f"{NODE_NAME} parameter hold_angles: {name} {value:g} rad is outside the {name} "
                                 f"limits [{lo:g}, {hi:g}] (hip_limits/knee_limits)")


def declared_defaults() -> dict[str, Any]:
    """Every parameter's declared default, as ``config/driver.yaml`` writes it."""
    return {**node_parameters.declared_defaults(DriverNodeSettings), **node_parameters.declared_defaults(DriverConfig)}


def file_parameters(path: Path) -> dict[str, Any]:
    """The ``driver_node: ros__parameters:`` (or ``/**``) block of a parameter file."""
    try:
        with open(path, encoding="utf-8") as f:
            document = yaml.safe_load(f) or {}
    except (OSError, yaml.YAMLError) as error:
        raise ParameterError(f"parameter config_file {str(path)!r}: {error}".replace("\n", " ")) from None
    for key in (NODE_NAME, f"/{NODE_NAME}", "/**"):
        block = document.get(key) if isinstance(document, dict) else None
        if isinstance(block, dict) and isinstance(block.get("ros__parameters"), dict):
            return dict(block["ros__parameters"])
    raise ParameterError(f"parameter config_file {str(path)!r}: no '{NODE_NAME}: ros__parameters:' block")


def require_emulator() -> None:
    """Import the emulator (its physics is hopper_sim's PyBullet simulator) or say what is missing.

    Only ``emulate:=true`` comes here: the driver of the real robot imports neither.
    """
    try:
        from . import emulator  # noqa: F401
    except ImportError as error:
        raise RuntimeError(
            f"emulate:=true needs the emulated robot's physics (hopper_sim with PyBullet), not importable here: {error}"
        ) from None


def to_time(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


class DriverNode(Node):
    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        config_file = given_parameters(self).get("config_file")
        from_file = file_parameters(Path(config_file)) if isinstance(config_file, str) and config_file else {}
        settings, self.config = declare_node_parameters(self, DriverNodeSettings, DriverConfig, extra=from_file)
        self.settings: DriverNodeSettings = settings
        check_hold_angles(settings.hold_angles, self.config)
        self.robot_id = check_robot_id(settings.robot_id)
        # Before the bus opens: refused here (ClaimRefused) while another node is this robot.
        self.claim = RobotClaimGuard(self, self.robot_id, ROBOT)
        self.claim.settle()
        values = {f.name: getattr(settings, f.name) for f in fields(DriverNodeSettings)}
        self.stamp_source = settings.stamp_source
        self.period_ns = int(round(self.config.control_period_s * 1e9))
        self.wait_for_subscribers = settings.wait_for_subscribers

        self.emulator = None
        self.rig = None
        self._emulator_stop = threading.Event()
        self._emulator_thread: threading.Thread | None = None
        self.emulator_clock = settings.emulator_clock
        calibration = Calibration()
        if values["calibration_file"]:
            from .calibrate import load_calibration

            calibration = load_calibration(values["calibration_file"])
        if values["emulate"]:
            require_emulator()
        if values["emulate"] and self.emulator_clock == "stepped":
            self.rig = self._stepped_emulator(values, calibration)
            self.core, self.link, self.bus = self.rig.core, self.rig.link, self.rig.driver_bus
        else:
            if values["emulate"]:
                self.bus, oracle = self._threaded_emulator(values)
                calibration = calibration if values["calibration_file"] else oracle
            else:
                self.bus = open_bus(str(values["interface"]), str(values["channel"]), int(values["bitrate"]))
            self.core = DriverCore(self.config, calibration)
            self.link = CanLink(self.bus, self.core)
        self.emulated = self.rig.emulator if self.rig is not None else self.emulator
        if self.emulated is not None:
            self._set_up_floor(settings)
            self._set_up_hold(settings)
        if not self.core.calibration.offsets_calibrated:
            self.get_logger().warning("no calibration_file: joint angles are relative to the board-reset pose")

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.state_pub = self.create_publisher(HopperState, topics.STATE, reliable)
        self.joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, reliable)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.command_sub = self.create_subscription(TorqueCommand, topics.COMMAND, self._on_command, reliable)
        self.create_subscription(Bool, topics.ESTOP, self._on_estop_topic, 10)
        self.create_service(Trigger, robot_service(DRIVER_ESTOP_SERVICE, self.robot_id), self._on_estop_service)
        self.create_service(Trigger, robot_service(DRIVER_REARM_SERVICE, self.robot_id), self._on_rearm_service)
        self.hold_angles = tuple(float(v) for v in settings.hold_angles)
        self.create_service(SetBool, robot_service(DRIVER_HOLD_SERVICE, self.robot_id), self._on_hold_service)
        self.create_timer(float(values["diagnostics_period_s"]), self._publish_diagnostics)
        # As robot_state_publisher does: the URDF of the parameter set the driver runs, latched.
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.description_pub = self.create_publisher(String, topics.ROBOT_DESCRIPTION, latched)
        robot = robot_parameters(self.config.robot)
        self.description_pub.publish(String(data=hopper_urdf(robot, visuals=True, limits=True)))
        self.tf = JointTfPublisher(self, robot)
        self.terrain_pub = self.true_state_pub = None
        self._published_terrain: tuple[float, float] | None = None
        if self.emulated is not None:
            self.terrain_pub = self.create_publisher(TerrainMsg, topics.TERRAIN, latched)
            self.true_state_pub = self.create_publisher(HopperState, topics.EMULATOR_TRUE_STATE, reliable)
            self.create_service(SetTerrain, robot_service(topics.SET_TERRAIN_SERVICE, self.robot_id), self._on_set_terrain)
            self._publish_terrain()
        # The stepped emulated robot's time (it waits for each command): what a guard of it must count.
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, reliable) if self.rig is not None else None
        self.published = 0
        self.commands = CommandMatcher(self.config.watchdog_periods * self.period_ns)
        self._last_stamp_ns = -1
        self._last_mode = self.core.mode
        self._stop = threading.Event()
        self._loop_thread = threading.Thread(target=self._loop, name="driver_loop", daemon=True)
        source = (f"emulated robot (virtual bus, {self.emulator_clock} clock)" if values["emulate"]
                  else f"{values['interface']}:{values['channel']}")
        self.get_logger().info(f"driver on {source}, torque limit {self.config.torque_limit:g} N m")

    # ------------------------------------------------------------------ set-up
    def _emulator_config(self, values: dict[str, Any]) -> Any:
        from .emulator import EmulatorConfig

        damping = tuple(float(v) for v in values["emulator_joint_damping"])
        return EmulatorConfig(robot=str(values["emulator_robot"]), seed=int(values["emulator_seed"]),
                              joint_damping=None if min(damping) < 0 else damping,  # type: ignore[arg-type]
                              torque_scale=float(values["emulator_torque_scale"]))

    def _stepped_emulator(self, values: dict[str, Any], calibration: Calibration) -> Any:
        from .lockstep import LockstepRig

        state = [float(v) for v in values["emulator_initial_state"]]
        # Without a calibration file: what a perfect calibrate run finds on the emulated board.
        return LockstepRig(self.config, self._emulator_config(values), initial_state=state,
                           calibration=calibration if values["calibration_file"] else "oracle", transport="in_process")

    def _set_up_floor(self, p: DriverNodeSettings) -> None:
        from hopper_sim.moving_floor import MovingFloor

        try:
            if p.emulator_moving_floor_hz > 0:
                self.emulated.set_moving_floor(MovingFloor(
                    p.emulator_moving_floor_hz, tuple(p.emulator_moving_floor_slopes), p.emulator_moving_floor_pivot_x,
                    p.emulator_floor_height, p.emulator_moving_floor_phase))
            else:
                self.emulated.set_terrain(p.emulator_floor_height, p.emulator_slope)
        except ValueError as error:  # nothing runs yet: close what the set-up opened
            if self.rig is not None:
                self.rig.close()
            else:
                self._close_emulator()
                self.bus.shutdown()
            raise ParameterError(f"{NODE_NAME} parameters emulator_floor_height/emulator_slope/emulator_moving_floor_*: "
                                 f"{error}") from None

    def _set_up_hold(self, p: DriverNodeSettings) -> None:
        """The test stand if asked for; and the operator's hands hold the emulated robot in its initial state
        until a controller's first command (or the hold service) takes over, so it never drops uncontrolled."""
        if p.emulator_test_stand > 0:
            try:
                self.emulated.test_stand(p.emulator_test_stand)
            except ValueError as error:
                self._close_emulator()
                raise ParameterError(f"{NODE_NAME} parameter emulator_test_stand: {error}") from None
        held = list(p.emulator_initial_state)
        if p.emulator_test_stand > 0:
            held[0], held[1] = p.emulator_test_stand, 0.0
        self.emulated.hold(held)

    def _release_initial_hold(self) -> None:
        if self.emulated is not None and self.emulated.held_state is not None:
            self.emulated.hold(None)
            self.get_logger().info("emulated robot released: a controller answered")

    def _threaded_emulator(self, values: dict[str, Any]) -> tuple[Any, Calibration]:
        import can

        from .emulator import Emulator
        from .lockstep import unique_virtual_channel

        # The board thread must run every millisecond: shorten the interpreter's 5 ms GIL slice.
        sys.setswitchinterval(0.0005)
        channel = unique_virtual_channel("driver_node")
        emulator_bus = can.Bus(interface="virtual", channel=channel)
        state = [float(v) for v in values["emulator_initial_state"]]
        self.emulator = Emulator(emulator_bus, self._emulator_config(values), state=state)
        self.emulator.hold(state)  # from its first cycle on (see _set_up_hold)
        self._emulator_bus = emulator_bus
        self._emulator_thread = threading.Thread(
            target=self.emulator.run_realtime, args=(self._emulator_stop,), name="emulator", daemon=True)
        self._emulator_thread.start()
        # What a perfect calibrate run finds on this emulated board (a calibration_file overrides it).
        return can.Bus(interface="virtual", channel=channel), Calibration().with_offsets(self.emulator.true_joint_offsets())

    def start(self) -> None:
        if self.rig is not None:
            if not self.rig.start():
                self.get_logger().error(f"emulated robot: {self.core.reason}")
        else:
            self.link.start_receiver()
            self.link.start()
        self._loop_thread.start()

    def stop(self) -> None:
        self._stop.set()
        self.commands.release()
        if self._loop_thread.is_alive():
            self._loop_thread.join(timeout=1.0)
        self.link.shutdown()
        if self.rig is not None:
            self.rig.cycle()  # the emulated board takes the disable frames
            self.rig.close()
            return
        time.sleep(0.005)  # let the emulated board take the disable frames
        self._close_emulator()
        self.bus.shutdown()

    def _close_emulator(self) -> None:
        self._emulator_stop.set()
        if self._emulator_thread is not None:
            self._emulator_thread.join(timeout=1.0)
            self._emulator_bus.shutdown()
            self.emulator.physics.sim.close()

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
        deadline = time.monotonic()
        step = 0
        while not self._stop.is_set():
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -5 * period:
                deadline = time.monotonic()  # a stall: restart the schedule instead of bursting
            waiting = self.wait_for_subscribers > 0 and self.state_pub.get_subscription_count() < self.wait_for_subscribers
            if self.rig is not None:
                if waiting:
                    continue
                # Emulated time waits for the answer to the last state (see command_matching).
                if self.command_sub.get_publisher_count() > 0:
                    self.commands.wait_for_answer(ANSWER_WAIT_S)
                self.rig.run(period)  # ten emulated board cycles, then the driver's tick
                reading = self.rig.last_reading
            else:
                reading = self.link.tick()
            if waiting:
                continue
            self.wait_for_subscribers = 0
            if reading is not None:
                stamp_ns = step * self.period_ns if self.stamp_source == "steps" else self.get_clock().now().nanoseconds
                stamp_ns = max(stamp_ns, self._last_stamp_ns + 1)
                if self.terrain_pub is not None:
                    self._publish_terrain()
                if self.clock_pub is not None:
                    self.clock_pub.publish(Clock(clock=to_time(int(round(self.rig.now * 1e9)))))
                self._publish(reading, stamp_ns)
                step += 1
            if self.core.mode != self._last_mode:
                self._last_mode = self.core.mode
                text = f"driver {self.core.mode.value}: {self.core.reason}"
                if self.core.mode in (Mode.SAFE, Mode.ESTOP):
                    self.get_logger().error(text)
                else:
                    self.get_logger().info(text)
                self._publish_diagnostics()

    def _publish(self, reading: HopperReading, stamp_ns: int) -> None:
        self._last_stamp_ns = stamp_ns
        x = reading.x
        msg = HopperState(robot_id=self.robot_id)
        msg.header.stamp = to_time(stamp_ns)
        msg.header.frame_id = "world"
        msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot = (float(v) for v in x[:6])
        msg.contact = bool(x[CONTACT] > 0.5)
        msg.foot_force = float(reading.foot_force)
        self.commands.state_published(stamp_ns)
        self.state_pub.publish(msg)
        if self.true_state_pub is not None:
            truth = HopperState(robot_id=self.robot_id)
            truth.header = msg.header
            x_true = self.emulated.state
            truth.h, truth.h_dot, truth.phi_h, truth.phi_h_dot, truth.phi_k, truth.phi_k_dot = (float(v) for v in x_true[:6])
            truth.contact = bool(x_true[CONTACT] > 0.5)
            truth.foot_force = float(self.emulated.foot_force)
            self.true_state_pub.publish(truth)
        joints = JointState()
        joints.header = msg.header
        joints.name = list(JOINT_NAMES)
        joints.position = [float(x[0]), float(x[2]), float(x[4])]
        joints.velocity = [float(x[1]), float(x[3]), float(x[5])]
        joints.effort = [0.0, float(reading.applied_torque[0]), float(reading.applied_torque[1])]
        self.joint_pub.publish(joints)
        self.tf.publish(msg.header.stamp, float(x[0]), float(x[2]), float(x[4]))
        self.published += 1

    def _publish_terrain(self) -> None:
        """/hopper/terrain when the emulated floor differs from the last one published."""
        terrain = self.emulated.terrain
        current = (float(terrain.floor_height), float(terrain.slope))
        if current != self._published_terrain:
            self._published_terrain = current
            self.terrain_pub.publish(TerrainMsg(floor_height=current[0], slope=current[1]))

    # ------------------------------------------------------------------ callbacks
    def _on_set_terrain(self, request: SetTerrain.Request, response: SetTerrain.Response) -> SetTerrain.Response:
        return answer_set_terrain(
            response, lambda: self.emulated.set_terrain(request.terrain.floor_height, request.terrain.slope),
            self._publish_terrain)

    def _on_command(self, msg: TorqueCommand) -> None:
        stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        hip, knee = float(msg.hip), float(msg.knee)
        def apply() -> None:
            self._release_initial_hold()  # before the command: the loop may step the board as soon as it is applied
            self.link.command(hip, knee)

        if not self.commands.receive(stamp_ns, apply):
            self.get_logger().warn(f"command refused: {self.commands.last_refusal}", throttle_duration_sec=1.0)

    def _on_estop_topic(self, msg: Bool) -> None:
        if msg.data:
            self.link.estop(f"{topics.ESTOP} topic")

    def _on_estop_service(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.link.estop(f"{DRIVER_ESTOP_SERVICE} service")
        response.success, response.message = True, "e-stop latched: zero torque"
        return response

    def _on_rearm_service(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok, message = self.link.rearm()
        response.success, response.message = ok, message
        return response

    def _on_hold_service(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        ok, message = self.link.hold_posture(self.hold_angles) if request.data else self.link.release_posture()
        self._release_initial_hold()  # the operator's hold takes over from the start-up hold
        if ok and self.emulated is not None and self.settings.emulator_operator:
            # The emulated operator: holds the base at the start height while the leg is held, lets go at the release.
            self.emulated.clamp_base(float(self.settings.emulator_initial_state[0]) if request.data else None)
        response.success, response.message = ok, message
        if ok:
            self.get_logger().info(f"{DRIVER_HOLD_SERVICE}: {message}")
        return response

    def _publish_diagnostics(self) -> None:
        diagnostics = self.link.diagnostics()
        status = DiagnosticStatus()
        status.level = bytes([diagnostics.level])
        status.name = f"{NODE_NAME}: hopper CAN driver"
        status.hardware_id = "blmc+optoforce"
        status.message = diagnostics.message
        matcher = self.commands
        values = {**diagnostics.values, "states_published": str(self.published),
                  "commands_received": str(matcher.commands_received), "stale_commands": str(matcher.stale_commands),
                  "ahead_commands": str(matcher.ahead_commands),
                  "answer_timeouts": str(matcher.answer_timeouts),
                  "max_answer_wait_ms": f"{matcher.max_answer_wait_s * 1e3:.2f}"}
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self.diag_pub.publish(array)


def main(args: list[str] | None = None) -> None:
    init_or_exit(args, [NODE_NAME])
    node = None
    exit_code = 0
    try:
        try:
            node = DriverNode()
        except (ValueError, RuntimeError, OSError) as error:
            print(f"{NODE_NAME}: {error}", file=sys.stderr)
            if "cannot open CAN bus" in str(error):
                print(f"{NODE_NAME}: for the emulated robot run with -p emulate:=true", file=sys.stderr)
            raise SystemExit(EXIT_CONFIG_ERROR) from None
        node.start()
        # The 100 Hz loop has its own thread; the callbacks are short. A MultiThreadedExecutor
        # busy-waits while its one (mutually exclusive) callback group is taken, which starved the
        # loop of the GIL: 0.6-0.8 CPU s/s in the executor and 28-52 states/s instead of 100 in 2 of
        # 4 runs with policy_node and the recorder (see rclpy issue 1452 on its overhead).
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and node.claim.refusal is None:
            executor.spin_once(timeout_sec=0.1)
        if node.claim.refusal is not None:  # an older node of this robot appeared (two graphs joined)
            print(f"{NODE_NAME}: stopping: {node.claim.refusal}", file=sys.stderr)
            exit_code = EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if exit_code:
        raise SystemExit(exit_code)


if __name__ == "__main__":
    main()
