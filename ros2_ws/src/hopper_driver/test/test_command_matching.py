"""CommandMatcher (the stepped emulation's hold for the policy's answer) and count_applied."""

from __future__ import annotations

import threading

from hopper_driver.command_matching import CommandMatcher, count_applied

PERIOD_NS = 10_000_000


def test_the_answer_to_the_last_state_releases_the_wait_after_it_is_applied() -> None:
    matcher = CommandMatcher(3 * PERIOD_NS)
    matcher.state_published(5 * PERIOD_NS)
    applied: list[str] = []
    waiter_saw: list[list[str]] = []

    def loop() -> None:
        matcher.wait_for_answer(5.0)
        waiter_saw.append(list(applied))

    thread = threading.Thread(target=loop)
    thread.start()
    assert matcher.receive(4 * PERIOD_NS, lambda: applied.append("late answer to state 4"))
    assert matcher.receive(5 * PERIOD_NS, lambda: applied.append("answer to state 5"))
    thread.join(timeout=5.0)
    assert not thread.is_alive()
    # The loop ran on only once the answer to its own state was in the core, not on the late one.
    assert waiter_saw == [["late answer to state 4", "answer to state 5"]]
    assert matcher.answer_timeouts == 0 and matcher.commands_received == 2


def test_after_a_wait_in_vain_the_next_states_are_not_waited_for_until_an_answer_comes() -> None:
    clock = [0.0]
    matcher = CommandMatcher(3 * PERIOD_NS, clock=lambda: clock[0])
    matcher.state_published(10 * PERIOD_NS)
    assert not matcher.wait_for_answer(0.01)
    assert matcher.answer_timeouts == 1
    matcher.state_published(11 * PERIOD_NS)
    # A hung controller costs one wait, not one per period: 100 s would hang this test.
    assert not matcher.wait_for_answer(100.0) and matcher.answer_timeouts == 1
    matcher.state_published(15 * PERIOD_NS)
    # Back, but behind: a stale answer is refused, yet the next state is waited for again, so the
    # controller can catch up instead of chasing a free-running clock.
    assert not matcher.receive(11 * PERIOD_NS, lambda: None)
    assert not matcher.wait_for_answer(0.01) and matcher.answer_timeouts == 2  # waited for state 15's answer
    matcher.state_published(16 * PERIOD_NS)
    clock[0] = 0.004
    assert matcher.receive(16 * PERIOD_NS, lambda: None)
    assert matcher.wait_for_answer(100.0) and matcher.max_answer_wait_s == 0.004


def test_a_stale_command_is_refused() -> None:
    matcher = CommandMatcher(3 * PERIOD_NS)
    matcher.state_published(10 * PERIOD_NS)
    applied: list[int] = []
    assert not matcher.receive(6 * PERIOD_NS, lambda: applied.append(6))  # 4 periods old: beyond the watchdog
    assert matcher.receive(7 * PERIOD_NS, lambda: applied.append(7))  # 3 periods old: still within it
    assert applied == [7] and matcher.stale_commands == 1


def test_count_applied_pairs_each_command_with_the_next_states_effort() -> None:
    stamps = [k * PERIOD_NS for k in range(6)]
    commands = {stamps[0]: (0.1, -0.2), stamps[1]: (0.9, 0.3), stamps[2]: (0.2, 0.2), stamps[3]: (0.3, 0.3),
                stamps[4]: (0.0, 0.0), stamps[5]: (0.5, 0.5)}
    efforts = {stamps[0]: (0.0, 0.0), stamps[1]: (0.1, -0.2), stamps[2]: (0.675, 0.3),  # clamped: applied
               stamps[3]: (0.0, 0.0), stamps[4]: (0.0, 0.0), stamps[5]: (0.0, 0.0)}
    count = count_applied(commands, efforts, torque_limit=0.675)
    # stamps[5] has no successor; stamps[2] and [3] came out as zero (a run of 2); [4] asked for zero.
    assert (count.sent, count.applied, count.zeroed, count.longest_zero_run) == (5, 3, 2, 2)
    assert count_applied({}, efforts, 0.675).sent == 0


def test_a_command_stamped_after_the_newest_state_is_refused_as_ahead() -> None:
    """A future stamp (2e9 s) answers no state the driver sent: zero torque stays, as in sim_node."""
    matcher = CommandMatcher(3 * PERIOD_NS)
    applied: list[int] = []
    assert not matcher.receive(PERIOD_NS, lambda: applied.append(0))  # before any state
    matcher.state_published(5 * PERIOD_NS)
    assert not matcher.receive(2_000_000_000 * 1_000_000_000, lambda: applied.append(1))
    assert not matcher.receive(6 * PERIOD_NS, lambda: applied.append(2))  # one period ahead
    assert matcher.ahead_commands == 3 and applied == []
    assert matcher.last_refusal.startswith("ahead: command stamp 60000000 ns > newest state stamp 50000000 ns")
    assert matcher.receive(5 * PERIOD_NS, lambda: applied.append(3))
    assert applied == [3]
