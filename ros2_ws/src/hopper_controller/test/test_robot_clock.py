"""RobotClock: policy_node's safety rules count the guarded robot's time, chosen from the graph."""

from __future__ import annotations

import numpy as np

from hopper_common.robot import REAL
from hopper_common.state import CONTROL_PERIOD_S, X0_1
from hopper_controller.robot_clock import GRAPH, WALL, RobotClock
from hopper_controller.safety import Mode, SafetyConfig, SafetySupervisor

PERIOD_NS = int(CONTROL_PERIOD_S * 1e9)


class Wall:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_without_a_clock_publisher_it_is_the_wall_clock() -> None:
    wall = Wall()
    clock = RobotClock(wall)
    clock.on_graph_time(5.0)
    assert clock.choose(graph_clock_published=False) is None and clock.source == WALL
    start = clock.now()
    wall.t += 0.25
    assert clock.now() - start == 0.25


def test_two_clock_publishers_interleave_two_times_so_it_is_the_wall_clock() -> None:
    wall = Wall()
    clock = RobotClock(wall)
    clock.on_graph_time(5.0)
    assert "/clock" in clock.choose(True) and clock.source == GRAPH
    line = clock.choose(True, ambiguous=True)  # a second robot's sim_node joined the domain
    assert line is not None and "several /clock publishers" in line and clock.source == WALL
    start = clock.now()
    for t in (2.0, 5.01, 2.01, 5.02):  # the two robots' readings, alternating
        clock.on_graph_time(t)
    wall.t += 0.02
    assert abs(clock.now() - start - 0.02) < 1e-12  # the wall's 20 ms, not the 3 s jumps between them


def test_with_a_clock_publisher_it_follows_clock_and_stays_continuous() -> None:
    wall = Wall()
    clock = RobotClock(wall)
    assert clock.choose(True) is None  # no reading yet: still the wall
    clock.on_graph_time(7.0)
    assert "/clock" in clock.choose(True) and clock.source == GRAPH
    before = clock.now()
    wall.t += 5.0  # the wall runs on; the robot's clock does not
    assert clock.now() == before
    clock.on_graph_time(7.01)
    assert abs(clock.now() - before - 0.01) < 1e-12
    clock.on_graph_time(0.0)  # a simulator reset restarts its clock: no step back, no jump
    assert abs(clock.now() - before - 0.01) < 1e-12
    clock.on_graph_time(0.02)
    assert abs(clock.now() - before - 0.03) < 1e-12
    at_switch = clock.now()
    assert "wall" in clock.choose(False)  # the publisher went away
    wall.t += 0.5
    assert abs(clock.now() - at_switch - 0.5) < 1e-12


def guarded(auto_recover: bool = False) -> tuple[SafetySupervisor, RobotClock, Wall]:
    wall = Wall()
    clock = RobotClock(wall)
    clock.on_graph_time(0.0)
    clock.choose(True)
    sup = SafetySupervisor(SafetyConfig(REAL.max_torque, autostart=False, auto_recover=auto_recover))
    return sup, clock, wall


def test_a_robot_slowed_by_load_is_not_faulted_but_missed_robot_periods_are() -> None:
    sup, clock, wall = guarded()
    stamp = 0
    for k in range(200):  # every state 80 ms of wall time apart, 10 ms of the robot's
        wall.t += 0.08
        clock.on_graph_time((k + 1) * CONTROL_PERIOD_S)
        stamp += PERIOD_NS
        sup.accept_state(np.asarray(X0_1), stamp, clock.now(), clock.wall())
        assert sup.check_watchdog(clock.now(), clock.wall()) is None
        if k == 0:
            assert sup.arm(clock.now()).success and sup.start(clock.now(), clock.wall()).success
    assert sup.mode is Mode.RUNNING
    for k in range(200, 204):  # the robot's clock runs on, its states do not arrive
        clock.on_graph_time((k + 1) * CONTROL_PERIOD_S)
    reason = sup.check_watchdog(clock.now(), clock.wall())
    assert reason is not None and reason.startswith("watchdog: no state for 40 ms") and sup.mode is Mode.FAULT


def test_a_stopped_robot_clock_trips_the_wall_clock_backstop() -> None:
    sup, clock, wall = guarded()
    sup.accept_state(np.asarray(X0_1), PERIOD_NS, clock.now(), clock.wall())
    assert sup.arm(clock.now()).success and sup.start(clock.now(), clock.wall()).success
    wall.t += 0.99
    assert sup.check_watchdog(clock.now(), clock.wall()) is None
    wall.t += 0.02
    reason = sup.check_watchdog(clock.now(), clock.wall())
    assert reason is not None and "backstop" in reason and "clock stopped" in reason
    assert sup.mode is Mode.FAULT
    # ... and a start needs a state that is fresh on the wall clock too.
    sup.arm(clock.now())
    assert not sup.start(clock.now(), clock.wall()).success
