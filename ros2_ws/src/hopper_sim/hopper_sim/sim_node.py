"""ROS 2 node around :class:`hopper_sim.simulator.HopperSimulator` at 100 Hz.

Publishes ``/joint_states`` (rail, hip, knee), ``/hopper/state``, ``/clock`` (the simulated time),
the latched ``/hopper/terrain`` (again at every step while the floor moves), the latched
``/robot_description`` (the URDF it runs, with the limits the stack enforces), ``/tf`` (the joint
frames of every state) and the latched ``/tf_static``, and ``/diagnostics`` (running totals of the
command decisions and the realtime clock's overruns and real-time factor, ``hopper_common.run_health``);
subscribes ``/hopper/command``; serves ``/hopper/reset`` and
``/hopper/set_terrain``. Every state is stamped with the simulated time; the command answering it
carries the same stamp (see :mod:`hopper_sim.command_arbiter` for what happens otherwise).

Clock modes (parameter ``clock_mode``):
  * ``realtime``: a dedicated thread ticks on absolute 10 ms deadlines of the wall clock;
  * ``lockstep``: after publishing a state, wait for the command stamped with it (at most
    ``lockstep_timeout_s``, then zero torque and a warning), then step at once.

Moving floor (``moving_floor_hz`` > 0): :mod:`hopper_sim.moving_floor` moves the floor every control
step on the simulated clock, hinged at ``moving_floor_pivot_x`` at height ``floor_height`` (``slope``
is then unused); a ``/hopper/set_terrain`` request stops it and sets that fixed floor.

Physics lives in the simulator; this module only translates parameters and messages.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from hopper_common import topics
from hopper_common.node_parameters import ParameterError, param
from hopper_common.node_parameters_ros import EXIT_CONFIG_ERROR, declare_node_parameters, exit_on_parameter_error, watch_runtime_parameters
from hopper_common.robot import PARAMETER_SETS
from hopper_common.robot_claim import DEFAULT_ROBOT_ID, ROBOT, ClaimRefused, check_robot_id, robot_service
from hopper_common.robot_claim_ros import RobotClaimGuard, say_stopping
from hopper_common.ros_init import init_or_exit
from hopper_common.run_health import SIM_BAD_COMMANDS, SIM_COMMAND_PREFIX, SIM_OVERRUNS, SIM_REAL_TIME_FACTOR, SIM_TIME, SIM_WALL_TIME
from hopper_common.state import CONTACT, CONTROL_PERIOD_S, JOINT_NAMES, X0_1
from hopper_common.terrain_service import answer_set_terrain
from hopper_common.tf_ros import JointTfPublisher
from hopper_common.urdf import hopper_urdf
from hopper_msgs.msg import HopperState, TorqueCommand
from hopper_msgs.msg import Terrain as TerrainMsg
from hopper_msgs.srv import ResetState, SetTerrain

from .command_arbiter import Command, CommandArbiter, DeadlineTicker, WarningThrottle
from .moving_floor import DEFAULT_FREQUENCY_HZ, DEFAULT_PIVOT_X_M, PAPER_SLOPE_RANGE_RAD, MovingFloor, drive
from .sim_node_entry import NODE_NAME, claim_stop_signals
from .simulator import HopperSimulator, SimConfig

PERIOD_NS = int(round(CONTROL_PERIOD_S * 1e9))
CLOCK_MODES = ("realtime", "lockstep")
# name -> what a ``ros2 param set`` does; the others are read once at start-up (friction too: a contact
# model changed mid-run would make a run no configuration describes).
RUNTIME_PARAMETERS = {
    "floor_height": "a fixed floor from the next step, as /hopper/set_terrain (refused while the floor moves or "
                    "where it would bury the robot); /hopper/terrain is the floor in force",
    "slope": "as floor_height",
}


@dataclass(frozen=True)
class SimNodeSettings:
    """sim_node's parameters (``config/sim_node.yaml`` writes out these defaults)."""

    robot: str = param("sim", f"robot parameter set ({', '.join(sorted(PARAMETER_SETS))}) or parameter file (*.yaml)")
    substep_s: float = param(SimConfig().substep_s, "physics substep [s]; divides the 10 ms control step",
                             minimum=0.0, exclusive_minimum=True, maximum=CONTROL_PERIOD_S)
    contact_threshold: float = param(-1.0, "foot force cutoff for c [N]; < 0: the robot's contact_force_threshold")
    friction: float = param(SimConfig().friction, "foot friction coefficient", minimum=0.0, maximum=100.0)
    solver_iterations: int = param(SimConfig().solver_iterations, minimum=1, maximum=10_000)
    action_noise: float = param(0.0, "beta of u + N(0, beta I) [N^2 m^2]", minimum=0.0, maximum=100.0)
    seed: int = param(0, "action-noise seed", minimum=0)
    initial_state: tuple[float, ...] = param(tuple(float(v) for v in X0_1[:6]),
                                             "h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot", lengths=(6, 7))
    floor_height: float = param(0.0, "[m]")
    slope: float = param(0.0, "[rad], positive rises towards the knee side (+x)")
    moving_floor_hz: float = param(0.0, f"> 0: the floor moves (the paper's moving slope; {DEFAULT_FREQUENCY_HZ:g} Hz "
                                   "is one sweep per 2 s run) [Hz]; 0: fixed", minimum=0.0, maximum=100.0)
    moving_floor_slopes: tuple[float, ...] = param(PAPER_SLOPE_RANGE_RAD, "[rad] the range the moving floor's slope sweeps",
                                                   lengths=(2,))
    moving_floor_pivot_x: float = param(DEFAULT_PIVOT_X_M, "[m] x of the moving floor's fixed side (its height: floor_height)",
                                        minimum=-10.0, maximum=10.0)
    moving_floor_phase: float = param(0.0, "[rad] of the floor's drive at t = 0", minimum=-10.0, maximum=10.0)
    clock_mode: str = param("realtime", choices=CLOCK_MODES)
    # Positive: at <= 0 the lockstep clock would never wait for the controller and free-run.
    lockstep_timeout_s: float = param(1.0, "lockstep: zero torque after waiting this long for the command",
                                      minimum=0.0, exclusive_minimum=True, maximum=3600.0)
    warning_period_s: float = param(1.0, "throttle of the bad-command warnings [s]", minimum=0.0, maximum=3600.0)
    realtime_priority: int = param(0, "> 0: SCHED_FIFO priority of the simulation and executor threads",
                                   minimum=0, maximum=99)
    # Hold the clock at t = 0 until this many subscribers are matched to /hopper/state and a
    # controller's /hopper/command publisher is matched (0: start at once), so that a recorder and
    # the controller see the episode from x0 instead of joining while DDS discovery runs.
    wait_for_subscribers: int = param(0, minimum=0, maximum=1000)
    # DDS matches the two ends separately: our writer can see a reader before that reader has matched
    # our writer and would drop the first samples. No API shows the remote side's match, so the clock
    # waits this long after the local match (the remote match was seen to lag by up to ~20 ms).
    peer_settle_s: float = param(0.2, minimum=0.0, maximum=60.0)
    diagnostics_period_s: float = param(1.0, "the command and real-time counters go to /diagnostics this often [s]",
                                        minimum=0.0, exclusive_minimum=True, maximum=60.0)
    robot_id: str = param(DEFAULT_ROBOT_ID, "this robot's id: in every state, the namespace of its services "
                          "(/<robot_id>/reset); a second live sim_node or driver_node of it is refused")


def to_time(stamp_ns: int) -> Time:
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)


def from_time(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def state_message(state: np.ndarray, foot_force: float, stamp_ns: int, robot_id: str) -> HopperState:
    msg = HopperState(robot_id=robot_id)
    msg.header.stamp = to_time(stamp_ns)
    msg.header.frame_id = "world"
    msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot = (float(v) for v in state[:6])
    msg.contact = bool(state[CONTACT] > 0.5)
    msg.foot_force = float(foot_force)
    return msg


class SimNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        (p,) = declare_node_parameters(self, SimNodeSettings, runtime=RUNTIME_PARAMETERS)
        self.settings: SimNodeSettings = p
        self.clock_mode = p.clock_mode
        initial = list(p.initial_state)
        self.lockstep_timeout_s = p.lockstep_timeout_s
        try:
            check_robot_id(p.robot_id)
        except ValueError as error:
            raise ParameterError(str(error)) from None
        try:
            config = SimConfig(
                robot=p.robot, substep_s=p.substep_s,
                contact_threshold=None if p.contact_threshold < 0 else p.contact_threshold,
                friction=p.friction, solver_iterations=p.solver_iterations, action_noise=p.action_noise, seed=p.seed,
            )
        except ValueError as error:  # what only the simulator knows, e.g. a substep not dividing 10 ms
            raise ParameterError(f"{NODE_NAME} parameters: {error}") from None
        self.sim = HopperSimulator(config)
        try:
            self.moving_floor = (MovingFloor(p.moving_floor_hz, tuple(p.moving_floor_slopes), p.moving_floor_pivot_x,
                                             p.floor_height, p.moving_floor_phase) if p.moving_floor_hz > 0 else None)
            if self.moving_floor is not None:
                drive(self.sim, self.moving_floor, 0.0)
            else:
                self.sim.set_terrain(p.floor_height, p.slope)
            self.sim.reset(initial)
        except ValueError as error:  # the simulator's physical ranges (floor, rail, joints, rates)
            self.sim.close()
            raise ParameterError(f"{NODE_NAME} parameters floor_height/slope/moving_floor_*/initial_state: {error}") from None
        # Before the node publishes or serves anything: refused here while another node is this robot.
        self.claim = RobotClaimGuard(self, p.robot_id, ROBOT)
        try:
            self.claim.settle()
        except ClaimRefused:
            self.sim.close()
            raise
        self.arbiter = CommandArbiter(self.sim.robot.max_torque)
        self.throttle = WarningThrottle(p.warning_period_s)
        self.stamp_ns = 0
        self.decisions: dict[str, int] = {}
        self._cond = threading.Condition()
        self._requests: queue.Queue[tuple[Callable[[], Any], threading.Event, list[Any]]] = queue.Queue()
        self._stop = threading.Event()

        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.state_pub = self.create_publisher(HopperState, topics.STATE, reliable)
        self.joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, reliable)
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, reliable)
        self.terrain_pub = self.create_publisher(TerrainMsg, topics.TERRAIN, latched)
        self.command_sub = self.create_subscription(TorqueCommand, topics.COMMAND, self._on_command, reliable)
        self.wait_for_subscribers = p.wait_for_subscribers
        self.create_service(ResetState, robot_service(topics.RESET_SERVICE, p.robot_id), self._on_reset)
        self.create_service(SetTerrain, robot_service(topics.SET_TERRAIN_SERVICE, p.robot_id), self._on_set_terrain)
        self._publish_terrain()
        # As robot_state_publisher: the URDF this simulator runs (plus visuals), latched for late viewers.
        self.description_pub = self.create_publisher(String, topics.ROBOT_DESCRIPTION, latched)
        self.description_pub.publish(String(data=hopper_urdf(self.sim.robot, config.geometry, visuals=True, limits=True)))
        self.tf = JointTfPublisher(self, self.sim.robot)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, reliable)
        self.create_timer(p.diagnostics_period_s, self.publish_diagnostics)
        self._ticker: DeadlineTicker | None = None
        self._clock_started: tuple[float, int] | None = None  # (monotonic s, stamp ns) when the clock started
        self._thread = threading.Thread(target=self._run, name="hopper_sim_loop", daemon=True)
        watch_runtime_parameters(self, RUNTIME_PARAMETERS, lambda: self.settings, self._apply_settings)
        self.get_logger().info(
            f"robot {self.sim.robot.name}, {self.clock_mode} clock, substep {config.substep_s * 1e3:g} ms, "
            f"start {initial}"
        )

    # ------------------------------------------------------------ callbacks
    def _on_command(self, msg: TorqueCommand) -> None:
        with self._cond:
            self.arbiter.receive(Command(from_time(msg.header.stamp), float(msg.hip), float(msg.knee)))
            self._cond.notify_all()

    def _in_sim_thread(self, action: Callable[[], Any], timeout_s: float = 5.0) -> Any:
        """Run ``action`` between two steps of the simulation thread and return its result."""
        done, result = threading.Event(), []
        self._requests.put((action, done, result))
        with self._cond:
            self._cond.notify_all()
        if not done.wait(timeout_s):
            raise TimeoutError("the simulation thread did not answer")
        if isinstance(result[0], Exception):
            raise result[0]
        return result[0]

    def _on_reset(self, request: ResetState.Request, response: ResetState.Response) -> ResetState.Response:
        x = [request.h, request.h_dot, request.phi_h, request.phi_h_dot, request.phi_k, request.phi_k_dot]
        try:
            state, stamp = self._in_sim_thread(lambda: self._reset_and_publish(x))
        except (ValueError, TimeoutError) as error:
            response.success, response.message = False, f"reset refused, the simulation goes on: {error}"
            return response
        response.success, response.message = True, f"reset at t = {stamp * 1e-9:.2f} s"
        response.state = state_message(state, self.sim.foot_force, stamp, self.settings.robot_id)
        return response

    def _on_set_terrain(self, request: SetTerrain.Request, response: SetTerrain.Response) -> SetTerrain.Response:
        height, slope = request.terrain.floor_height, request.terrain.slope
        def fixed_floor() -> Any:
            terrain = self.sim.set_terrain(height, slope, on_rail=True)
            self.moving_floor = None  # only once the new floor is accepted
            return terrain

        return answer_set_terrain(response, lambda: self._in_sim_thread(fixed_floor), self._publish_terrain)

    def _apply_settings(self, new: SimNodeSettings) -> None:
        """A ``ros2 param set`` of :data:`RUNTIME_PARAMETERS`: the floor, set between two steps by
        the rules of /hopper/set_terrain (on the rail, not into the robot)."""
        old = self.settings
        floor = (new.floor_height, new.slope)
        if floor != (old.floor_height, old.slope):
            if self.moving_floor is not None:
                raise ParameterError(f"{NODE_NAME}: the floor moves (moving_floor_hz {old.moving_floor_hz:g}); "
                                     f"{topics.SET_TERRAIN_SERVICE} stops it and sets a fixed floor")
            try:
                self._in_sim_thread(lambda: self.sim.set_terrain(*floor, on_rail=True))
            except (ValueError, TimeoutError) as error:
                raise ParameterError(f"{NODE_NAME}: floor refused, it stays: {error}") from None
            self._publish_terrain()
        self.settings = new

    # --------------------------------------------------------- sim thread
    def _reset_and_publish(self, x: list[float]) -> tuple[np.ndarray, int]:
        state = self.sim.reset(x)
        # A new stamp, so no answer to the old state can apply; one period is skipped so that a
        # recording shows the reset as a hole in the stamps (hopper_common.bag.episodes starts an episode there).
        self.stamp_ns += 2 * PERIOD_NS
        self._publish_state()
        return state, self.stamp_ns

    def _serve_requests(self) -> None:
        while True:
            try:
                action, done, result = self._requests.get_nowait()
            except queue.Empty:
                return
            try:
                result.append(action())
            except Exception as error:  # handed back to the service callback
                result.append(error)
            done.set()

    def _publish_terrain(self) -> None:
        t = self.sim.terrain
        self.terrain_pub.publish(TerrainMsg(floor_height=t.floor_height, slope=t.slope))

    def _publish_state(self) -> None:
        stamp = to_time(self.stamp_ns)
        state = self.sim.state
        self.clock_pub.publish(Clock(clock=stamp))
        msg = state_message(state, self.sim.foot_force, self.stamp_ns, self.settings.robot_id)
        self.state_pub.publish(msg)
        joints = JointState()
        joints.header = msg.header
        joints.name = list(JOINT_NAMES)
        joints.position = [float(state[0]), float(state[2]), float(state[4])]
        joints.velocity = [float(state[1]), float(state[3]), float(state[5])]
        joints.effort = [0.0, float(self.sim.applied_torque[0]), float(self.sim.applied_torque[1])]
        self.joint_pub.publish(joints)
        self.tf.publish(msg.header.stamp, float(state[0]), float(state[2]), float(state[4]))

    def _advance(self, timed_out: bool = False) -> None:
        with self._cond:
            decision = self.arbiter.decide(self.stamp_ns, timed_out)
        self.decisions[decision.reason] = self.decisions.get(decision.reason, 0) + 1
        if decision.reason not in ("ok",) and self.throttle.should_warn(decision.reason):
            zero = "" if decision.accepted else "zero torque: "
            self.get_logger().warning(f"{zero}{decision.reason} command at t = {self.stamp_ns * 1e-9:.2f} s ({decision.detail})")
        if self.moving_floor is not None:  # the floor of this step, published before the state it shapes
            drive(self.sim, self.moving_floor, self.stamp_ns * 1e-9)
            self._publish_terrain()
        self.sim.step((decision.hip, decision.knee))
        self.stamp_ns += PERIOD_NS
        self._publish_state()

    def _run(self) -> None:
        try:
            self._loop()
        except Exception as error:  # the context goes away under us at Ctrl-C
            if rclpy.ok(context=self.context) and not self._stop.is_set():
                self.get_logger().error(f"simulation thread stopped: {error!r}")
                raise

    def raise_priority(self) -> None:
        """Give the calling thread SCHED_FIFO priority ``realtime_priority`` (if > 0 and allowed)."""
        priority = self.settings.realtime_priority
        if priority <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as error:
            self.get_logger().warning(f"realtime_priority {priority} not applied: {error}")

    def _wait_for_peers(self) -> None:
        if self.wait_for_subscribers <= 0:
            return
        self.get_logger().info(f"holding t = 0 until {self.wait_for_subscribers} subscriber(s) of {topics.STATE} "
                               f"and a {topics.COMMAND} publisher are matched")
        while not self._stop.is_set() and (
            self.state_pub.get_subscription_count() < self.wait_for_subscribers
            or self.command_sub.get_publisher_count() < 1
        ):
            self._stop.wait(0.01)
        self._stop.wait(self.settings.peer_settle_s)
        self.get_logger().info("peers matched: starting the clock")

    def _loop(self) -> None:
        self.raise_priority()
        self._wait_for_peers()
        self._publish_state()
        self._clock_started = (time.monotonic(), self.stamp_ns)
        ticker = self._ticker = DeadlineTicker(CONTROL_PERIOD_S) if self.clock_mode == "realtime" else None
        while not self._stop.is_set():
            self._serve_requests()
            if ticker is not None:
                ticker.wait()
                self._serve_requests()
                self._advance()
                continue
            with self._cond:
                answered = self._cond.wait_for(
                    lambda: self.arbiter.has_answer(self.stamp_ns) or not self._requests.empty() or self._stop.is_set(),
                    timeout=self.lockstep_timeout_s,
                )
            if self._stop.is_set() or not self._requests.empty():
                continue
            self._advance(timed_out=not answered)

    def publish_diagnostics(self) -> None:
        """Running totals (``hopper_common.run_health`` reads them): every command decision by reason,
        the realtime clock's overruns and how simulated time kept up with the wall clock."""
        decisions = dict(self.decisions)  # written by the simulation thread
        values = {SIM_COMMAND_PREFIX + reason: str(n) for reason, n in sorted(decisions.items())}
        values[SIM_OVERRUNS] = str(self._ticker.overruns if self._ticker is not None else 0)
        values["clock_mode"] = self.clock_mode
        if self._clock_started is not None:
            wall_s = time.monotonic() - self._clock_started[0]
            sim_s = (self.stamp_ns - self._clock_started[1]) * 1e-9
            values.update({SIM_TIME: f"{sim_s:.2f}", SIM_WALL_TIME: f"{wall_s:.2f}"})
            if wall_s > 0 and self.clock_mode == "realtime":
                values[SIM_REAL_TIME_FACTOR] = f"{sim_s / wall_s:.4f}"
        bad = sum(decisions.get(reason, 0) for reason in SIM_BAD_COMMANDS)
        status = DiagnosticStatus(level=DiagnosticStatus.WARN if bad else DiagnosticStatus.OK,
                                  name=f"hopper_sim: {NODE_NAME}", hardware_id="hopper_sim",
                                  message=f"{bad} zero-torque steps (bad commands)" if bad else "ok")
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(array)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.sim.close()


def main(args: list[str] | None = None, stop: list[int] | None = None) -> None:
    """Run the node until SIGINT/SIGTERM. ``stop`` is the signal list of :mod:`hopper_sim.sim_node_entry`,
    which claims both signals before this module's imports; without it they are claimed here."""
    # Our own handlers only record the signal; the loop below checks between spins. rclpy's handler
    # is not installed until rclpy.init, after 1-2.5 s of imports: a node started in the background
    # of a script inherits SIGINT *ignored* (POSIX) and lost every SIGINT of that window for good.
    init_or_exit(args, [NODE_NAME], signal_handler_options=SignalHandlerOptions.NO)
    if stop is None:
        stop = claim_stop_signals()
    node = None
    executor = None
    exit_code = 0
    try:
        try:
            node = SimNode()
        except (ParameterError, ClaimRefused) as error:
            exit_on_parameter_error(NODE_NAME, error)
        node.raise_priority()
        node.start()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        refusal = node.claim.spin(executor, stop)
        if refusal is not None:  # an older node of this robot appeared (two graphs joined)
            say_stopping(NODE_NAME, refusal)
            exit_code = EXIT_CONFIG_ERROR
    except ExternalShutdownException:
        pass
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    if exit_code:
        raise SystemExit(exit_code)


if __name__ == "__main__":
    main()
