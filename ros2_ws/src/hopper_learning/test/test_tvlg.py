import numpy as np
import pytest

from hopper_common.policy.base import PolicyError
from hopper_common.policy.file import PolicyFileError
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, X0_1
from hopper_learning.tvlg import load_npz, pd_hold_policy, save_npz


def random_policy(rng, T=6):
    return TvlgPolicy(
        k=rng.normal(size=(T, 2)),
        K=rng.normal(size=(T, 2, 7)),
        x_hat=rng.normal(size=(T, 7)),
        sigma=np.broadcast_to(0.01 * np.eye(2), (T, 2, 2)).copy(),
        metadata={"x0": "1", "iteration": "3"},
    )


def test_mean_is_feedforward_plus_feedback():
    rng = np.random.default_rng(0)
    p = random_policy(rng)
    x = rng.normal(size=7)
    assert np.allclose(p.mean(2, x), p.k[2] + p.K[2] @ (x - p.x_hat[2]))
    assert np.allclose(p.act(2, x, None), p.mean(2, x))
    xs = rng.normal(size=(3, p.horizon, 7))
    assert np.allclose(p.means(xs)[1, 4], p.mean(4, xs[1, 4]))
    K, k0 = p.absolute_gains()
    assert np.allclose(K[4] @ x + k0[4], p.mean(4, x))


def test_act_samples_have_policy_covariance():
    rng = np.random.default_rng(1)
    p = random_policy(rng).with_sigma(np.broadcast_to(np.array([[0.04, 0.01], [0.01, 0.02]]), (6, 2, 2)))
    x = np.zeros(7)
    samples = np.array([p.act(0, x, rng) for _ in range(20000)])
    assert np.allclose(samples.mean(0), p.mean(0, x), atol=0.005)
    assert np.allclose(np.cov(samples.T), p.sigma[0], atol=0.002)


def test_save_load_roundtrip(tmp_path):
    p = random_policy(np.random.default_rng(2))
    path = save_npz(p, tmp_path / "policy.npz")
    q = load_npz(path)
    for name in ("k", "K", "x_hat", "sigma"):
        assert np.array_equal(getattr(p, name), getattr(q, name))
    assert q.metadata == p.metadata


def test_load_rejects_bad_files_with_named_problem(tmp_path):
    p = random_policy(np.random.default_rng(3))
    bad = tmp_path / "bad_shape.npz"
    np.savez(bad, format_version=np.array(1), k=p.k, K=p.K[:, :, :6], x_hat=p.x_hat, sigma=p.sigma)
    with pytest.raises(PolicyFileError, match=r"bad_shape.npz.*K has shape \(6, 2, 6\)"):
        load_npz(bad)
    missing = tmp_path / "missing.npz"
    np.savez(missing, format_version=np.array(1), k=p.k, K=p.K, x_hat=p.x_hat)
    with pytest.raises(PolicyFileError, match="missing array 'sigma'"):
        load_npz(missing)
    nan = tmp_path / "nan.npz"
    k = p.k.copy()
    k[3, 1] = np.nan
    np.savez(nan, format_version=np.array(1), k=k, K=p.K, x_hat=p.x_hat, sigma=p.sigma)
    with pytest.raises(PolicyFileError, match=r"k has a non-finite entry at index \(3, 1\)"):
        load_npz(nan)
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, format_version=np.array(1), k=np.array([{"a": 1}], dtype=object), K=p.K, x_hat=p.x_hat, sigma=p.sigma)
    with pytest.raises(PolicyFileError, match="pickled.npz"):
        load_npz(pickled)
    with pytest.raises(PolicyFileError, match="no such policy file"):
        load_npz(tmp_path / "absent.npz")
    with pytest.raises(PolicyError, match="not positive semi-definite"):
        TvlgPolicy(k=p.k, K=p.K, x_hat=p.x_hat, sigma=-p.sigma)


def test_pd_hold_policy_pulls_joints_to_target():
    p = pd_hold_policy(X0_1, 10, kp=2.0, kd=0.1, sigma=0.01, joint_indices=((PHI_H, PHI_H_DOT), (PHI_K, PHI_K_DOT)))
    x = X0_1.copy()
    assert np.allclose(p.mean(5, x), 0.0)
    x[PHI_H] += 0.1
    x[PHI_K_DOT] = 1.0
    assert np.allclose(p.mean(5, x), [-0.2, -0.1])
