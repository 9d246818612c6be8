"""PPO on the real env (a few updates), the export of its mean net, and the sample-efficiency helper."""

import math

import numpy as np
import pytest

from hopper_common.policy.file import load_policy, read_policy_file
from hopper_common.robot import SIM
from hopper_common.state import X0_1, X0_2
from hopper_learning.baselines.learning_curves import episodes_to_converge, episodes_to_reach, read_progress
from hopper_learning.baselines.ppo import PPOConfig, export_ppo_policy, load_ppo_config, make_env, train_ppo
from hopper_learning.evaluation import GroundRange, Scenario, rollout, rollout_rng


def test_config_is_the_papers():
    c = load_ppo_config()
    assert c.learning_rate == 0.003 and c.hidden == (16, 16) and c.activation == "elu" and c.horizon == 100
    with pytest.raises(ValueError, match="unknown key"):
        load_ppo_config(overrides={"learning_rat": 1})


def test_env_reports_episode_phvs_and_alternates_starts():
    env = make_env(PPOConfig(), seed=0)()
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs[:6], X0_2[:6])  # make_env already reset once (x0^1)
    up2, done = 0.0, False
    while not done:
        obs, r, term, trunc, info = env.step(np.zeros(2, dtype=np.float32))
        up2 += max(0.0, obs[1]) ** 2
        done = term or trunc
    assert info["episode_stats"]["phvs"] == pytest.approx(up2 / 100)
    assert info["episode_stats"]["length"] <= 100
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs[:6], X0_1[:6])


def _floors_under_a_hopper(config: PPOConfig, seed: int, episodes: int) -> list[list[tuple[float, float]]]:
    """Per episode from x0^2, the (floor height, slope) at every step under a scripted hopper: a PD
    hold of the start pose in flight, full hip torque and full knee extension while on the ground
    (it hops; the nets' deep landing crouch would cross the env's 0.1 m line at once)."""
    env = make_env(config, seed=seed)()
    sim = env.unwrapped.sim
    out = []
    for _ in range(episodes):
        obs, _ = env.reset(options={"initial_state": 2})
        pose = obs[[2, 4]].copy()
        floors, done, t = [(sim.terrain.floor_height, sim.terrain.slope)], False, 0
        while not done:
            u = 5.0 * (pose - obs[[2, 4]]) - 0.2 * obs[[3, 5]]
            if obs[6] > 0.5 and obs[1] > -0.1 and t > 3:
                u = np.array([1.0, -1.0]) * SIM.nominal_torque_limit
            obs, _, term, trunc, _ = env.step(u)
            floors.append((sim.terrain.floor_height, sim.terrain.slope))
            done, t = term or trunc, t + 1
        out.append(floors)
    return out


def test_terrain_option_changes_the_floor_at_apexes_from_a_flat_start_and_is_seeded():
    ground = GroundRange(max_height_fraction=0.5, max_slope_deg=15.0)
    config = PPOConfig(terrain=ground)
    runs = [_floors_under_a_hopper(config, seed, 4) for seed in (3, 3, 4)]
    assert runs[0] == runs[1] and runs[0] != runs[2]  # a function of the seed only
    for floors in runs[0]:
        assert floors[0] == (0.0, 0.0)  # every episode starts on the flat floor
        assert len(set(floors)) >= 3  # it hops, so the floor changes at its apexes
        assert all(abs(h) <= 0.5 * SIM.leg_length and abs(a) <= math.radians(15.0) for h, a in floors)
    # terrain: null, the paper's PPO: the floor stays flat
    assert all(set(f) == {(0.0, 0.0)} for f in _floors_under_a_hopper(PPOConfig(terrain=None), 3, 2))
    assert PPOConfig().terrain == GroundRange(1.0, 15.0)  # the default, docs/learning.md "The PPO baseline"
    with pytest.raises(ValueError, match="terrain.max_slope_deg must be in"):
        load_ppo_config(overrides={"terrain": {"max_height_fraction": 0.5, "max_slope_deg": 90.0}})


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    # two SubprocVecEnv workers (the default runner), 2 updates of 2 x 128 steps
    config = PPOConfig(n_steps=128, batch_size=64, n_epochs=2, eval_every_episodes=5, n_envs=2)
    return train_ppo(config, 512, seed=1, out_dir=tmp_path_factory.mktemp("ppo") / "run", progress=False)


def test_training_logs_episodes_and_exports_a_torque_net(trained):
    p = read_progress(trained.progress_csv)
    assert len(p["episode"]) == trained.summary["episodes"] > 5
    # two workers can end episodes in the same vector step: the counts never go back
    assert np.all(np.diff(p["episode"]) == 1) and np.all(np.diff(p["timesteps"]) >= 0)
    assert p["timesteps"][-1] > p["timesteps"][0] and np.all(np.diff(p["wall_time_s"]) >= 0)
    assert np.isfinite(p["phvs_eval"][4])  # every 5th episode
    assert trained.curve_png.stat().st_size > 1000
    pf = read_policy_file(trained.policy_path)
    assert pf.kind == "torque_net" and pf.header["parameters"]["layer_sizes"] == [7, 16, 16, 2]
    assert pf.header["parameters"]["activation"] == "elu"
    # the exported policy is what evaluation.py runs: its PHVS is the one in the summary
    policy = load_policy(trained.policy_path)
    r = rollout(policy, Scenario(initial=1), rollout_rng(0))
    assert r.phvs == pytest.approx(trained.summary["phvs_x01"], rel=1e-5, abs=1e-9)


def test_export_reproduces_sb3_deterministic_actions(tmp_path):
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    config = PPOConfig(n_steps=128, batch_size=64, n_epochs=1)
    venv = VecNormalize(DummyVecEnv([make_env(config, 0)]), norm_reward=False, clip_obs=1e9)
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu",
                policy_kwargs={"net_arch": {"pi": [16, 16], "vf": [16, 16]}, "activation_fn": torch.nn.ELU})
    model.set_logger(Logger(folder=None, output_formats=[]))  # no /tmp/SB3-<date> folder
    model.learn(256)
    path = export_ppo_policy(model, venv.obs_rms, tmp_path / "p.policy.safetensors", "elu")
    policy = load_policy(path)
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(0.05, 0.4, 50), rng.normal(0, 2, 50), rng.uniform(0, 2, 50),
                              rng.normal(0, 20, 50), rng.uniform(0, 3, 50), rng.normal(0, 50, 50),
                              rng.integers(0, 2, 50)])
    sb3, _ = model.predict(venv.normalize_obs(states), deterministic=True)
    limit = np.float32(SIM.nominal_torque_limit)  # the env's action space: what SB3 clips to
    assert policy.torque_limit == SIM.nominal_torque_limit
    ours = np.clip(policy.outputs(states).u, -limit, limit)
    np.testing.assert_allclose(ours, sb3, atol=1e-5)


def test_episodes_to_reach():
    r = episodes_to_reach([100, 200, 300, 400], [1.0, 2.0, 3.0, 4.0], [0.01, math.nan, 0.2, 0.3], 0.15, "ppo")
    assert (r.episodes, r.wall_time_s, r.final_phvs, r.total_episodes) == (300.0, 3.0, 0.3, 400.0)
    never = episodes_to_reach([5, 10], [1, 2], [0.1, 0.1], 0.5)
    assert never.episodes is None and never.wall_time_s is None


def test_episodes_to_converge_is_the_last_entry_into_the_band_below_the_plateau():
    rng = np.random.default_rng(0)
    # -100 for 1000 episodes, a linear rise to +50 by episode 3000, then flat; noise of 5
    e = np.arange(5000)
    clean = np.interp(e, [0, 1000, 3000, 5000], [-100, -100, 50, 50])
    c = episodes_to_converge(clean + rng.normal(0, 5, len(e)), timesteps=e * 100.0, wall_time_s=e * 0.1)
    assert c.plateau == pytest.approx(50, abs=1) and c.start == pytest.approx(-100, abs=2)
    # band: 10 % of the 150 rise below 50 -> 35, reached by the clean ramp at episode 2800; the
    # 100-episode trailing average lags it by ~50 episodes
    assert 2800 < c.episodes < 2900 and c.robot_seconds == float(c.episodes)
    assert c.timesteps == pytest.approx((c.episodes - 1) * 100.0) and c.total_episodes == 5000
    # a late dip below the band moves convergence after it
    late = clean.copy()
    late[4000:4200] = 0.0
    assert episodes_to_converge(late).episodes > 4200
    assert episodes_to_converge(np.full(500, -50.0)).episodes is None  # never rose
    with pytest.raises(ValueError, match="at least 200"):
        episodes_to_converge(np.zeros(150))


def test_sample_efficiency_reports_convergence_over_seeds_and_the_ratio_to_ilqr(tmp_path):
    import csv

    from hopper_learning.baselines.learning_curves import PROGRESS_FIELDS
    from hopper_learning.experiments.learning import ppo_convergence_rows

    paths = []
    for seed, rise_end in enumerate((1500, 2500, 3500)):
        e = np.arange(1, 5001)
        ret = np.interp(e, [0, 500, rise_end, 5000], [-100, -100, 40, 40])
        path = tmp_path / f"s{seed}" / "progress.csv"
        path.parent.mkdir()
        with open(path, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=PROGRESS_FIELDS)
            w.writeheader()
            for i, r in zip(e, ret):
                w.writerow({"episode": i, "timesteps": 100 * i, "wall_time_s": 0.1 * i, "return": r, "length": 100,
                            "phvs_train": 0.1, "phvs_eval_x01": "", "phvs_eval_x02": "", "phvs_eval": ""})
        paths.append(path)
    rows = ppo_convergence_rows(paths, 250)
    eps = [r["episodes"] for r in rows["seeds"]]
    # the band (10 % of the 140 rise below +40) is met 90 % along the ramp, plus the average's ~50-episode lag
    assert all(abs(ep - (500 + 0.9 * (end - 500) + 50)) <= 5 for ep, end in zip(eps, (1500, 2500, 3500)))
    s = rows["summary"]
    assert s["episodes"] == eps[1] and s["ratio"] == pytest.approx(eps[1] / 250) and (s["min"], s["max"]) == (eps[0], eps[2])
    assert s["robot_seconds"] == eps[1]


def test_subproc_workers_train_exactly_as_the_same_envs_in_one_process(tmp_path):
    # seeds per worker, not the runner, fix a run: a run is reproducible whichever runner made it
    runs = {}
    for mode in ("subproc", "dummy"):
        config = PPOConfig(n_steps=64, batch_size=64, n_epochs=1, n_envs=2, vec_env=mode, eval_every_episodes=5)
        runs[mode] = read_progress(train_ppo(config, 256, seed=2, out_dir=tmp_path / mode, progress=False).progress_csv)
    for key in ("episode", "timesteps", "return", "length", "phvs_eval"):
        np.testing.assert_array_equal(runs["subproc"][key], runs["dummy"][key])
