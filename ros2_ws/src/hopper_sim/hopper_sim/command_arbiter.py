"""Pure pieces of the 100 Hz node: which torque a step gets, throttled warnings, absolute deadlines.

A command answers one published state: its stamp is that state's stamp (``topics.COMMAND``). The
step that leaves state k uses the command stamped t_k; anything else gives zero torque and a reason:
``non-finite``, ``stale`` (answers an older state), ``ahead`` (stamped after the current state:
a clock mix-up), ``missing`` (nothing arrived) or ``timeout`` (lockstep waited in vain).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable


@dataclass(frozen=True)
class Command:
    stamp_ns: int
    hip: float
    knee: float


@dataclass(frozen=True)
class Decision:
    hip: float
    knee: float
    accepted: bool
    reason: str  # "ok", "clamped", "non-finite", "stale", "ahead", "missing", "timeout"
    detail: str = ""


class CommandArbiter:
    """Turns the latest received command into the torque for the step from the current state."""

    def __init__(self, max_torque: float) -> None:
        if not max_torque > 0.0:
            raise ValueError(f"max_torque must be > 0, got {max_torque!r}")
        self.max_torque = max_torque
        self.latest: Command | None = None

    def receive(self, command: Command) -> None:
        self.latest = command

    def has_answer(self, state_stamp_ns: int) -> bool:
        return self.latest is not None and self.latest.stamp_ns == state_stamp_ns

    def decide(self, state_stamp_ns: int, timed_out: bool = False) -> Decision:
        c = self.latest
        if c is None:
            return Decision(0.0, 0.0, False, "timeout" if timed_out else "missing", "no command received yet")
        if not (math.isfinite(c.hip) and math.isfinite(c.knee)):
            return Decision(0.0, 0.0, False, "non-finite", f"hip={c.hip}, knee={c.knee}")
        if c.stamp_ns < state_stamp_ns:
            reason = "timeout" if timed_out else "stale"
            return Decision(0.0, 0.0, False, reason, f"command stamp {c.stamp_ns} ns < state stamp {state_stamp_ns} ns")
        if c.stamp_ns > state_stamp_ns:
            return Decision(0.0, 0.0, False, "ahead", f"command stamp {c.stamp_ns} ns > state stamp {state_stamp_ns} ns")
        limit = self.max_torque
        hip, knee = min(max(c.hip, -limit), limit), min(max(c.knee, -limit), limit)
        if (hip, knee) != (c.hip, c.knee):
            return Decision(hip, knee, True, "clamped", f"({c.hip:.4g}, {c.knee:.4g}) clamped to +-{limit} N m")
        return Decision(hip, knee, True, "ok")


class WarningThrottle:
    """At most one warning per reason per ``period_s``; counts what it swallowed."""

    def __init__(self, period_s: float = 1.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period_s = period_s
        self._clock = clock
        self._last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def should_warn(self, reason: str) -> bool:
        now = self._clock()
        last = self._last.get(reason)
        if last is None or now - last >= self.period_s:
            self._last[reason] = now
            return True
        self.suppressed[reason] = self.suppressed.get(reason, 0) + 1
        return False


class DeadlineTicker:
    """Waits for absolute deadlines start + k * period (no drift), sleeping then spinning the rest.

    ``time.sleep`` alone wakes 50-100 us late plus scheduler noise; the last ``spin_s`` are a busy
    wait so the tick lands within a few microseconds when the core is free.
    """

    def __init__(self, period_s: float, spin_s: float = 3e-4, clock_ns: Callable[[], int] = time.monotonic_ns) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.period_ns = int(round(period_s * 1e9))
        self.spin_ns = int(spin_s * 1e9)
        self._clock = clock_ns
        self._next = clock_ns() + self.period_ns
        self.overruns = 0

    def wait(self) -> int:
        """Block until the next deadline; returns how late it woke [ns]."""
        deadline = self._next
        remaining = deadline - self._clock()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) * 1e-9)
        while self._clock() < deadline:
            pass
        late = self._clock() - deadline
        self._next += self.period_ns
        if late > self.period_ns:  # fell a whole period behind: restart the grid instead of bursting
            self.overruns += 1
            self._next = self._clock() + self.period_ns
        return late
