"""The safety supervisor of policy_node: arming, e-stop, watchdog, state validation, torque clamp.

Pure Python (no rclpy): the node feeds it states, service calls and two times, and sends whatever
:meth:`SafetySupervisor.command` returns. ``now_s`` is the clock of the robot being guarded
(:class:`~hopper_controller.robot_clock.RobotClock`: the graph's ``/clock`` for a simulated or
emulated robot, whose time may run slower than the wall's; the wall clock on the real robot);
``wall_s`` is the monotonic wall clock, for the backstop. The rules, each unit-tested:

- Modes ``idle -> armed -> running``; ``fault`` and ``estop`` beside them. The torque is zero in
  every mode but ``running``.
- ``autostart`` (the simulator's default) goes ``idle -> running`` on the first valid state, once:
  after an operator's disarm or e-stop the controller stays where the operator put it.
- A state that is non-finite, outside the envelope of ``hopper_common.state.state_violations``,
  or whose stamp is not after its predecessor's (duplicate, out of order) is answered with zero
  torque and a reason. The stream continues from that stamp, so a restarted clock costs one state.
- Watchdog: no state for more than ``watchdog_periods`` control periods of the robot's clock is a
  fault; so is no state for ``backstop_s`` of wall time (the robot's clock itself stopped: a paused
  or hung simulator, a dead clock publisher). Starting needs a valid state that fresh on both.
- A fault (invalid state, stale stream, failed policy) while running gives zero torque. With
  ``auto_recover`` the next valid state resumes running; without it (the real robot) the fault
  latches until the operator arms (acknowledges) and starts again, or disarms.
- Reporting (the :class:`Event` stream the node logs): a latched fault is reported once, with its
  cause; the faults it absorbs afterwards are counted and named when the operator acknowledges it.
  Recoverable faults come in episodes: the first fault is reported, the fault/recover toggles after
  it are silent, and the episode's end (``episode_quiet_s`` of the robot's clock without a fault,
  or an operator's request) is one line with the count.
- The e-stop latches from any mode until an explicit reset, which leads to ``idle``, never
  straight back to torque.
- Every command is clamped to ``+-max_torque`` (the robot's limit) and a non-finite one is zeroed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hopper_common.state import ACTION_DIM, CONTROL_PERIOD_S, state_violations

FloatArray = NDArray[np.float64]


class Mode(str, Enum):
    IDLE = "idle"
    ARMED = "armed"
    RUNNING = "running"
    FAULT = "fault"
    ESTOP = "estop"


class Level(str, Enum):
    """Severity of an event, as diagnostic_msgs names them."""

    OK = "ok"
    WARN = "warn"
    ERROR = "error"


@dataclass(frozen=True)
class SafetyConfig:
    """Parameters of the supervisor. ``max_torque`` is the clamp for every command [N m]."""

    max_torque: float
    autostart: bool = True
    auto_recover: bool = True
    watchdog_periods: float = 3.0
    control_period_s: float = CONTROL_PERIOD_S
    backstop_s: float = 1.0  # wall time without a state that faults even when the robot's clock stopped
    episode_quiet_s: float = 1.0  # robot time without a fault that ends a fault episode

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_torque) and self.max_torque > 0):
            raise ValueError(f"max_torque must be a positive finite torque, got {self.max_torque}")
        if not (math.isfinite(self.watchdog_periods) and self.watchdog_periods > 0):
            raise ValueError(f"watchdog_periods must be positive, got {self.watchdog_periods}")
        if not (math.isfinite(self.control_period_s) and self.control_period_s > 0):
            raise ValueError(f"control_period_s must be positive, got {self.control_period_s}")
        if not (math.isfinite(self.backstop_s) and self.backstop_s > 0):
            raise ValueError(f"backstop_s must be positive, got {self.backstop_s}")
        if not (math.isfinite(self.episode_quiet_s) and self.episode_quiet_s > 0):
            raise ValueError(f"episode_quiet_s must be positive, got {self.episode_quiet_s}")

    @property
    def watchdog_timeout_s(self) -> float:
        return self.watchdog_periods * self.control_period_s

    @property
    def backstop_timeout_s(self) -> float:
        """The wall-clock backstop, never shorter than the watchdog it backs."""
        return max(self.backstop_s, self.watchdog_timeout_s)


@dataclass(frozen=True)
class Transition:
    """Outcome of an operator request (what a std_srvs/Trigger answers)."""

    success: bool
    message: str
    mode: Mode


@dataclass(frozen=True)
class Verdict:
    """The supervisor's decision about one state."""

    valid: bool  # the state may be given to the policy
    apply: bool  # the policy's torque may reach the motors
    mode: Mode  # the mode after this state
    reasons: tuple[str, ...]  # why the state is invalid (empty when valid)


@dataclass(frozen=True)
class Event:
    """Something the operator should hear about (logged and put on /diagnostics by the node)."""

    level: Level
    message: str
    transition: bool = False  # a mode change (logged unless ``log`` is False; repeats of the others are throttled)
    log: bool = True  # False: counted into a fault episode or a latched fault, not a line of its own


def _format_stamp(stamp_ns: int) -> str:
    return f"{stamp_ns / 1e9:.6f} s"


@dataclass
class _Episode:
    """Recoverable faults close together in the robot's time: one report at the start, one at the end."""

    start_s: float
    first_reason: str
    last_reason: str
    last_fault_s: float
    faults: int = 1

    def add(self, reason: str, now_s: float) -> None:
        self.faults += 1
        self.last_reason = reason
        self.last_fault_s = now_s

    def summary(self, now_s: float, how: str) -> str:
        last = "" if self.faults == 1 else f"; last: {self.last_reason}"
        return (f"fault episode {how}: {self.faults} fault(s) in {max(now_s - self.start_s, 0.0):.2f} s "
                f"(first: {self.first_reason}{last})")


class SafetySupervisor:
    """Decides, state by state, whether torque may be applied, and clamps it."""

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self._mode = Mode.IDLE
        self._autostart_pending = config.autostart
        self._last_stamp_ns: int | None = None
        # Receive times of the last state and the last valid one, on the robot's clock and the wall's.
        self._last_state_time_s: float | None = None
        self._last_state_wall_s = 0.0
        self._last_valid_time_s: float | None = None
        self._last_valid_wall_s = 0.0
        self._now_s = 0.0  # the robot's time at the latest call that told it
        self._watchdog_fired = False
        self._episode: _Episode | None = None
        self._latched_repeats = 0  # faults absorbed by a latched fault since it latched
        self.fault_reason: str | None = None
        self.estop_reason: str | None = None
        self.states_seen = 0
        self.states_rejected = 0
        self.faults = 0
        self.latched_faults = 0
        self.fault_episodes = 0
        self._events: list[Event] = []

    # -- status ------------------------------------------------------------------------------

    @property
    def mode(self) -> Mode:
        return self._mode

    def drain_events(self) -> list[Event]:
        """Events since the last call, oldest first."""
        events, self._events = self._events, []
        return events

    def seconds_since_state(self, now_s: float) -> float | None:
        """Age of the last state on the robot's clock."""
        return None if self._last_state_time_s is None else now_s - self._last_state_time_s

    def _emit(self, level: Level, message: str, transition: bool = False, log: bool = True) -> None:
        self._events.append(Event(level, message, transition, log))

    def _set_mode(self, mode: Mode, why: str, level: Level = Level.OK, log: bool = True) -> None:
        if mode is not self._mode:
            self._emit(level, f"{self._mode.value} -> {mode.value}: {why}", transition=True, log=log)
            self._mode = mode

    def _fresh_valid_state(self, now_s: float, wall_s: float) -> bool:
        return (
            self._last_valid_time_s is not None
            and now_s - self._last_valid_time_s <= self.config.watchdog_timeout_s
            and wall_s - self._last_valid_wall_s <= self.config.backstop_timeout_s
        )

    def _close_episode(self, how: str) -> None:
        if self._episode is not None:
            self._emit(Level.WARN, self._episode.summary(self._now_s, how))
            self._episode = None

    def _end_quiet_episode(self, now_s: float) -> None:
        episode = self._episode
        if (episode is not None and self._mode is Mode.RUNNING
                and now_s - episode.last_fault_s > self.config.episode_quiet_s):
            self._close_episode(f"over ({1e3 * self.config.episode_quiet_s:.0f} ms without a fault)")

    # -- operator requests -------------------------------------------------------------------

    def arm(self, now_s: float) -> Transition:
        """``idle -> armed``; from ``fault`` it acknowledges the fault."""
        if self._mode is Mode.ESTOP:
            return Transition(False, f"e-stop latched ({self.estop_reason}); reset it first", self._mode)
        if self._mode in (Mode.ARMED, Mode.RUNNING):
            return Transition(True, f"already {self._mode.value}", self._mode)
        self._autostart_pending = False
        self._now_s = now_s
        self._close_episode("ended by arming")
        if self._mode is Mode.FAULT:
            more = f"; {self._latched_repeats} more fault(s) while latched" if self._latched_repeats else ""
            self._set_mode(Mode.ARMED, f"fault acknowledged ({self.fault_reason}{more})")
            self.fault_reason = None
            self._latched_repeats = 0
        else:
            self._set_mode(Mode.ARMED, "armed by operator")
        return Transition(True, "armed", self._mode)

    def start(self, now_s: float, wall_s: float | None = None) -> Transition:
        """``armed -> running``, only with a valid state younger than the watchdog timeout (robot's
        clock) and the backstop (wall clock)."""
        if self._mode is Mode.RUNNING:
            return Transition(True, "already running", self._mode)
        if self._mode is not Mode.ARMED:
            hint = "reset the e-stop, arm, then start" if self._mode is Mode.ESTOP else "arm first"
            return Transition(False, f"cannot start from {self._mode.value}: {hint}", self._mode)
        wall_s = now_s if wall_s is None else wall_s
        if not self._fresh_valid_state(now_s, wall_s):
            if self._last_valid_time_s is None:
                age = "no valid state received yet"
            else:
                age = (f"last valid state {1e3 * (now_s - self._last_valid_time_s):.0f} ms ago on the robot's clock, "
                       f"{1e3 * (wall_s - self._last_valid_wall_s):.0f} ms on the wall's")
            return Transition(
                False,
                f"cannot start: {age} (needs one within {1e3 * self.config.watchdog_timeout_s:.0f} ms "
                f"and {1e3 * self.config.backstop_timeout_s:.0f} ms)",
                self._mode,
            )
        self._set_mode(Mode.RUNNING, "started by operator")
        return Transition(True, "running", self._mode)

    def disarm(self) -> Transition:
        """Any mode but ``estop`` -> ``idle`` (zero torque)."""
        if self._mode is Mode.ESTOP:
            return Transition(False, f"e-stop latched ({self.estop_reason}); reset it, it stays idle", self._mode)
        self._autostart_pending = False
        self._close_episode("ended by disarming")
        self.fault_reason = None
        self._latched_repeats = 0
        self._set_mode(Mode.IDLE, "disarmed by operator")
        return Transition(True, "idle", self._mode)

    def trigger_estop(self, reason: str = "e-stop") -> Transition:
        """Latch the e-stop from any mode."""
        self._autostart_pending = False
        if self._mode is not Mode.ESTOP:
            self._close_episode("ended by the e-stop")
            self.estop_reason = reason
            self._set_mode(Mode.ESTOP, reason, Level.ERROR)
        return Transition(True, f"e-stop latched ({self.estop_reason})", self._mode)

    def reset_estop(self) -> Transition:
        """Release the e-stop latch: ``estop -> idle``."""
        if self._mode is not Mode.ESTOP:
            return Transition(False, f"not e-stopped (mode {self._mode.value})", self._mode)
        self.estop_reason = None
        self.fault_reason = None
        self._latched_repeats = 0
        self._set_mode(Mode.IDLE, "e-stop reset by operator; arm and start to apply torque again")
        return Transition(True, "e-stop released; idle", self._mode)

    # -- faults ------------------------------------------------------------------------------

    def report_fault(self, reason: str) -> None:
        """A fault found outside the supervisor (e.g. the policy failed): zero torque, and
        leave ``running``."""
        self.faults += 1
        if self._mode is Mode.RUNNING:
            self.fault_reason = reason
            if not self.config.auto_recover:
                self.latched_faults += 1
                self._latched_repeats = 0
                self._set_mode(Mode.FAULT, f"{reason} (latched: arm, then start, to acknowledge)", Level.ERROR)
            elif self._episode is None:
                self.fault_episodes += 1
                self._episode = _Episode(self._now_s, reason, reason, self._now_s)
                self._set_mode(Mode.FAULT, reason, Level.ERROR)
            else:
                self._episode.add(reason, self._now_s)
                self._set_mode(Mode.FAULT, reason, Level.ERROR, log=False)
        elif self._mode is Mode.FAULT:
            if self._episode is not None:
                self.fault_reason = reason  # /diagnostics shows the current one; a latched fault keeps its cause
                self._episode.add(reason, self._now_s)
            else:
                self._latched_repeats += 1
            self._emit(Level.ERROR, f"still in fault: {reason}", log=False)
        else:
            self._emit(Level.WARN, f"{reason} (mode {self._mode.value}, torque already zero)")

    def check_watchdog(self, now_s: float, wall_s: float | None = None) -> str | None:
        """Call periodically. Returns the reason once when the state stream went stale: no state for
        the watchdog timeout of the robot's clock (``now_s``) or for the backstop of the wall's."""
        wall_s = now_s if wall_s is None else wall_s
        self._now_s = now_s
        self._end_quiet_episode(now_s)
        age = self.seconds_since_state(now_s)
        if age is None or self._watchdog_fired:
            return None
        wall_age = wall_s - self._last_state_wall_s
        if age > self.config.watchdog_timeout_s:
            periods = age / self.config.control_period_s
            reason = (
                f"watchdog: no state for {1e3 * age:.0f} ms ({periods:.1f} control periods, "
                f"limit {self.config.watchdog_periods:g})"
            )
        elif wall_age > self.config.backstop_timeout_s:
            reason = (
                f"watchdog backstop: no state for {1e3 * wall_age:.0f} ms of wall time (limit "
                f"{1e3 * self.config.backstop_timeout_s:.0f} ms) while the robot's clock moved {1e3 * age:.0f} ms: "
                f"the robot's clock stopped"
            )
        else:
            return None
        self._watchdog_fired = True
        self.report_fault(reason)
        return reason

    # -- states ------------------------------------------------------------------------------

    def accept_state(self, state: Any, stamp_ns: int, now_s: float, wall_s: float | None = None) -> Verdict:
        """Validate one state (received at ``now_s`` of the robot's clock, ``wall_s`` of the wall's;
        one clock when ``wall_s`` is None) and update the mode."""
        wall_s = now_s if wall_s is None else wall_s
        self.states_seen += 1
        self._now_s = now_s
        self._last_state_time_s = now_s
        self._last_state_wall_s = wall_s
        self._watchdog_fired = False
        reasons = list(state_violations(state))
        previous = self._last_stamp_ns
        if previous is not None and stamp_ns <= previous:
            kind = "duplicate" if stamp_ns == previous else "out of order"
            reasons.append(
                f"stamp {_format_stamp(stamp_ns)} is not after the previous state's "
                f"{_format_stamp(previous)} ({kind})"
            )
        self._last_stamp_ns = int(stamp_ns)

        if reasons:
            self.states_rejected += 1
            why = "invalid state: " + "; ".join(reasons)
            if self._mode in (Mode.RUNNING, Mode.FAULT):
                self.report_fault(why)
            else:
                self._emit(Level.WARN, why)
            return Verdict(False, False, self._mode, tuple(reasons))

        self._last_valid_time_s = now_s
        self._last_valid_wall_s = wall_s
        if self._mode is Mode.IDLE and self._autostart_pending:
            self._autostart_pending = False
            self._set_mode(Mode.RUNNING, "autostart on the first valid state")
        elif self._mode is Mode.FAULT and self.config.auto_recover:
            # Inside an episode the toggle is counted, not logged: its summary says how often.
            self._set_mode(Mode.RUNNING, f"recovered from fault ({self.fault_reason})", Level.WARN,
                           log=self._episode is None)
            self.fault_reason = None
        else:
            self._end_quiet_episode(now_s)
        return Verdict(True, self._mode is Mode.RUNNING, self._mode, ())

    def command(self, torque: Any, verdict: Verdict) -> FloatArray:
        """The torque to send for a state: zero unless ``verdict.apply``, always within the limit."""
        if not verdict.apply or self._mode is not Mode.RUNNING:
            return np.zeros(ACTION_DIM)
        u = np.asarray(torque, dtype=np.float64)
        if u.shape != (ACTION_DIM,) or not math.isfinite(float(u[0]) + float(u[1])):
            self.report_fault(f"policy produced an unusable torque {u.tolist()!r}")
            return np.zeros(ACTION_DIM)
        limit = self.config.max_torque  # Python floats: np.clip costs 10x on two numbers
        return np.array([min(max(float(u[0]), -limit), limit), min(max(float(u[1]), -limit), limit)])
