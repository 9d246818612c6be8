"""Torque and feedback networks: layout, losses, exports, and numpy == torch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from hopper_common.policy.file import PolicyFileError, load_policy
from hopper_common.policy.networks import FeedbackNetPolicy, TorqueNetPolicy
from hopper_learning.distill.networks import (
    DEFAULT_HIDDEN,
    FeedbackNet,
    TorqueNet,
    bounded_error,
    export_policy_file,
    export_torchscript,
    feedback_losses,
    feedback_losses_of,
    from_policy,
    to_policy,
    torque_loss,
    torque_loss_of,
)


def _states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 7)) * np.array([0.1, 1.0, 0.5, 10.0, 0.7, 30.0, 1.0]) + np.array([0.2, 0, 1.0, 0, 1.8, 0, 0])
    x[:, 6] = rng.integers(0, 2, n)
    return x


def _net(cls, seed: int = 0):
    torch.manual_seed(seed)
    net = cls()
    net.set_normalization(_states(500, seed))
    with torch.no_grad():  # move away from the small default init so every path matters
        for p in net.parameters():
            p.mul_(3.0)
    return net


def test_shapes_parameters_and_structured_action() -> None:
    x = torch.as_tensor(_states(16))
    fb, tq = _net(FeedbackNet), _net(TorqueNet)
    k, K, x_hat = fb(x)
    assert k.shape == (16, 2) and K.shape == (16, 2, 7) and x_hat.shape == (16, 7)
    assert tq(x).shape == (16, 2)
    manual = k + torch.einsum("nij,nj->ni", K, x - x_hat)
    torch.testing.assert_close(fb.action(x), manual, rtol=0, atol=1e-12)
    w = DEFAULT_HIDDEN  # three hidden layers (the paper's: 10 wide)
    assert len(w) == 3
    trunk = (7 * w[0] + w[0]) + (w[0] * w[1] + w[1]) + (w[1] * w[2] + w[2])
    assert sum(p.numel() for p in tq.parameters()) == trunk + w[2] * 2 + 2
    assert sum(p.numel() for p in fb.parameters()) == trunk + w[2] * 23 + 23
    paper = FeedbackNet((10, 10, 10))
    assert sum(p.numel() for p in paper.parameters()) == (7 * 10 + 10) + 2 * (10 * 10 + 10) + 10 * 23 + 23
    assert {"input_mean", "input_std"} <= set(fb.state_dict())  # normalization travels with weights


def test_normalization_leaves_constant_inputs_unscaled() -> None:
    x = _states(100)
    x[:, 6] = 0.0  # a data set without contact
    net = TorqueNet()
    net.set_normalization(x)
    np.testing.assert_allclose(net.input_mean.numpy(), x.mean(axis=0))
    assert net.input_std[6].item() == 1.0
    np.testing.assert_allclose(net.input_std[:6].numpy(), x[:, :6].std(axis=0))


def test_losses_follow_eq_loss_nn_feedback() -> None:
    rng = np.random.default_rng(3)
    x = torch.as_tensor(_states(64))
    k, K, xh, g = (torch.as_tensor(rng.normal(size=s)) for s in [(64, 2), (64, 2, 7), (64, 7), (64, 2)])
    fb, tq = _net(FeedbackNet), _net(TorqueNet)
    with torch.no_grad():
        kp, Kp, xhp = (t.numpy() for t in fb(x))
        terms = feedback_losses(fb, x, k, K, xh)
        expected_K = np.mean(np.sum((K.numpy().reshape(64, 14) - Kp.reshape(64, 14)) ** 2, axis=1))
        assert terms["K"].item() == pytest.approx(expected_K, rel=1e-12)
        assert terms["k"].item() == pytest.approx(np.mean(np.sum((k.numpy() - kp) ** 2, axis=1)), rel=1e-12)
        assert terms["x_hat"].item() == pytest.approx(np.mean(np.sum((xh.numpy() - xhp) ** 2, axis=1)), rel=1e-12)
        assert terms["total"].item() == pytest.approx(terms["k"].item() + terms["K"].item() + terms["x_hat"].item())
        weighted = feedback_losses(fb, x, k, K, xh, x_hat_loss="gain_weighted")
        torque_err = np.einsum("nij,nj->ni", K.numpy(), xh.numpy() - xhp)  # what the x_hat error does to u
        assert weighted["x_hat_weighted"].item() == pytest.approx(np.mean(np.sum(torque_err**2, axis=1)), rel=1e-12)
        assert weighted["x_hat"].item() == pytest.approx(terms["x_hat"].item(), rel=1e-12)  # reported unweighted
        assert weighted["total"].item() == pytest.approx(
            terms["k"].item() + terms["K"].item() + weighted["x_hat_weighted"].item(), rel=1e-12)
        with pytest.raises(ValueError, match="x_hat_loss 'scaled' is not one of"):
            feedback_losses(fb, x, k, K, xh, x_hat_loss="scaled")
        expected_u = np.mean(np.sum((g.numpy() - tq(x).numpy()) ** 2, axis=1))
        assert torque_loss(tq, x, g).item() == pytest.approx(expected_u, rel=1e-12)


@pytest.mark.parametrize("cls", [FeedbackNet, TorqueNet])
def test_numpy_policy_matches_torch(cls, tmp_path: Path) -> None:
    net = _net(cls, seed=5)
    xs = _states(200, seed=9)
    with torch.no_grad():
        torch_u = net.action(torch.as_tensor(xs)).numpy()
        torch_out = net(torch.as_tensor(xs))
    file = export_policy_file(net, tmp_path / "net.policy.safetensors")
    for policy in (to_policy(net), load_policy(file)):
        assert isinstance(policy, FeedbackNetPolicy if cls is FeedbackNet else TorqueNetPolicy)
        batch = policy.outputs(xs)
        # the policy holds its mean at the file's torque limit; the torch net gives the raw mean
        held = np.clip(torch_u, -policy.torque_limit, policy.torque_limit)
        assert np.any(held != torch_u) and np.any(np.abs(torch_u) < policy.torque_limit)
        np.testing.assert_allclose(batch.u, held, rtol=0, atol=1e-6)
        assert np.max(np.abs(batch.u - held)) < 1e-10  # float64 end to end: far inside 1e-6
        single = np.array([policy.output(x).u for x in xs])
        np.testing.assert_allclose(single, held, rtol=0, atol=1e-10)
        if cls is FeedbackNet:
            np.testing.assert_allclose(batch.K, torch_out[1].numpy(), rtol=0, atol=1e-10)
            np.testing.assert_allclose(batch.x_desired, torch_out[2].numpy(), rtol=0, atol=1e-10)
    again = from_policy(load_policy(file))
    with torch.no_grad():
        np.testing.assert_array_equal(again.action(torch.as_tensor(xs)).numpy(), torch_u)


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_torchscript_export_runs_without_this_code(tmp_path: Path) -> None:
    for cls in (FeedbackNet, TorqueNet):
        net = _net(cls, seed=2)
        path = export_torchscript(net, tmp_path / f"{cls.__name__}.pt")
        scripted = torch.jit.load(str(path))
        x = torch.as_tensor(_states(10))
        with torch.no_grad():
            torch.testing.assert_close(scripted.action(x), net.action(x), rtol=0, atol=0)
            if cls is FeedbackNet:
                for a, b in zip(scripted(x), net(x)):
                    torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_exported_file_corrupted_or_truncated_is_rejected(tmp_path: Path) -> None:
    path = export_policy_file(_net(FeedbackNet), tmp_path / "fb.policy.safetensors", robot="real")
    assert load_policy(path).robot == "real"
    data = path.read_bytes()
    path.write_bytes(data[:-8])
    with pytest.raises(PolicyFileError, match="truncated or corrupted"):
        load_policy(path)
    flipped = bytearray(data)
    flipped[-3] ^= 0x10
    path.write_bytes(bytes(flipped))
    with pytest.raises(PolicyFileError, match=r"layer \d (weight|bias) does not match its sha256"):
        load_policy(path)
    with pytest.raises(ValueError, match=r"torque_limit 1.0 must be in \(0, 0.675\]"):
        export_policy_file(_net(TorqueNet), tmp_path / "tq.policy.safetensors", robot="real", torque_limit=1.0)


def test_a_label_at_the_torque_limit_is_a_bound_not_a_value() -> None:
    """saturated_labels: bound. The iLQR mean is clipped at the limit, so a label there means "at
    least the limit": a prediction beyond it costs nothing, one short of it costs as usual."""
    label = torch.tensor([[1.17, -1.17], [1.17, 0.5], [-1.17, 0.5]], dtype=torch.float64)
    prediction = torch.tensor([[1.5, -2.0], [1.0, 0.9], [-1.0, 0.1]], dtype=torch.float64)
    err = bounded_error(label, prediction, 1.17)
    expected = torch.tensor([[0.0, 0.0], [0.17, -0.4], [-0.17, 0.4]], dtype=torch.float64)
    torch.testing.assert_close(err, expected, rtol=0, atol=1e-12)
    torch.testing.assert_close(bounded_error(label, prediction, None), label - prediction)
    # the torque loss and the k term of the feedback loss read labels the same way
    assert torque_loss_of(prediction, label, 1.17).item() == pytest.approx((expected**2).sum().item() / 3)
    k_only = feedback_losses_of((prediction, torch.zeros(3, 2, 7, dtype=torch.float64), torch.zeros(3, 7, dtype=torch.float64)),
                                label, torch.zeros(3, 2, 7, dtype=torch.float64), torch.zeros(3, 7, dtype=torch.float64),
                                bound=1.17)
    assert k_only["k"].item() == pytest.approx((expected**2).sum().item() / 3)

