"""Cutting the episode out of a live bag (the fig:result_nominal_traj tool on it: hopper_learning)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hopper_common import topics
from hopper_common.bag.read import BagError
from hopper_common.bag.rollout import (
    HOPPER_STATE_TYPE,
    POLICY_OUTPUT_TYPE,
    TERRAIN_TYPE,
    TORQUE_COMMAND_TYPE,
    hopper_typestore,
)
from hopper_common.bag.write import BagWriter
from hopper_common.state import X0_1
from hopper_controller.episode import episode_from_bag

PERIOD = 10_000_000
N = 50
RESET = 20  # the state that equals x0^1
ANSWERED = range(3, 45)  # states that got a command and a policy output
TERRAIN_CHANGE = 26  # first state logged after the floor moved




@pytest.fixture
def live_bag(tmp_path: Path):
    """Like a recording of sim_node + policy_node: unanswered states around the episode, a reset."""
    rng = np.random.default_rng(0)
    x = X0_1 + 0.05 * rng.normal(size=(N, 7))
    x[:, 1] = rng.normal(size=N)
    x[:, 6] = (rng.random(N) > 0.5).astype(float)
    x[RESET] = X0_1
    K = rng.normal(size=(N, 2, 7))
    path = tmp_path / "live"
    with BagWriter(path, typestore=hopper_typestore()) as bag:
        for topic, kind in ((topics.STATE, HOPPER_STATE_TYPE), (topics.COMMAND, TORQUE_COMMAND_TYPE),
                            (topics.POLICY_OUTPUT, POLICY_OUTPUT_TYPE), (topics.TERRAIN, TERRAIN_TYPE)):
            bag.add_topic(topic, kind)
        State, Command = bag.message_class(HOPPER_STATE_TYPE), bag.message_class(TORQUE_COMMAND_TYPE)
        Output, Terrain = bag.message_class(POLICY_OUTPUT_TYPE), bag.message_class(TERRAIN_TYPE)
        Header, Time = bag.message_class("std_msgs/msg/Header"), bag.message_class("builtin_interfaces/msg/Time")
        bag.write(topics.TERRAIN, Terrain(floor_height=0.0, slope=0.0), 1)
        for i in range(N):
            log = 1_000 + i * PERIOD
            if i == TERRAIN_CHANGE:
                bag.write(topics.TERRAIN, Terrain(floor_height=-0.1, slope=0.0), log - 1)
            header = Header(stamp=Time(*divmod(i * PERIOD, 1_000_000_000)), frame_id="world")
            s = x[i]
            bag.write(topics.STATE, State(header=header, h=s[0], h_dot=s[1], phi_h=s[2], phi_h_dot=s[3], phi_k=s[4],
                                          phi_k_dot=s[5], contact=bool(s[6]), foot_force=0.0, robot_id="hopper"), log)
            if i in ANSWERED:
                bag.write(topics.POLICY_OUTPUT, Output(header=header, k=np.zeros(2), gains=K[i].reshape(-1),
                                                       x_desired=s.copy(), u=np.array([0.1 * i, 0.0]),
                                                       policy="test"), log + 2)
                bag.write(topics.COMMAND, Command(header=header, hip=0.1 * i, knee=-0.1 * i), log + 3)
    return path, x, K


def test_default_episode_is_the_answered_run(live_bag):
    path, x, K = live_bag
    ep = episode_from_bag(path)
    assert ep.num_steps == len(ANSWERED) and ep.states.shape == (len(ANSWERED) + 1, 7)
    np.testing.assert_array_equal(ep.states, x[3:46])
    np.testing.assert_allclose(ep.commands[:, 0], 0.1 * np.arange(3, 45))
    np.testing.assert_array_equal(ep.K, K[3:45])
    np.testing.assert_allclose(ep.times_s[:3], [0.0, 0.01, 0.02])
    assert ep.policy == "test" and not ep.warnings


def test_episode_from_the_reset_to_x0_and_for_a_duration(live_bag):
    path, x, _ = live_bag
    ep = episode_from_bag(path, from_initial_state=1)
    assert ep.stamps_ns[0] == RESET * PERIOD and ep.num_steps == 45 - RESET
    np.testing.assert_array_equal(ep.states[0], X0_1)
    ep = episode_from_bag(path, from_initial_state=1, duration_s=0.1)
    assert ep.num_steps == 10 and not ep.warnings
    ep = episode_from_bag(path, start_stamp_ns=30 * PERIOD, duration_s=1.0)
    assert ep.num_steps == 15 and "shorter than the 1.0 s" in ep.warnings[0]
    # The floor moved between states 25 and 26.
    ep = episode_from_bag(path, from_initial_state=1)
    floor = ep.terrain[:, 0]
    assert np.all(floor[: TERRAIN_CHANGE - RESET] == 0.0) and np.all(floor[TERRAIN_CHANGE - RESET:] == -0.1)


def test_missing_start_is_an_error(live_bag):
    path, _, _ = live_bag
    with pytest.raises(BagError, match="no recorded state equals x0\\^2"):
        episode_from_bag(path, from_initial_state=2)
    with pytest.raises(BagError, match="no /hopper/state with stamp 7 ns"):
        episode_from_bag(path, start_stamp_ns=7)
    with pytest.raises(BagError, match="starts no answered step"):
        episode_from_bag(path, start_stamp_ns=1 * PERIOD)
