"""When the CLI stops waiting for discovery (hopper_ros2cli.settle, no ROS needed)."""

from __future__ import annotations

import pytest

from hopper_ros2cli.settle import Settle

Timeline = list[tuple[float, str, "str | None"]]


def run(settle: Settle, timeline: Timeline, until: float, step: float = 0.02) -> float:
    """Feed the graph as ``timeline`` (time, snapshot, gaps) describes it; the time it stopped."""
    t, current, gaps = 0.0, "", None
    events = list(timeline)
    while t < until:
        while events and events[0][0] <= t:
            _, current, gaps = events.pop(0)
        settle.observe(current, t, gaps)
        if settle.settled(t) or settle.timed_out(t):
            return t
        t = round(t + step, 6)
    return t


def test_waits_for_the_graph_to_stop_changing_after_peers_appear():
    # Peers answer one after another, the second only after 0.9 s (a loaded core).
    timeline: Timeline = [(0.0, "self", None), (0.3, "self+sim", None), (0.5, "self+sim+topics", None),
                          (0.9, "self+sim+policy", None), (1.2, "self+sim+policy+services", None)]
    stopped = run(Settle(0.0, cap_s=10.0, settle_s=0.5, announcement_s=1.0), timeline, 20.0)
    assert stopped == pytest.approx(1.7)


def test_no_listing_before_one_announcement_period():
    # A starved peer missed our first announcements and answers at its next periodic one (2.5 s):
    # the quiet graph before it must not be taken for the whole one.
    timeline: Timeline = [(0.0, "self", None), (0.2, "self+policy", None), (2.5, "self+policy+sim", None)]
    assert run(Settle(0.0, settle_s=0.5, announcement_s=3.0), timeline, 20.0) == pytest.approx(3.0)
    assert run(Settle(0.0, settle_s=0.5, announcement_s=3.0), [(0.0, "self", None)], 20.0) == pytest.approx(3.0)


def test_a_graph_with_visible_gaps_waits_longer_for_them_to_close():
    # A node is listed without its services: they arrive 2 s later, after a quiet stretch that
    # would have ended the wait for a graph without gaps.
    timeline: Timeline = [(0.0, "self+sim", "/hopper_sim offers no services yet"), (2.0, "self+sim+services", None)]
    assert run(Settle(0.0, settle_s=0.5, announcement_s=0.0, gap_extra_s=3.0), timeline, 20.0) == pytest.approx(2.5)
    # A node that really offers none costs the extra wait once, not the cap.
    stuck: Timeline = [(0.0, "self+bare", "/bare offers no services yet")]
    settle = Settle(0.0, settle_s=0.5, announcement_s=0.0, gap_extra_s=3.0)
    assert run(settle, stuck, 20.0) == pytest.approx(3.5)
    assert settle.gaps == "/bare offers no services yet"


def test_a_graph_that_keeps_changing_stops_at_the_cap():
    timeline: Timeline = [(i * 0.1, f"graph {i}", None) for i in range(200)]
    settle = Settle(0.0, cap_s=3.0, settle_s=0.5)
    assert run(settle, timeline, 20.0) == pytest.approx(3.0)
    assert settle.timed_out(3.0) and not settle.settled(3.0)


def test_bad_waits_are_refused():
    with pytest.raises(ValueError, match="cap 0"):
        Settle(0.0, cap_s=0.0)
    with pytest.raises(ValueError, match="gap extra -1"):
        Settle(0.0, gap_extra_s=-1.0)
