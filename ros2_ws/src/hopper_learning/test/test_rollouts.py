from pathlib import Path

import numpy as np
import pytest

from hopper_common.metrics import count_liftoffs, phvs
from hopper_common.robot import SIM
from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, X0_2
from hopper_learning.loop.sample_sources import BagRolloutSource, run_policy
from hopper_learning.tvlg import pd_hold_policy

MSG_DIR = Path(__file__).resolve().parents[2] / "hopper_msgs" / "msg"


@pytest.fixture(scope="module")
def sim():
    from hopper_sim.simulator import HopperSimulator, SimConfig

    s = HopperSimulator(SimConfig())
    yield s
    s.close()


def hold_policy(T=12):
    return pd_hold_policy(X0_2, T, kp=1.0, kd=0.0, sigma=0.01, joint_indices=((PHI_H, PHI_H_DOT), (PHI_K, PHI_K_DOT)))


def test_bag_round_trip_returns_what_was_simulated(sim, tmp_path):
    source = BagRolloutSource(sim, tmp_path, min_valid=2, msg_dir=MSG_DIR)
    policy = hold_policy()
    batch = source.collect(policy, X0_2, 3, 12, np.random.default_rng(0), "iter_001")
    assert len(batch.rollouts) == 3 and not batch.rejected
    # The same seed through the simulator alone gives the same episodes, bit for bit.
    rng = np.random.default_rng(0)
    for r in batch.rollouts:
        direct = run_policy(sim, policy, X0_2, 12, rng)
        assert np.array_equal(r.states, direct.states) and np.array_equal(r.actions, direct.actions)
        assert np.allclose(r.means, direct.means)
        assert Path(r.source).parent == tmp_path / "iter_001"
    assert (tmp_path / "iter_001" / "rollout_2" / "metadata.yaml").exists()


def test_bag_worker_process_gives_the_same_rollouts(sim, tmp_path):
    policy = hold_policy()
    inline = BagRolloutSource(sim, tmp_path / "inline", msg_dir=MSG_DIR).collect(
        policy, X0_2, 2, 12, np.random.default_rng(5), "it")
    worker = BagRolloutSource(sim, tmp_path / "worker", msg_dir=MSG_DIR, workers=1)
    try:
        pooled = worker.collect(policy, X0_2, 2, 12, np.random.default_rng(5), "it")
    finally:
        worker.close()
    for a, b in zip(inline.rollouts, pooled.rollouts):
        assert np.array_equal(a.states, b.states) and np.array_equal(a.actions, b.actions)
    assert (tmp_path / "worker" / "it" / "rollout_1" / "metadata.yaml").exists()


def test_bad_bags_are_rejected_by_name_and_the_rest_are_used(sim, tmp_path, caplog):
    source = BagRolloutSource(sim, tmp_path, min_valid=2, msg_dir=MSG_DIR)
    policy = hold_policy()
    rng = np.random.default_rng(1)
    paths = []
    for i in range(3):
        r = run_policy(sim, policy, X0_2, 12, rng)
        paths.append(source.write(r, policy, tmp_path / f"rollout_{i}", {"index": i}))
    short = run_policy(sim, policy, X0_2, 8, rng)
    paths.append(source.write(short, policy, tmp_path / "rollout_short", {}))
    mcap = next((tmp_path / "rollout_1").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:200])  # a truncated recording
    batch = source.read_batch(paths, expected_steps=12)
    assert len(batch.rollouts) == 2
    assert any("rollout_1" in m for m in batch.rejected)
    assert any("rollout_short" in m and "8 commands, expected 12" in m for m in batch.rejected)
    assert "rejected bag" in caplog.text
    with pytest.raises(RuntimeError, match="only 2 of 4 rollout bags usable"):
        BagRolloutSource(sim, tmp_path, min_valid=3, msg_dir=MSG_DIR).read_batch(paths, expected_steps=12)


def test_mean_limit_clips_the_noise_free_nominal(sim):
    policy = hold_policy()
    policy.k[:] = 5.0
    clipped = run_policy(sim, policy, X0_2, 5, None, mean_limit=1.17)
    assert np.allclose(clipped.means, 1.17) and np.allclose(clipped.actions, 1.17)
    raw = run_policy(sim, policy, X0_2, 5, None)
    assert np.allclose(raw.actions, SIM.max_torque)  # the simulator clamps at the motor limit


def test_metrics_phvs_and_liftoffs():
    x = np.zeros((5, 7))
    x[:, 1] = [0.0, 1.0, -2.0, 2.0, 0.0]
    assert np.isclose(phvs(x), (1.0 + 4.0) / 4)
    # Stand (contact), fly with the foot 3 cm up, land, fly 2 mm up (not a hop).
    states = np.zeros((8, 7))
    states[:, 0] = [0.2, 0.2, 0.23, 0.2, 0.2, 0.202, 0.2, 0.2]
    states[:, 6] = [1, 1, 0, 1, 1, 0, 1, 1]
    assert count_liftoffs(states, SIM) == 1


def test_optimised_steps_only_ends_a_teachers_rollouts_at_its_horizon(tmp_path):
    """A teacher optimised over 25 of its 40 steps: with the option its rollouts (and bags) are 25 steps
    long, a teacher optimised over all of them keeps its length; off, every rollout is `steps` long."""
    from hopper_common.bag.rollout import read_rollout_bag
    from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT
    from hopper_learning.distill.teacher_bags import DistillRolloutConfig, plan_rollouts, record_distill_rollouts
    from hopper_learning.tvlg import pd_hold_policy, save_npz

    teachers = {}
    for i, horizon in ((1, "25"), (2, "40")):
        policy = pd_hold_policy(np.zeros(7) + [0.3, 0, 0.8, 0, 1.6, 0, 0], 40, kp=1.0, kd=0.02, sigma=0.0,
                                joint_indices=((PHI_H, PHI_H_DOT), (PHI_K, PHI_K_DOT)), robot="real")
        policy.metadata["horizon"] = horizon  # what the optimiser writes: the horizon of its last iteration
        teachers[i] = save_npz(policy, tmp_path / f"x0{i}.npz")
    small = dict(gamma_stop=0.01, gamma_step=0.01, rollouts_per_level=1, steps=35, workers=1, robot="real")
    off = plan_rollouts(teachers, tmp_path / "off", DistillRolloutConfig.from_mapping(small))
    on = DistillRolloutConfig.from_mapping({**small, "optimised_steps_only": True})
    assert {t.steps for t in off} == {35}
    assert {(t.x0_index, t.steps) for t in plan_rollouts(teachers, tmp_path / "on", on)} == {(1, 25), (2, 35)}
    summary = record_distill_rollouts(teachers, tmp_path / "on", on)
    lengths = {p.name[:3]: len(read_rollout_bag(p).commands) for p in (tmp_path / "on" / "bags").iterdir()}
    assert set(lengths.items()) == {("x01", 25), ("x02", 35)}, (lengths, summary)
