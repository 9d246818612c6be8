"""Pairs the policy's torque commands with the states they answer (pure Python, no rclpy).

A command carries the stamp of the state it answers (``topics.COMMAND``). The driver publishes
states from its 100 Hz loop thread and receives commands on the ROS executor thread; this class is
the meeting point of the two:

- :meth:`CommandMatcher.receive` refuses a command answering a state older than the watchdog
  window (``stale``: zero torque stays in force) or stamped after the newest published state
  (``ahead``: it answers no state the driver sent, a clock mix-up, as sim_node refuses it), and
  applies every other one under its lock;
- :meth:`CommandMatcher.wait_for_answer` lets the stepped emulation hold the emulated robot's
  clock until the command answering the last published state is applied, at most ``timeout_s`` of
  wall time, and not at all after a wait in vain until the controller sends a command again.

Why the hold (measured per period on a loaded 2-core host): the emulated board ran on while the
answer was still on its way into the core. Behind schedule, the loop thread ran its periods back to
back (about 9 ms of wall time each for 10 ms of emulated time), the executor thread of the same
process (one GIL) handed commands to the core 5-18 ms after their state while an outside subscriber
saw them after 1.4 ms (median), so they landed one to three emulated periods late and the core's
watchdog zeroed the torque for 25-45 % of them. A real robot's time cannot be held, so the real
driver never waits. A controller that stops answering (hung, or a publisher that never answers
states) costs one wait, then emulated time runs at full rate and the core's watchdog gives zero
torque as on the robot.

:func:`count_applied` counts, from a node's topics alone, which commands took effect.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

# How long the stepped emulation holds its clock for an answer. Measured on a 2-core host at load
# 7-11: answers up to 33 ms late, three in a row beyond 30 ms (which the watchdog turned into zero
# torque); policy_node's own p99 is 1.5 ms. Costs a dead controller this once (see above).
ANSWER_WAIT_S = 0.25


class CommandMatcher:
    """Thread-safe: :meth:`state_published` and :meth:`wait_for_answer` from the loop thread,
    :meth:`receive` from the executor."""

    def __init__(self, stale_after_ns: int, clock: Callable[[], float] = time.monotonic) -> None:
        if stale_after_ns <= 0:
            raise ValueError(f"stale_after_ns must be > 0, not {stale_after_ns!r}")
        self.stale_after_ns = stale_after_ns
        self._clock = clock
        self._ready = threading.Condition()
        self._state_ns = -1  # stamp of the last published state
        self._published_at = 0.0
        self._answered = True  # nothing to wait for before the first state
        self._controller_answering = True  # False from a wait in vain until a command comes
        self.commands_received = 0
        self.stale_commands = 0  # refused: answering a state older than the watchdog window
        self.ahead_commands = 0  # refused: stamped after the newest published state
        self.last_refusal = ""  # why the latest refused command was refused
        self.answer_timeouts = 0  # waits that ended without the answer
        self.max_answer_wait_s = 0.0  # longest wall time from a state to its applied answer

    def state_published(self, stamp_ns: int) -> None:
        with self._ready:
            self._state_ns = stamp_ns
            self._published_at = self._clock()
            self._answered = False

    def receive(self, stamp_ns: int, apply: Callable[[], None]) -> bool:
        """Apply the command answering state ``stamp_ns`` unless it is stale or ahead; False if refused."""
        with self._ready:
            self.commands_received += 1
            if stamp_ns > self._state_ns:
                self.ahead_commands += 1
                self.last_refusal = (f"ahead: command stamp {stamp_ns} ns > newest state stamp {self._state_ns} ns "
                                     f"(it answers no state this driver published)")
                return False
            # Even a stale answer shows the controller is back: wait for it again, or (free-running)
            # its backlog stays more than the window behind and is refused answer after answer.
            self._controller_answering = True
            if self._state_ns - stamp_ns > self.stale_after_ns:
                self.stale_commands += 1
                self.last_refusal = (f"stale: command stamp {stamp_ns} ns answers a state "
                                     f"{(self._state_ns - stamp_ns) / 1e6:.1f} ms older than the newest")
                return False
            apply()  # before waking the loop: the emulated board must not run ahead of it
            if stamp_ns >= self._state_ns and not self._answered:
                self._answered = True
                self.max_answer_wait_s = max(self.max_answer_wait_s, self._clock() - self._published_at)
                self._ready.notify_all()
            return True

    def wait_for_answer(self, timeout_s: float) -> bool:
        """Block until the last published state's answer is applied (True) or ``timeout_s`` passed;
        return False at once while the controller has not answered since the last wait in vain."""
        with self._ready:
            if not self._controller_answering:
                return self._answered
            answered = self._ready.wait_for(lambda: self._answered, timeout=timeout_s)
            if not answered:
                self.answer_timeouts += 1
                self._answered = True
                self._controller_answering = False
            return answered

    def release(self) -> None:
        """Wake a waiting loop (shutdown)."""
        with self._ready:
            self._answered = True
            self._ready.notify_all()


@dataclass(frozen=True)
class AppliedCount:
    """How many commands a robot node applied, seen from outside (its topics only).

    The rule shared by driver_node and sim_node: the ``/joint_states`` effort of state k+1 is the
    torque applied over the period that began at state k, so the command stamped t_k was applied iff
    that effort equals it (after the torque limit's clamp).
    """

    sent: int  # commands answering a state that has a successor in the record
    applied: int  # ... whose torque the next state reports
    zeroed: int  # a non-zero command whose next state reports zero torque
    longest_zero_run: int  # consecutive periods of such zeroed commands

    @property
    def fraction(self) -> float:
        return self.applied / self.sent if self.sent else float("nan")

    def __str__(self) -> str:
        return (f"{self.applied}/{self.sent} commands applied ({100 * self.fraction:.2f} %), "
                f"{self.zeroed} applied as zero (longest run {self.longest_zero_run})")


def count_applied(commands: Mapping[int, tuple[float, float]], efforts: Mapping[int, tuple[float, float]],
                  torque_limit: float, tolerance: float = 1e-3) -> AppliedCount:
    """Pair commands {state stamp: (hip, knee)} with efforts {state stamp: (hip, knee)} (see above)."""
    stamps = np.array(sorted(efforts), dtype=np.int64)
    answered = np.array(sorted(s for s in commands if s in efforts), dtype=np.int64)
    position = np.searchsorted(stamps, answered, side="right")
    answered = answered[position < len(stamps)]
    if len(answered) == 0:
        return AppliedCount(0, 0, 0, 0)
    following = stamps[np.searchsorted(stamps, answered, side="right")]
    wanted = np.clip(np.array([commands[s] for s in answered], dtype=float), -torque_limit, torque_limit)
    got = np.array([efforts[s] for s in following], dtype=float)
    applied = np.all(np.abs(got - wanted) <= tolerance, axis=1)
    zeroed = ~applied & np.all(got == 0.0, axis=1) & np.any(wanted != 0.0, axis=1)
    longest, run = 0, 0
    for z in zeroed:
        run = run + 1 if z else 0
        longest = max(longest, run)
    return AppliedCount(len(answered), int(applied.sum()), int(zeroed.sum()), longest)
