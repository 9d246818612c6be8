"""policy_node: answers every /hopper/state with a /hopper/command and the policy's terms.

A thin ROS wrapper around :class:`~hopper_controller.controller.PolicyController` and
:class:`~hopper_controller.safety.SafetySupervisor` (see those for the rules). Per state it
publishes a TorqueCommand and a PolicyOutput (k, K row-major, x_hat, u of ``eq:ilqr_policy``),
both stamped with the state's stamp. The safety rules run on the robot's clock
(:mod:`hopper_controller.robot_clock`: the graph's ``/clock`` while it has a publisher, the wall
clock otherwise) with a wall-clock backstop (``watchdog_backstop_s``). Arming and the e-stop go through std_srvs/Trigger services
and the /hopper/estop topic (True latches; only the reset service releases it); status goes to
/diagnostics. The network runs in numpy: torch is never imported here.

A policy file that cannot be run, or a bad parameter, stops the node at start-up with a message
naming the problem (exit status 2).
"""

from __future__ import annotations

import gc
import os
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import rclpy
import rclpy.executors
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from hopper_common import topics
from hopper_common.node_parameters import ParameterError, param
from hopper_common.node_parameters_ros import EXIT_CONFIG_ERROR, declare_node_parameters, watch_runtime_parameters
from hopper_common.policy.kinds import POLICY_CLASSES
from hopper_common.robot import PARAMETER_SETS, robot_parameters
from hopper_common.robot_claim import CONTROLLER, DEFAULT_ROBOT_ID, ClaimRefused, check_robot_id, robot_service
from hopper_common.robot_claim_ros import RobotClaimGuard, say_stopping
from hopper_common.ros_init import init_or_exit
from hopper_common.state import CONTROL_PERIOD_S
from hopper_msgs.msg import HopperState, PolicyOutput, TorqueCommand

from .controller import PolicyController
from .policy_source import PolicySourceError, load_configured_policy
from .robot_clock import WALL, RobotClock
from .runtime_changes import RUNTIME_PARAMETERS, check_runtime_change
from .safety import Level, Mode, SafetyConfig, SafetySupervisor

NODE_NAME = "policy_node"
EXECUTORS = ("events", "single_threaded")


@dataclass(frozen=True)
class Settings:
    """The node's parameters (``config/policy_node.yaml`` writes out these defaults; docs/operating.md's table)."""

    policy_kind: str = param("feedback_net", choices=sorted(POLICY_CLASSES))
    policy_file: str = param("", "file or run folder (its own files, not subfolders); empty: the bundled "
                                 "feedback policy (pd_hop: built-in)")
    robot_id: str = param(DEFAULT_ROBOT_ID, "the robot this node controls: only its states are answered, its "
                          "services are /<robot_id>/arm, ...; a second live controller of it is refused")
    robot: str = param("sim", f"robot parameter set ({', '.join(sorted(PARAMETER_SETS))}) or parameter file (*.yaml): the torque limit")
    torque_limit: float = param(0.0, "clamp [N m]; 0: the robot's max_torque; never above it", minimum=0.0)
    beta: float = param(0.0, "action noise variance, Sigma = beta I [N^2 m^2]", minimum=0.0, maximum=100.0)
    seed: int = param(0, "of the action-noise generator", minimum=0)
    autostart: bool = param(True, "idle -> running on the first valid state (simulator)")
    auto_recover: bool = param(True, "a fault clears on the next valid state (false: operator re-arms)")
    # Bounded: a watchdog of 1e9 periods is no watchdog. 200 periods (2 s at 100 Hz) is what a slow
    # peer (the tests' Python state publishers) needs at most; the robot runs with 3.
    watchdog_periods: float = param(3.0, "no state for this many control periods while running: fault",
                                    minimum=1.0, maximum=200.0)
    control_period_s: float = param(CONTROL_PERIOD_S, minimum=0.001, maximum=0.1)
    # The watchdog counts the robot's time; this catches a robot whose clock itself stopped. Above the
    # stepped emulation's answer wait (0.25 s), which a slowed robot may spend on one state.
    watchdog_backstop_s: float = param(1.0, "no state for this much wall time while running: fault, "
                                       "even when the robot's clock stopped [s]", minimum=0.01, maximum=60.0)
    diagnostics_period_s: float = param(1.0, minimum=0.0, exclusive_minimum=True, maximum=60.0)
    # States waiting to be answered. > 1 answers every state (the command-per-state contract; a
    # late answer is ignored by the simulator anyway); 1 answers only the newest after a stall.
    state_queue_depth: int = param(10, minimum=1, maximum=1000)
    executor: str = param("events", "events (rclpy's C++ EventsExecutor) | single_threaded", choices=EXECUTORS)
    realtime_priority: int = param(0, "> 0: SCHED_FIFO priority of every thread of the node (needs the right)",
                                   minimum=0, maximum=99)


ConfigError = ParameterError  # a parameter value the node cannot run with


def safety_config(settings: Settings) -> SafetyConfig:
    """The supervisor's configuration from the node's parameters (ConfigError when unusable)."""
    try:
        robot = robot_parameters(settings.robot)
    except ValueError as exc:
        raise ConfigError(f"parameter robot: {exc}") from None
    try:
        check_robot_id(settings.robot_id)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    limit = robot.max_torque if settings.torque_limit == 0.0 else settings.torque_limit
    if not (0.0 < limit <= robot.max_torque):
        raise ConfigError(
            f"parameter torque_limit {settings.torque_limit} must be in (0, {robot.max_torque}] "
            f"(max torque of robot {robot.name!r}; 0 means that maximum)"
        )
    try:
        return SafetyConfig(limit, autostart=settings.autostart, auto_recover=settings.auto_recover,
                            watchdog_periods=settings.watchdog_periods,
                            control_period_s=settings.control_period_s,
                            backstop_s=settings.watchdog_backstop_s)
    except ValueError as exc:
        raise ConfigError(f"parameter {exc}") from None


_OK, _WARN, _ERROR, _STALE = (ord(DiagnosticStatus.OK), ord(DiagnosticStatus.WARN), ord(DiagnosticStatus.ERROR),
                              ord(DiagnosticStatus.STALE))
_LEVELS = {Level.OK: _OK, Level.WARN: _WARN, Level.ERROR: _ERROR}


class PolicyNode(Node):
    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        (self.settings,) = declare_node_parameters(self, Settings, runtime=RUNTIME_PARAMETERS)
        config = safety_config(self.settings)
        robot_id = self.settings.robot_id
        loaded = load_configured_policy(self.settings.policy_kind, self.settings.policy_file, self.settings.robot)
        # Before anything can reach the robot: refused here while another controller of it lives.
        self.claim = RobotClaimGuard(self, robot_id, CONTROLLER)
        self.claim.settle()
        for warning in loaded.warnings:
            self.get_logger().warn(warning)
        self.supervisor = SafetySupervisor(config)
        self.controller = PolicyController(
            loaded.policy, self.supervisor, beta=self.settings.beta,
            rng=np.random.default_rng(self.settings.seed),
        )
        self.policy_path = loaded.path
        self._recent_warning = False
        self._last_event = ""
        self._answered = 0
        self.clock = RobotClock()
        self._clock_checks = 0
        self._watchdog_trips = 0  # a total for run summaries (the log lines of it are throttled)
        self._foreign_states = 0  # states of another robot_id: never answered, never seen by the supervisor

        self._command = TorqueCommand()
        self._output = PolicyOutput(policy=self.controller.policy_name)
        self._command_pub = self.create_publisher(TorqueCommand, topics.COMMAND, 10)
        self._output_pub = self.create_publisher(PolicyOutput, topics.POLICY_OUTPUT, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        state_qos = QoSProfile(depth=self.settings.state_queue_depth, history=HistoryPolicy.KEEP_LAST,
                               reliability=ReliabilityPolicy.RELIABLE)
        self.create_subscription(HopperState, topics.STATE, self._on_state, state_qos)
        self.create_subscription(Bool, topics.ESTOP, self._on_estop_topic, 10)
        self.create_subscription(Clock, topics.CLOCK, self._on_clock, 10)
        clock = self.clock
        for name, request in (
            (topics.ARM_SERVICE, lambda: self.supervisor.arm(clock.now())),
            (topics.START_SERVICE, lambda: self.supervisor.start(clock.now(), clock.wall())),
            (topics.DISARM_SERVICE, self.supervisor.disarm),
            (topics.ESTOP_SERVICE, lambda: self.supervisor.trigger_estop("e-stop service")),
            (topics.ESTOP_RESET_SERVICE, self.supervisor.reset_estop),
        ):
            self.create_service(Trigger, robot_service(name, robot_id), self._trigger_handler(request))
        self.create_timer(config.control_period_s, self._on_watchdog_timer)
        watch_runtime_parameters(self, RUNTIME_PARAMETERS, lambda: self.settings, self._apply_settings)
        self._diagnostics_due = time.monotonic()
        self.create_timer(self.settings.diagnostics_period_s, self._on_diagnostics_timer)
        self.get_logger().info(
            f"running {self.controller.policy_name} ({self.policy_path or 'built-in'}) on robot "
            f"{self.settings.robot}: clamp {config.max_torque} N m, beta {self.settings.beta}, "
            f"autostart {config.autostart}, auto_recover {config.auto_recover}, watchdog "
            f"{config.watchdog_periods:g} x {1e3 * config.control_period_s:g} ms of the robot's clock, "
            f"backstop {config.backstop_s:g} s of wall time"
        )

    def _apply_settings(self, settings: Settings) -> None:
        """A ``ros2 param set`` of :data:`RUNTIME_PARAMETERS`: the start-up rules, then the run-time
        one; the next state is answered with it (the parameter callbacks run on the executor's
        thread, between two states)."""
        config = safety_config(settings)
        check_runtime_change(self.supervisor.config, config, self.supervisor.mode)
        self.controller.set_beta(settings.beta)
        self.supervisor.config = config
        self.settings = settings

    # -- control loop ------------------------------------------------------------------------

    def _on_state(self, msg: HopperState) -> None:
        if msg.robot_id != self.settings.robot_id:
            # Another robot's state (a second stack on the domain): its stamps and values say nothing
            # about this robot, so it neither feeds the watchdog nor counts as out of order.
            self._foreign_states += 1
            self.get_logger().warn(f"ignoring states of robot {msg.robot_id!r} (this node controls "
                                   f"{self.settings.robot_id!r})", throttle_duration_sec=5.0)
            return
        stamp = msg.header.stamp
        x = np.array([msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot,
                      1.0 if msg.contact else 0.0])
        # The two messages are built once and refilled: publish() serializes before it returns,
        # and a new message costs a Header, a Time and four numpy fields (a third of the callback).
        command = self._command
        command.header = msg.header
        try:
            step = self.controller.step(x, stamp.sec * 1_000_000_000 + stamp.nanosec, self.clock.now(), self.clock.wall())
        except Exception as exc:  # a bug must cost torque, not the node: zero, fault, keep serving
            self.supervisor.report_fault(f"control step failed: {type(exc).__name__}: {exc}")
            command.hip = command.knee = 0.0
            self._command_pub.publish(command)  # zero torque
            self._handle_events()
            return
        command.hip, command.knee = float(step.command[0]), float(step.command[1])
        self._command_pub.publish(command)

        output = self._output
        output.header = msg.header
        output.k = step.k
        output.gains = step.K.reshape(-1)
        output.x_desired = step.x_desired
        output.u = step.u_mean
        self._output_pub.publish(output)
        self._answered += 1
        self._handle_events()
        if time.monotonic() >= self._diagnostics_due:
            # Right after an answer, the quiet part of the period: from the timer, this report
            # (~0.3 ms) delayed whichever state arrived meanwhile, one in a thousand at 1 kHz.
            self._publish_diagnostics()

    # -- operator ----------------------------------------------------------------------------

    def _trigger_handler(self, request: Any) -> Any:
        def handle(_req: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
            result = request()
            response.success = result.success
            response.message = f"{result.message} (mode {result.mode.value})"
            if not result.success:
                self.get_logger().warn(f"request refused: {result.message}")
            self._handle_events()
            return response

        return handle

    def _on_estop_topic(self, msg: Bool) -> None:
        if msg.data:
            self.supervisor.trigger_estop(f"e-stop topic {topics.ESTOP}")
            self._handle_events()
        elif self.supervisor.mode is Mode.ESTOP:
            self.get_logger().warn(
                f"{topics.ESTOP} False does not release the e-stop; call {topics.ESTOP_RESET_SERVICE}")

    def _on_clock(self, msg: Clock) -> None:
        self.clock.on_graph_time(msg.clock.sec + 1e-9 * msg.clock.nanosec)
        if self.clock.source == WALL:  # the first reading: adopt it now, not at the next periodic look
            self._choose_clock()

    def _choose_clock(self) -> None:
        publishers = self.count_publishers(topics.CLOCK)
        change = self.clock.choose(publishers > 0, ambiguous=publishers > 1)
        if change is not None:
            self.get_logger().info(change)

    def _on_watchdog_timer(self) -> None:
        self._clock_checks += 1
        if self._clock_checks % 10 == 1:  # the graph query costs ~0.1 ms: ten times a second is enough
            self._choose_clock()
        if self.supervisor.check_watchdog(self.clock.now(), self.clock.wall()) is not None:
            self._watchdog_trips += 1
        self._handle_events()

    # -- reporting ---------------------------------------------------------------------------

    def _handle_events(self) -> None:
        events = self.supervisor.drain_events()
        if not events:
            return
        logger = self.get_logger()
        # rclpy fixes the severity (and throttling) of each call site, hence one call per kind.
        for event in events:
            if not event.log:  # counted into a fault episode or a latched fault: its summary tells
                continue
            if event.transition and event.level is Level.ERROR:
                logger.error(event.message)
            elif event.transition and event.level is Level.WARN:
                logger.warn(event.message)
            elif event.transition:
                logger.info(event.message)
            elif event.level is Level.ERROR:  # repeats at 100 Hz: one line a second is enough
                logger.error(event.message, throttle_duration_sec=1.0)
            else:
                logger.warn(event.message, throttle_duration_sec=1.0)
        worst = max(events, key=lambda e: _LEVELS[e.level])
        self._recent_warning = self._recent_warning or worst.level is not Level.OK
        self._last_event = worst.message
        if any(e.transition for e in events):  # other news waits for the periodic report
            self._publish_diagnostics()

    def status(self) -> DiagnosticStatus:
        sup = self.supervisor
        mode = sup.mode
        age = sup.seconds_since_state(self.clock.now())
        stale = age is None or age > sup.config.watchdog_timeout_s
        if mode in (Mode.ESTOP, Mode.FAULT):
            level = _ERROR
        elif stale:
            level = _STALE
        else:  # a warning (rejected state, recovered fault) shows in one report, then it is history
            level = _WARN if self._recent_warning else _OK
        reason = sup.estop_reason if mode is Mode.ESTOP else sup.fault_reason
        message = mode.value + (f": {reason}" if reason else "")
        if stale and mode not in (Mode.ESTOP, Mode.FAULT):
            message += ": no state yet" if age is None else f": no state for {1e3 * age:.0f} ms"
        status = DiagnosticStatus(level=bytes([level]), name=f"hopper_controller: {NODE_NAME}",
                                  message=message, hardware_id=self.settings.robot_id)
        values = {
            "mode": mode.value,
            "policy": self.controller.policy_name,
            "policy_file": str(self.policy_path or "built-in"),
            "robot": self.settings.robot,
            "robot_id": self.settings.robot_id,
            "states_foreign": str(self._foreign_states),
            "torque_limit": f"{sup.config.max_torque:g}",
            "beta": f"{self.settings.beta:g}",
            "states_answered": str(self._answered),
            "states_rejected": str(sup.states_rejected),
            "faults": str(sup.faults),
            "latched_faults": str(sup.latched_faults),
            "fault_episodes": str(sup.fault_episodes),
            "safety_clock": self.clock.source,
            "watchdog_trips": str(self._watchdog_trips),
            "last_event": self._last_event,
            "seconds_since_state": "never" if age is None else f"{age:.3f}",
        }
        status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        return status

    def _on_diagnostics_timer(self) -> None:
        """The periodic report when no state came to carry it (see the end of :meth:`_on_state`)."""
        if time.monotonic() >= self._diagnostics_due:
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        self._diagnostics_due = time.monotonic() + self.settings.diagnostics_period_s
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [self.status()]
        self._diag_pub.publish(array)
        self._recent_warning = False


def raise_priority(priority: int) -> str | None:
    """SCHED_FIFO ``priority`` for every thread of this process (the DDS receive threads too, or a
    message would still wait for a loaded core); returns why it failed, None when applied."""
    if priority <= 0:
        return None
    try:
        for tid in os.listdir("/proc/self/task"):
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"realtime_priority {priority} not applied: {exc}"
    return None


def settle_garbage_collector() -> None:
    """Collect once, then freeze everything start-up made (rclpy, numpy, the policy: ~36 000
    objects) out of the collector's reach. Unfrozen, a full collection of them took 21 ms and the
    middle generation 1.3 ms, inside whichever state callback triggered it: 20 missed states at
    1 kHz. Frozen, the periodic collections see only the callbacks' short-lived objects (~10 us)."""
    gc.collect()
    gc.freeze()


def make_executor(kind: str) -> Any:
    """The EventsExecutor (C++) costs a fraction of the Python SingleThreadedExecutor per callback:
    that executor rebuilds its wait set of every service, timer and subscription on each wake-up."""
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    return rclpy.executors.SingleThreadedExecutor()


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv if argv is None else argv)
    stop: list[int] = []
    # Our own SIGINT/SIGTERM handlers: the loop below checks them between spins (rclpy's handler
    # shuts the context down under a spinning EventsExecutor, which then never returns).
    init_or_exit(args, [NODE_NAME], signal_handler_options=SignalHandlerOptions.NO)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    node = None
    try:
        try:
            node = PolicyNode()
        except (PolicySourceError, ConfigError, ClaimRefused) as exc:
            print(f"{NODE_NAME}: cannot start: {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG_ERROR
        executor = make_executor(node.settings.executor)
        executor.add_node(node)
        problem = raise_priority(node.settings.realtime_priority)
        if problem:
            node.get_logger().warn(problem)
        settle_garbage_collector()
        refusal = node.claim.spin(executor, stop)
        if refusal is not None:  # an older controller of this robot appeared (two graphs joined)
            say_stopping(NODE_NAME, refusal)
            return EXIT_CONFIG_ERROR
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
