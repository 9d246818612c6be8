"""Rollouts of real policies (pd_hop, small policy files, an iLQR .npz) in the real simulator."""

import math
from dataclasses import replace

import numpy as np
import pytest

from hopper_common.metrics import apex_indices, phvs
from hopper_common.policy.file import save_policy
from hopper_common.policy.networks import TorqueNetPolicy
from hopper_common.policy.pd_hop import PdHopPolicy
from hopper_common.state import CONTACT, H_DOT, PHI_H, PHI_K, X0_1, X0_2, H
from hopper_learning.evaluation import (
    InitialStateRanges,
    Scenario,
    TerrainResampling,
    load_any_policy,
    rollout,
    rollout_rng,
    run_task,
    sample_initial_state,
    simulator_for,
)
from hopper_learning.tvlg import pd_hold_policy, save_npz
from hopper_sim.geometry import Terrain, leg_points
from hopper_sim.model import CollisionGeometry


@pytest.fixture(scope="module")
def pd_file(tmp_path_factory):
    return save_policy(tmp_path_factory.mktemp("pol") / "pd.policy.safetensors", PdHopPolicy())


def zero_torque_net():
    w = [np.zeros((4, 7)), np.zeros((2, 4))]
    b = [np.zeros(4), np.zeros(2)]
    return TorqueNetPolicy(w, b, np.zeros(7), np.ones(7), torque_limit=1.3)


def test_seeded_rollouts_are_reproducible(pd_file):
    policy = load_any_policy(pd_file)
    s = Scenario(initial=2, beta=0.05, duration_s=0.5)
    a = rollout(policy, s, rollout_rng(3, 0))
    b = rollout(policy, s, rollout_rng(3, 0))
    c = rollout(policy, s, rollout_rng(4, 0))
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.states[: len(c.states)], c.states[: len(a.states)])


def test_noise_free_rollout_matches_a_hand_loop(pd_file):
    policy = load_any_policy(pd_file)
    r = rollout(policy, Scenario(initial=2, duration_s=0.6), rollout_rng(0))
    assert r.failure is None and len(r.actions) == 60
    sim = simulator_for()
    sim.set_terrain(0.0, 0.0)
    x = sim.reset(X0_2)
    ref = PdHopPolicy()
    for t in range(len(r.actions)):
        x = sim.step(ref.output(x).u)
        np.testing.assert_allclose(r.states[t + 1], x, rtol=0, atol=0)
    assert r.hops >= 1 and r.phvs == pytest.approx(phvs(r.states))


def test_action_noise_has_variance_beta():
    policy = zero_torque_net()  # g = 0, so the applied torque is the noise (well within 1.3 N m)
    r = rollout(policy, Scenario(initial=2, beta=0.01, duration_s=1.0, stop_on_failure=False), rollout_rng(1))
    assert np.all(r.means == 0.0)
    assert r.actions.std() == pytest.approx(0.1, rel=0.2)
    assert abs(r.actions.mean()) < 0.03


def test_random_initial_states_are_in_range_and_clear_of_the_floor():
    ranges = InitialStateRanges()
    g = CollisionGeometry()
    for slope in (0.0, math.radians(45), math.radians(-60)):
        terrain = Terrain(0.0, slope)
        rng = np.random.default_rng(0)
        for _ in range(50):
            x = sample_initial_state(rng, terrain=terrain)
            assert ranges.h[0] <= x[H] <= ranges.h[1]
            assert ranges.phi_h[0] <= x[PHI_H] <= ranges.phi_h[1]
            assert ranges.phi_k[0] <= x[PHI_K] <= ranges.phi_k[1]
            pts = leg_points(x, simulator_for().robot)
            d = terrain.signed_distance(pts[:, 0], pts[:, 1])
            assert d[1] > g.knee_radius and d[2] > g.foot_radius
    # both paper initial states are inside the distribution
    for x0 in (X0_1, X0_2):
        assert ranges.h[0] <= x0[H] <= ranges.h[1] and ranges.phi_k[0] <= x0[PHI_K] <= ranges.phi_k[1]


def test_floor_is_lowered_at_0_3_s(pd_file):
    r = rollout(load_any_policy(pd_file), Scenario(initial=2, floor_drop=0.1, stop_on_failure=False), rollout_rng(0))
    np.testing.assert_array_equal(r.terrain[:30, 0], 0.0)
    np.testing.assert_array_equal(r.terrain[30:, 0], -0.1)


def test_marathon_resamples_terrain_exactly_at_apexes(pd_file):
    spec = TerrainResampling(max_height=0.05, max_slope=math.radians(15))
    s = Scenario(initial=2, duration_s=2.0, resampling=spec, stop_on_failure=False)
    r = rollout(load_any_policy(pd_file), s, rollout_rng(5))
    changed = np.flatnonzero(np.any(np.diff(r.terrain, axis=0) != 0.0, axis=1)) + 1
    apexes = apex_indices(r.states)
    assert len(apexes) >= 2 and r.terrain_changes == len(changed)
    np.testing.assert_array_equal(changed, apexes)
    robot, g = simulator_for().robot, CollisionGeometry()
    for t in changed:
        height, slope = r.terrain[t]
        assert abs(height) <= spec.max_height and abs(slope) <= spec.max_slope
        pts = leg_points(r.states[t], robot)
        d = Terrain(height, slope).signed_distance(pts[:, 0], pts[:, 1])
        assert np.all(d > np.array([g.hip_radius, g.knee_radius, g.foot_radius]))


def test_failure_stops_the_rollout_and_scores_missing_steps_zero(pd_file):
    # a 60 degree slope makes the knee hit the floor (x0^1 itself would touch it at t = 0)
    slope = math.radians(60)
    x0 = sample_initial_state(np.random.default_rng(0), terrain=Terrain(0.0, slope))
    touching = Scenario(initial=1, slope=slope, knee_contact_steps=1)
    assert rollout(load_any_policy(pd_file), touching, rollout_rng(0)).failure_step == 0
    s = Scenario(initial=tuple(x0), slope=slope)
    r = rollout(load_any_policy(pd_file), s, rollout_rng(0))
    assert r.failure in ("knee_ground_contact", "hip_ground_contact")
    assert 0 < r.failure_step < 100 and len(r.states) == r.failure_step + 1
    assert r.time_until_fall == pytest.approx(r.failure_step * 0.01)
    assert r.phvs == pytest.approx(np.sum(np.maximum(0, r.states[1:, H_DOT]) ** 2) / 100)


def test_a_knee_graze_is_not_a_fall_but_resting_on_it_is(pd_file):
    # pd_hop's first landing from x0^1 brushes the knee on the floor for 1-2 steps, then it hops on
    policy = load_any_policy(pd_file)
    strict = rollout(policy, Scenario(initial=1, knee_contact_steps=1), rollout_rng(0))
    assert strict.failure == "knee_ground_contact" and 15 <= strict.failure_step <= 25
    tolerant = rollout(policy, Scenario(initial=1), rollout_rng(0))
    assert tolerant.failure is None and tolerant.hops >= 2
    with pytest.raises(ValueError, match="knee_contact_steps"):
        Scenario(knee_contact_steps=0)


def test_ilqr_npz_and_in_memory_policies(tmp_path):
    tv = pd_hold_policy(X0_1, 100, kp=1.0, kd=0.0, sigma=0.01, joint_indices=((2, 3), (4, 5)))
    path = save_npz(tv, tmp_path / "ilqr.npz")
    policy = load_any_policy(path)
    r = rollout(policy, Scenario(initial=1, record_terms=True, stop_on_failure=False), rollout_rng(0))
    np.testing.assert_allclose(r.terms["K"], tv.K[: len(r.actions)])
    np.testing.assert_allclose(r.means[7], tv.mean(7, r.states[7]))

    class Hold:  # any object with output(x) -> .u
        def output(self, x):
            return type("T", (), {"u": np.array([0.0, 0.0])})()

    r2 = rollout(Hold(), Scenario(initial=2, duration_s=0.2), rollout_rng(0))
    assert r2.states[-1, CONTACT] in (0.0, 1.0) and np.all(r2.actions == 0.0)


def test_run_task_equals_a_direct_rollout(pd_file):
    s = Scenario(initial=1, beta=0.02, duration_s=0.5)
    task = {"policy": str(pd_file), "scenario": s.to_dict(), "seed": 7, "keys": [3, 1], "random_initial": True}
    out = run_task(task)
    x0 = sample_initial_state(rollout_rng(7, 3, 0))
    direct = rollout(load_any_policy(pd_file), replace(s, initial=tuple(x0)), rollout_rng(7, 3, 1, 1))
    assert out["phvs"] == direct.phvs and out["hops"] == direct.hops


def test_bad_scenarios_are_named():
    with pytest.raises(ValueError, match="beta"):
        Scenario(beta=-1)
    with pytest.raises(ValueError, match="initial"):
        Scenario(initial=(0.1, 0.2))
    with pytest.raises(ValueError, match="initial states are 1 and 2"):
        Scenario(initial=4)
