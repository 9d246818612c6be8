"""When the CLI stops waiting for discovery (hopper_ros2cli.settle, no ROS needed)."""

from __future__ import annotations

import pytest

from hopper_ros2cli.settle import Settle


def run(settle: Settle, timeline: list[tuple[float, str, bool]], until: float, step: float = 0.02) -> float:
    """Feed the graph as ``timeline`` (time, snapshot, foreign) describes it; the time it stopped."""
    t, current, foreign = 0.0, "", False
    events = list(timeline)
    while t < until:
        while events and events[0][0] <= t:
            _, current, foreign = events.pop(0)
        settle.observe(current, foreign, t)
        if settle.settled(t) or settle.timed_out(t):
            return t
        t = round(t + step, 6)
    return t


def test_waits_for_the_graph_to_stop_changing_after_peers_appear():
    # Peers answer one after another, the second only after 0.9 s (a loaded core).
    timeline = [(0.0, "self", False), (0.3, "self+sim", True), (0.5, "self+sim+topics", True),
                (0.9, "self+sim+policy", True), (1.2, "self+sim+policy+services", True)]
    stopped = run(Settle(0.0, cap_s=10.0, settle_s=0.5), timeline, 20.0)
    assert stopped == pytest.approx(1.7)


def test_an_empty_graph_is_believed_only_after_the_empty_wait():
    # Our own node alone is stable from the start; a peer that answers at 1.5 s must still be seen.
    timeline = [(0.0, "self", False), (1.5, "self+sim", True)]
    assert run(Settle(0.0, settle_s=0.5, empty_wait_s=2.0), timeline, 20.0) == pytest.approx(2.0)
    assert run(Settle(0.0, settle_s=0.5, empty_wait_s=2.0), [(0.0, "self", False)], 20.0) == pytest.approx(2.0)


def test_a_graph_that_keeps_changing_stops_at_the_cap():
    timeline = [(i * 0.1, f"graph {i}", True) for i in range(200)]
    settle = Settle(0.0, cap_s=3.0, settle_s=0.5)
    assert run(settle, timeline, 20.0) == pytest.approx(3.0)
    assert settle.timed_out(3.0) and not settle.settled(3.0)


def test_bad_waits_are_refused():
    with pytest.raises(ValueError, match="cap 0"):
        Settle(0.0, cap_s=0.0)
