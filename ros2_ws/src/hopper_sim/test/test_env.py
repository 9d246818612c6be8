"""The Gymnasium env: API conformance and the paper's PPO reward/termination."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from hopper_common.robot import SIM
from hopper_common.state import X0_1, X0_2
from hopper_sim.env import ENV_ID, HopperEnv, ppo_reward


def test_env_checker_passes():
    env = HopperEnv()
    check_env(env, skip_render_check=True)
    env.close()


def test_registered_id_makes_the_env():
    env = gym.make("hopper_sim.env:" + ENV_ID, reward="phvs")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (7,) and env.action_space.high[0] == np.float32(SIM.nominal_torque_limit)
    env.close()


def test_actions_are_clipped_to_the_nominal_torque_limit():
    env = HopperEnv()
    env.reset()
    env.step(np.array([5.0, -5.0], dtype=np.float32))
    np.testing.assert_allclose(env.sim.applied_torque, [SIM.nominal_torque_limit, -SIM.nominal_torque_limit])
    wide = HopperEnv(torque_limit=SIM.max_torque)
    wide.reset()
    wide.step(np.array([5.0, -5.0], dtype=np.float32))
    np.testing.assert_allclose(wide.sim.applied_torque, [SIM.max_torque, -SIM.max_torque])
    with pytest.raises(ValueError, match="torque_limit"):
        HopperEnv(torque_limit=2.0)
    env.close()
    wide.close()


def test_resets_alternate_between_the_paper_initial_states_or_follow_options():
    env = HopperEnv()
    firsts = [env.reset()[0] for _ in range(3)]
    assert np.array_equal(firsts[0][:6], X0_1[:6])
    assert np.array_equal(firsts[1][:6], X0_2[:6])
    assert np.array_equal(firsts[2][:6], X0_1[:6])
    obs, _ = env.reset(options={"initial_state": 2, "terrain": (-0.02, 0.1)})
    assert np.array_equal(obs[:6], X0_2[:6]) and env.sim.terrain.slope == 0.1
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"x0": 1})
    env.close()


def test_ppo_reward_terms():
    x = np.array([0.2, 0.1, 1.3, 0.0, 2.3, 0.0, 0.0])
    assert ppo_reward(x) == pytest.approx(0.01)
    x[2] = 1.0
    assert ppo_reward(x) == pytest.approx(-0.09 + 0.01)
    x[1] = 1.0  # rising fast: only the upward term
    assert ppo_reward(x) == pytest.approx(1.0)


def test_ppo_episode_terminates_on_a_fall_with_the_end_penalty():
    env = HopperEnv()
    env.reset(options={"initial_state": 1})
    rewards, terminated, truncated, t = [], False, False, 0
    while not (terminated or truncated):
        _, r, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        rewards.append(r)
        t += 1
    assert terminated and info["failure"] == "fall" and t < 100
    x = env.sim.state
    assert rewards[-1] == pytest.approx(ppo_reward(x) - (100 - t))
    env.close()


def test_ppo_episode_truncates_at_the_horizon():
    env = HopperEnv(horizon=5)
    env.reset()
    outcomes = [env.step(np.zeros(2, dtype=np.float32))[2:4] for _ in range(5)]
    assert outcomes[-1] == (False, True) and all(o == (False, False) for o in outcomes[:-1])
    env.close()


def test_ppo_episode_terminates_on_a_knee_graze_not_only_on_a_fall():
    # From x0^2 with full hip torque the knee touches first (step 21) and the hip then sinks to
    # 0.05 m: the simulator latches only its first failure, so "terminate on fall" never fired.
    env = HopperEnv(torque_limit=SIM.max_torque)
    env.reset(options={"initial_state": 2})
    for t in range(1, 101):
        _, r, terminated, truncated, info = env.step(np.array([SIM.max_torque, 0.0], dtype=np.float32))
        if terminated or truncated:
            break
    assert terminated and info["failure"] == "knee_ground_contact" and t < 30
    assert r == pytest.approx(ppo_reward(env.sim.state) - (100 - t))
    env.close()
