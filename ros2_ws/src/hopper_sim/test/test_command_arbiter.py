"""The node's pure pieces: command selection, warning throttle, absolute deadlines."""

import math
import time

import pytest

from hopper_sim.command_arbiter import Command, CommandArbiter, DeadlineTicker, WarningThrottle


def test_only_the_answer_to_the_current_state_drives_the_robot():
    a = CommandArbiter(1.3)
    assert a.decide(100).reason == "missing"
    a.receive(Command(100, 0.5, -0.4))
    assert a.has_answer(100)
    d = a.decide(100)
    assert (d.hip, d.knee, d.accepted, d.reason) == (0.5, -0.4, True, "ok")
    stale = a.decide(110)
    assert (stale.hip, stale.knee, stale.reason) == (0.0, 0.0, "stale") and "100" in stale.detail
    assert a.decide(110, timed_out=True).reason == "timeout"
    assert a.decide(90).reason == "ahead"
    a.receive(Command(110, math.nan, 0.0))
    assert (a.decide(110).reason, a.decide(110).hip) == ("non-finite", 0.0)
    a.receive(Command(110, 0.2, -math.inf))
    assert a.decide(110).reason == "non-finite"
    a.receive(Command(120, 5.0, -2.0))
    d = a.decide(120)
    assert (d.hip, d.knee, d.reason, d.accepted) == (1.3, -1.3, "clamped", True)
    with pytest.raises(ValueError):
        CommandArbiter(0.0)


def test_throttle_allows_one_warning_per_reason_and_period():
    now = [0.0]
    t = WarningThrottle(1.0, clock=lambda: now[0])
    assert t.should_warn("stale") and t.should_warn("non-finite")
    assert not t.should_warn("stale")
    now[0] = 1.0
    assert t.should_warn("stale")
    assert t.suppressed == {"stale": 1}


@pytest.mark.realtime  # wall-clock bounds: make test runs it alone, never beside other suites
def test_deadlines_do_not_drift():
    ticker = DeadlineTicker(0.005)
    start = time.monotonic_ns()
    lates = [ticker.wait() for _ in range(40)]
    elapsed = (time.monotonic_ns() - start) * 1e-9
    assert elapsed == pytest.approx(0.2, abs=0.01)
    assert sorted(lates)[20] < 1_000_000  # median lateness under 1 ms even on a busy machine
