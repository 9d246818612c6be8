"""The driver loop's pure parts (:mod:`hopper_driver.robot_link`): its wait for subscribers, the stamps
of its states, the mode changes it reports, the hold service's sequence, what a failed start says; and
the robot the start-up line names (:func:`hopper_driver.driver_settings.describe_robot`)."""

from __future__ import annotations

import pytest

from hopper_driver.driver_core import DriverCore, Mode
from hopper_driver.driver_settings import DriverNodeSettings, describe_robot
from hopper_driver.robot_link import ModeChanges, StateStamps, SubscriberWait, set_operator_hold, start_failure_lines

PERIOD_NS = 10_000_000


def test_step_stamps_count_the_published_states_from_zero_whatever_the_clock_says() -> None:
    stamps = StateStamps(PERIOD_NS, "steps")
    assert [stamps.next(now) for now in (5, 999_999_999, 0)] == [0, PERIOD_NS, 2 * PERIOD_NS]


def test_clock_stamps_follow_the_clock_and_stay_strictly_increasing_when_it_stalls_or_steps_back() -> None:
    stamps = StateStamps(PERIOD_NS, "ros_time")
    assert [stamps.next(now) for now in (100, 200, 200, 150, 400)] == [100, 200, 201, 202, 400]


def test_an_unknown_stamp_source_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="'wall'"):
        StateStamps(PERIOD_NS, "wall")


def test_each_mode_change_is_reported_once_with_its_reason_and_safe_and_estop_are_errors() -> None:
    core = DriverCore()
    modes = ModeChanges(core)
    assert modes.changed() is None
    core.start(0.0)
    assert modes.changed() == (f"driver {Mode.STARTING.value}: {core.reason}", False)
    assert modes.changed() is None
    core.estop("test")
    text, error = modes.changed()
    assert text.startswith(f"driver {Mode.ESTOP.value}: ") and "test" in text and error
    assert modes.changed() is None


class Link:
    def __init__(self, ok: bool) -> None:
        self.ok, self.calls = ok, []

    def hold_posture(self, angles):
        self.calls.append(("hold", angles))
        return self.ok, "held"

    def release_posture(self):
        self.calls.append(("release",))
        return self.ok, "released"


class Robot:
    """The calls set_operator_hold makes on a robot (RealRobot and EmulatedLink both answer them)."""

    def __init__(self, ok: bool, initially_held: bool) -> None:
        self.link = Link(ok)
        self.initially_held = initially_held
        self.operator: list[bool] = []
        self.order: list[str] = []

    def release_initial_hold(self) -> bool:
        held, self.initially_held = self.initially_held, False
        self.order.append("release_initial_hold")
        return held

    def operator_hold(self, holding: bool) -> None:
        self.order.append("operator_hold")
        self.operator.append(holding)


def test_a_hold_that_took_lets_go_of_the_start_up_hold_then_moves_the_operators_hands() -> None:
    robot = Robot(ok=True, initially_held=True)
    assert set_operator_hold(robot, True, (0.1, -0.2)) == (True, "held", True)
    assert robot.link.calls == [("hold", (0.1, -0.2))] and robot.operator == [True]
    assert robot.order == ["release_initial_hold", "operator_hold"]
    assert set_operator_hold(robot, False, (0.1, -0.2)) == (True, "released", False)
    assert robot.operator == [True, False]


def test_a_refused_hold_still_ends_the_start_up_hold_but_leaves_the_operators_hands() -> None:
    robot = Robot(ok=False, initially_held=True)
    assert set_operator_hold(robot, True, (0.0, 0.0)) == (False, "held", True)
    assert robot.operator == []


def test_the_start_up_line_names_the_bus_or_the_emulated_clock() -> None:
    assert describe_robot(DriverNodeSettings()) == "socketcan:can0"
    assert describe_robot(DriverNodeSettings(emulate=True, emulator_clock="threaded")) == \
        "emulated robot (virtual bus, threaded clock)"


def test_the_subscriber_wait_asks_for_the_count_only_while_waiting_and_never_waits_again() -> None:
    asked: list[int] = []

    def matched(counts=iter([0, 1, 2, 0])) -> int:
        asked.append(1)
        return next(counts)

    wait = SubscriberWait(2)
    assert [wait.waiting(matched) for _ in range(5)] == [True, True, False, False, False]
    assert len(asked) == 3  # not after the wait ended, though a subscriber left again
    assert SubscriberWait(0).waiting(lambda: pytest.fail("asked without a wait")) is False


def test_a_bus_that_would_not_open_points_to_the_emulated_robot_other_failures_do_not() -> None:
    from hopper_driver.can_link import open_bus

    with pytest.raises(RuntimeError) as bus_error:
        open_bus("no_such_interface", "can9")
    assert start_failure_lines(bus_error.value) == [
        f"driver_node: {bus_error.value}", "driver_node: for the emulated robot run with -p emulate:=true"]
    assert start_failure_lines(ValueError("bad hold_angles")) == ["driver_node: bad hold_angles"]
