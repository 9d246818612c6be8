"""Episodes cut out of recordings: synthetic message sequences written as real bags.

Each case is a stream as the recorder sees it (topic, header stamp, log time), written with
BagWriter and read back with read_rollout_episodes, as the training reader reads a recording.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hopper_common import topics
from hopper_common.bag.read import BagError
from hopper_common.bag.rollout import (
    HOPPER_STATE_TYPE,
    POLICY_OUTPUT_TYPE,
    TORQUE_COMMAND_TYPE,
    hopper_typestore,
    read_rollout_bag,
    read_rollout_episodes,
)
from hopper_common.bag.write import BagWriter

P = 10_000_000  # the control period [ns]




def _record(path: Path, events: list[tuple[str, int, float]], with_outputs: bool = False) -> Path:
    """Write ``events`` (topic, header stamp, value) in order, logged 1 us apart; the value is the
    state's h, the command's hip (and the output's u[0])."""
    store = hopper_typestore()
    T = store.types
    with BagWriter(path, typestore=store) as bag:
        for topic, kind in ((topics.STATE, HOPPER_STATE_TYPE), (topics.COMMAND, TORQUE_COMMAND_TYPE)):
            bag.add_topic(topic, kind)
        if with_outputs:
            bag.add_topic(topics.POLICY_OUTPUT, POLICY_OUTPUT_TYPE)
        for log, (topic, stamp, value) in enumerate(events, start=1):
            header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](stamp // 10**9, stamp % 10**9),
                                              frame_id="")
            if topic == topics.STATE:
                msg = T[HOPPER_STATE_TYPE](header=header, h=value, h_dot=0.0, phi_h=1.3, phi_h_dot=0.0, phi_k=2.3,
                                           phi_k_dot=0.0, contact=False, foot_force=0.0, robot_id="hopper")
            elif topic == topics.COMMAND:
                msg = T[TORQUE_COMMAND_TYPE](header=header, hip=value, knee=0.0)
            else:
                msg = T[POLICY_OUTPUT_TYPE](header=header, k=np.zeros(2), gains=np.zeros(14), x_desired=np.zeros(7),
                                            u=np.array([value, 0.0]), policy="unit")
            bag.write(topic, msg, 1_000 * log)
    return path


def _loop(stamps: list[int], *, answer: bool = True, outputs: bool = False, offset: float = 0.0) -> list:
    """The closed loop as recorded: each state, then (if answered) its command (and output)."""
    events: list[tuple[str, int, float]] = []
    for s in stamps:
        events.append((topics.STATE, s, offset + s / P))
        if answer:
            if outputs:
                events.append((topics.POLICY_OUTPUT, s, offset + s / P))
            events.append((topics.COMMAND, s, offset + s / P))
    return events


def test_a_recording_that_starts_and_stops_mid_stream(tmp_path: Path) -> None:
    # The recorder matched the command topic first: two commands answer states it never saw; the
    # state topic before the command's replies: two states unanswered; at SIGINT a state without
    # its command and a command whose state was in flight.
    events = [(topics.COMMAND, 3 * P, -1.0), (topics.COMMAND, 4 * P, -1.0),
              (topics.STATE, 5 * P, 5.0), (topics.STATE, 6 * P, 6.0)]
    events += _loop([s * P for s in range(7, 30)])
    events += [(topics.STATE, 30 * P, 30.0), (topics.COMMAND, 31 * P, -1.0)]
    recording = read_rollout_episodes(_record(tmp_path / "rec", events))
    (episode,) = recording.episodes
    np.testing.assert_array_equal(episode.stamps_ns, np.arange(7, 31) * P)
    np.testing.assert_array_equal(episode.states[:, 0], np.arange(7, 31))
    np.testing.assert_array_equal(episode.commands[:, 0], np.arange(7, 30))
    (warning,) = recording.warnings
    assert "read 1 episode(s) of 23 steps; dropped" in warning
    assert "2 /hopper/command message(s) from before the first recorded state" in warning
    assert "1 /hopper/command message(s) from after the last recorded state" in warning
    assert "2 /hopper/state message(s) in no episode" in warning
    assert episode.warnings == recording.warnings and not recording.recovered
    assert read_rollout_bag(tmp_path / "rec").num_steps == 23  # one episode: the single-episode reader takes it


def test_a_reset_starts_a_new_episode(tmp_path: Path) -> None:
    # sim_node's /hopper/reset publishes the reset state one skipped period after the last state;
    # the controller had answered that last state, but the command was never applied.
    first, second = list(range(0, 20)), list(range(21, 60))
    events = _loop([s * P for s in first]) + _loop([s * P for s in second])
    recording = read_rollout_episodes(_record(tmp_path / "rec", events))
    a, b = recording.episodes
    assert (a.episode, b.episode) == (0, 1)
    np.testing.assert_array_equal(a.stamps_ns, np.arange(0, 20) * P)
    assert a.num_steps == 19  # the answer to the state before the reset has no recorded outcome
    np.testing.assert_array_equal(b.stamps_ns, np.arange(21, 60) * P)
    assert b.num_steps == 38 and b.states[0, 0] == 21.0
    assert "split at 1 stamp jump(s)" in recording.warnings[0]
    assert "2 /hopper/command message(s) in no episode" in recording.warnings[0]
    with pytest.raises(BagError, match=r"holds 2 episodes \(starting at 0 ns, 210000000 ns\), expected one"):
        read_rollout_bag(tmp_path / "rec")


def test_a_restarted_stack_repeats_stamps_and_is_told_apart_by_log_time(tmp_path: Path) -> None:
    events = _loop([s * P for s in range(0, 15)]) + _loop([s * P for s in range(0, 25)], offset=100.0)
    a, b = read_rollout_episodes(_record(tmp_path / "rec", events)).episodes
    np.testing.assert_array_equal(a.commands[:, 0], np.arange(0, 14))
    np.testing.assert_array_equal(b.commands[:, 0], 100.0 + np.arange(0, 24))  # its own commands
    np.testing.assert_array_equal(b.states[:, 0], 100.0 + np.arange(0, 25))


def test_a_lost_state_or_command_splits_and_is_counted(tmp_path: Path) -> None:
    events = [e for e in _loop([s * P for s in range(0, 30)])
              if not (e[0] == topics.STATE and e[1] == 10 * P) and not (e[0] == topics.COMMAND and e[1] == 20 * P)]
    recording = read_rollout_episodes(_record(tmp_path / "rec", events))
    assert [e.num_steps for e in recording.episodes] == [9, 9, 8]  # states 0-9 | 11-20 | 21-29
    warning = recording.warnings[0]
    assert "1 /hopper/command message(s) answering an unrecorded state" in warning
    assert "1 stamp jump(s)" in warning and "1 state(s) without a recorded command or policy output" in warning


def test_steps_need_the_policy_output_when_the_bag_has_them(tmp_path: Path) -> None:
    events = [e for e in _loop([s * P for s in range(0, 20)], outputs=True)
              if not (e[0] == topics.POLICY_OUTPUT and e[1] in (0, P))]  # output topic matched late
    recording = read_rollout_episodes(_record(tmp_path / "rec", events, with_outputs=True))
    (episode,) = recording.episodes
    assert episode.stamps_ns[0] == 2 * P and episode.has_policy_terms
    np.testing.assert_array_equal(episode.u_mean[:, 0], episode.commands[:, 0])
    assert "3 /hopper/command message(s) in no episode" in recording.warnings[0]  # 0, 10 ms and the last


def test_short_episodes_and_nothing_usable(tmp_path: Path) -> None:
    events = _loop([0, P, 2 * P]) + _loop([s * P for s in range(4, 20)])
    recording = read_rollout_episodes(_record(tmp_path / "rec", events), min_steps=5)
    assert [e.num_steps for e in recording.episodes] == [15]
    assert "1 episode(s) shorter than 5 steps" in recording.warnings[0]
    with pytest.raises(BagError, match="min_steps must be an int >= 1"):
        read_rollout_episodes(tmp_path / "rec", min_steps=0)

    with pytest.raises(BagError, match="no complete step"):
        read_rollout_episodes(_record(tmp_path / "unanswered", _loop([0, P, 2 * P], answer=False)))
    with pytest.raises(BagError, match="two /hopper/state messages carry header stamp 10000000 ns"):
        read_rollout_episodes(_record(tmp_path / "dup", _loop([0, P]) + [(topics.STATE, P, 1.0)]))
