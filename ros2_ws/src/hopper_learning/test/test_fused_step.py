"""The fused (compiled) training step against the eager reference, and the fallback without a compiler."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from hopper_learning.distill import fused_step
from hopper_learning.distill.data import DistillDataset
from hopper_learning.distill.ensemble import NetEnsemble
from hopper_learning.distill.fused_step import EagerStep, FusedStep, compiler_missing, training_step
from hopper_learning.distill.networks import FeedbackNet, TorqueNet
from hopper_learning.distill.train_config import NetTraining, TrainConfig
from hopper_learning.distill.training import train_net

needs_compiler = pytest.mark.skipif(compiler_missing() is not None, reason="no C++ compiler for torch.compile")


def _ensemble(net_cls: type, dtype: torch.dtype, frozen: tuple[int, ...] = ()) -> NetEnsemble:
    nets = []
    for seed in range(3):
        torch.manual_seed(seed)
        nets.append(net_cls((10, 10, 10), "elu", dtype))
    rng = np.random.default_rng(1)
    nets[0].set_normalization(rng.normal(loc=1.0, scale=2.0, size=(100, 7)))
    for net in nets[1:]:
        net.load_state_dict({**net.state_dict(), "input_mean": nets[0].input_mean, "input_std": nets[0].input_std})
    return NetEnsemble(nets, frozen_inputs=frozen)


def _batch(net_cls: type, dtype: torch.dtype, bound: float, samples: int = 96) -> torch.Tensor:
    """(E, F, M) with a quarter of the torque labels on +-bound, as the clipped iLQR means are."""
    rng = np.random.default_rng(2)
    features = 7 + (2 if net_cls is TorqueNet else 23)
    batch = rng.normal(size=(3, features, samples))
    torque = batch[:, 7:9]
    batch[:, 7:9] = np.where(np.abs(torque) > 1.15, np.sign(torque) * bound, torque)
    return torch.as_tensor(batch, dtype=dtype)


@needs_compiler
@pytest.mark.parametrize(("net_cls", "x_hat_loss", "anchor", "bound", "frozen", "dtype"), [
    (FeedbackNet, "gain_weighted", 0.3, 0.8, (2,), torch.float64),  # the stack's losses, an ignored input
    (FeedbackNet, "raw", 0.0, None, (), torch.float64),  # the paper's
    (TorqueNet, "raw", 0.0, 0.8, (), torch.float32),  # what the pipeline trains in
])
def test_one_fused_step_is_the_eager_step_from_the_same_state(net_cls, x_hat_loss, anchor, bound, frozen, dtype) -> None:
    batch = _batch(net_cls, dtype, bound or 0.8)
    after = {}
    for name, cls in (("eager", EagerStep), ("fused", FusedStep)):
        ensemble = _ensemble(net_cls, dtype, frozen)
        optimizer = torch.optim.Adam(ensemble.parameters(), lr=1e-2, fused=True)
        step = cls(ensemble, optimizer, x_hat_loss=x_hat_loss, anchor=anchor, bound=bound)
        losses = [step(batch) for _ in range(2)]  # Adam's first step, then one on its moments
        after[name] = (losses, ensemble.flat.detach().clone())
    tolerance = {"rtol": 1e-10, "atol": 1e-12} if dtype == torch.float64 else {"rtol": 1e-5, "atol": 1e-6}
    for eager, fused in zip(after["eager"][0], after["fused"][0]):
        torch.testing.assert_close(fused, eager, **tolerance)
    torch.testing.assert_close(after["fused"][1], after["eager"][1], **tolerance)
    assert not torch.equal(after["fused"][1], _ensemble(net_cls, dtype, frozen).flat.detach())  # it did step
    if frozen:
        first_layer = after["fused"][1][:3 * 10 * 7].view(3, 10, 7)
        assert torch.all(first_layer[..., list(frozen)] == _ensemble(net_cls, dtype, frozen).flat.detach()[:210].view(
            3, 10, 7)[..., list(frozen)])


def _data(samples: int = 600) -> DistillDataset:
    rng = np.random.default_rng(3)
    x = rng.normal(size=(samples, 7))
    return DistillDataset(states=x, g=np.tanh(x[:, :2]), k=rng.normal(size=(samples, 2)), K=rng.normal(size=(samples, 2, 7)),
                          x_hat=rng.normal(size=(samples, 7)), rollout=np.repeat(np.arange(6), samples // 6),
                          sources=tuple(f"r{i}" for i in range(6)))


def _config(step: str) -> TrainConfig:
    schedule = NetTraining(1e-2, 30, 64, 1)
    return TrainConfig(step=step, torque_net=schedule, feedback_net=schedule, eval_every=10, max_noise_level=None,
                       saturated_labels="exact")


def test_without_a_compiler_fused_trains_with_the_eager_step_and_says_so(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))  # no g++ (nor anything else) to be found
    assert "no C++ compiler" in (compiler_missing() or "")
    ensemble = _ensemble(TorqueNet, torch.float32)
    step = training_step(ensemble, torch.optim.Adam(ensemble.parameters()), "fused", x_hat_loss="raw", anchor=0.0,
                         bound=None)
    assert isinstance(step, EagerStep)
    notice = capsys.readouterr().err.strip().splitlines()
    assert len(notice) == 1 and "no C++ compiler" in notice[0] and "eager reference step" in notice[0]
    data = _data()
    fallback = train_net("torque_net", data, None, _config("fused"), progress=False)
    assert "eager reference step" in capsys.readouterr().err
    reference = train_net("torque_net", data, None, _config("eager"), progress=False)
    for (name, a), b in zip(fallback.net.state_dict().items(), reference.net.state_dict().values()):
        assert torch.equal(a, b), name


@needs_compiler
def test_the_default_step_is_the_compiled_one_and_learns_what_eager_learns(capsys: pytest.CaptureFixture[str]) -> None:
    assert TrainConfig().step == "fused"
    ensemble = _ensemble(TorqueNet, torch.float32)
    step = training_step(ensemble, torch.optim.Adam(ensemble.parameters()), "fused", x_hat_loss="raw", anchor=0.0,
                         bound=None)
    assert isinstance(step, FusedStep) and step.compiled
    data = _data()
    config = replace(_config("fused"), dtype="float64")
    fused, eager = (train_net("torque_net", data, None, replace(config, step=s), progress=False) for s in ("fused", "eager"))
    assert capsys.readouterr().err.count("hopper_learning:") == 0  # no fallback notice
    assert fused.history.train_loss[-1] < 0.5 * fused.history.train_loss[0]
    np.testing.assert_allclose(fused.history.train_loss, eager.history.train_loss, rtol=1e-9)


def test_an_unknown_step_is_refused() -> None:
    with pytest.raises(ValueError, match="step 'jit' is not one of"):
        TrainConfig(step="jit")
    ensemble = _ensemble(TorqueNet, torch.float32)
    with pytest.raises(ValueError, match="step 'jit' is not one of"):
        fused_step.training_step(ensemble, torch.optim.Adam(ensemble.parameters()), "jit", x_hat_loss="raw",
                                 anchor=0.0, bound=None)
