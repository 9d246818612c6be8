"""Distillation: data from real rollout bags, training that learns, files that load."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from hopper_common.bag.rollout import write_rollout_bag
from hopper_common.policy.file import bag_sha256, load_policy, read_policy_file
from hopper_common.policy.networks import FeedbackNetPolicy, TorqueNetPolicy
from hopper_common.state import X0_1, X0_2
from hopper_learning.cli.train_policies import main
from hopper_learning.distill.data import (
    DistillDataError,
    DistillDataset,
    dataset_from_bags,
    restrict_noise,
    split_by_rollout,
)
from hopper_learning.distill.ensemble import NetEnsemble
from hopper_learning.distill.minibatches import Minibatches
from hopper_learning.distill.networks import FeedbackNet, TorqueNet, feedback_losses_of, to_policy, torque_loss_of
from hopper_learning.distill.selection import SelectionConfig
from hopper_learning.distill.train_config import NetTraining, NetworkShape, TrainConfig, load_train_config
from hopper_learning.distill.training import (
    evaluate,
    train_net,
    train_policies,
)


def _linear_dataset(rollouts: int = 10, per_rollout: int = 200, seed: int = 0):
    """States from several rollouts all answered by one constant linear policy k0 + K0 (x - x0)."""
    rng = np.random.default_rng(seed)
    m = rollouts * per_rollout
    x = rng.normal(size=(m, 7))
    x[:, 6] = rng.integers(0, 2, m)
    k0, K0, x0 = np.array([0.3, -0.2]), rng.normal(scale=0.5, size=(2, 7)), rng.normal(size=7)
    data = DistillDataset(
        states=x, g=k0 + (x - x0) @ K0.T, k=np.tile(k0, (m, 1)), K=np.tile(K0, (m, 1, 1)),
        x_hat=np.tile(x0, (m, 1)), rollout=np.repeat(np.arange(rollouts), per_rollout),
        sources=tuple(f"rollout{i}" for i in range(rollouts)),
    )
    return data, (k0, K0, x0)


def _quick(batches: int, lr: float = 3e-2, batch_size: int = 256, members: int = 1, **kw) -> TrainConfig:
    kw.setdefault("max_noise_level", None)  # the synthetic data sets have no noise levels
    kw.setdefault("saturated_labels", "exact")  # and their labels are not clipped at the torque limit
    return TrainConfig(torque_net=NetTraining(lr, batches, batch_size, members),
                       feedback_net=NetTraining(lr, batches, batch_size, members), eval_every=50, **kw)


def _write_rollouts(root: Path, n: int, steps: int = 40, seed: int = 0) -> list[Path]:
    rng = np.random.default_rng(seed)
    paths = []
    for i in range(n):
        x = rng.normal(size=(steps + 1, 7))
        x[:, 6] = rng.integers(0, 2, steps + 1)
        terms = dict(k=rng.normal(size=(steps, 2)), K=rng.normal(size=(steps, 2, 7)),
                     x_desired=rng.normal(size=(steps, 7)))
        u = terms["k"] + rng.normal(scale=0.1, size=(steps, 2))  # applied: noisy
        stamps = np.arange(steps + 1, dtype=np.int64) * 10_000_000
        paths.append(write_rollout_bag(root / f"r{i:02d}", x, u, stamps, policy_terms=terms, policy_name="tvlg"))
    return paths


# ------------------------------------------------------------------------------------------
# Data
# ------------------------------------------------------------------------------------------


def test_dataset_from_bags_holds_every_commanded_state_with_g(tmp_path: Path) -> None:
    paths = _write_rollouts(tmp_path, 3)
    data = dataset_from_bags(paths)
    assert len(data) == 3 * 40 and data.num_rollouts == 3
    assert data.sources == tuple(str(p) for p in paths)
    np.testing.assert_array_equal(np.bincount(data.rollout), [40, 40, 40])
    i = 45  # rollout 1, step 5
    expected_g = data.k[i] + data.K[i] @ (data.states[i] - data.x_hat[i])
    np.testing.assert_allclose(data.g[i], expected_g, rtol=0, atol=1e-12)
    assert data.warnings == ()


def test_only_a_recorded_mean_that_is_not_g_held_at_the_torque_limit_is_warned_about(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    steps, limit = 60, 1.17
    x = rng.normal(size=(steps + 1, 7))
    x[:, 6] = rng.integers(0, 2, steps + 1)
    terms = dict(k=rng.normal(scale=1.5, size=(steps, 2)), K=rng.normal(scale=0.1, size=(steps, 2, 7)),
                 x_desired=rng.normal(size=(steps, 7)))
    g = terms["k"] + np.einsum("tij,tj->ti", terms["K"], x[:-1] - terms["x_desired"])
    assert (np.abs(g) > limit).any(axis=0).all()  # both joints saturate somewhere
    held = np.clip(g, -limit, limit)  # what the iLQR rollouts and policy_node record
    wrong_step = held.copy()
    t = int(np.flatnonzero(np.abs(g[:, 1]) < limit - 0.1)[0])
    wrong_step[t, 1] += 0.05  # a mean some other terms produced
    wrong_level = held.copy()
    wrong_level[np.abs(g[:, 0]) > limit, 0] *= 0.5  # "held" at two different magnitudes
    stamps = np.arange(steps + 1, dtype=np.int64) * 10_000_000
    bags = {name: write_rollout_bag(tmp_path / name, x, np.clip(u, -1.3, 1.3), stamps,
                                    policy_terms=terms | {"u_mean": u}, policy_name="tvlg")
            for name, u in (("held", held), ("unheld", g), ("wrong_step", wrong_step), ("wrong_level", wrong_level))}
    assert dataset_from_bags([bags["held"], bags["unheld"]]).warnings == ()
    (step_warning,) = dataset_from_bags([bags["wrong_step"]]).warnings
    assert "wrong_step: recorded u_mean differs from k + K (x - x_hat) by up to 0.05 N m" in step_warning
    (level_warning,) = dataset_from_bags([bags["wrong_level"]]).warnings
    assert "wrong_level: recorded u_mean differs" in level_warning


def test_rollouts_without_terms_are_refused(tmp_path: Path) -> None:
    x = np.zeros((3, 7))
    bag = write_rollout_bag(tmp_path / "plain", x, np.zeros((2, 2)), np.arange(3, dtype=np.int64))
    with pytest.raises(DistillDataError, match="plain: the rollout has no policy output"):
        dataset_from_bags([bag])


def test_training_data_can_be_restricted_to_the_low_noise_rollouts() -> None:
    data, _ = _linear_dataset(rollouts=6, per_rollout=10)
    with pytest.raises(DistillDataError, match=r"needs the noise level of every rollout, and 6 have none \(e.g. rollout0"):
        restrict_noise(data, 0.05)
    assert restrict_noise(data, None) is data
    leveled = replace(data, noise_levels=(0.0, 0.01, 0.05, 0.06, 0.2, 0.3))
    low = restrict_noise(leveled, 0.05)
    assert sorted(np.unique(low.rollout).tolist()) == [0, 1, 2] and len(low) == 30
    with pytest.raises(DistillDataError, match="no rollout has gamma <= 0.001"):
        restrict_noise(replace(leveled, noise_levels=(0.1,) * 6), 0.001)
    with pytest.raises(DistillDataError, match="2 noise levels for 6 sources"):
        replace(data, noise_levels=(0.0, 0.1))


def test_split_is_by_rollout() -> None:
    data, _ = _linear_dataset(rollouts=10)
    train, held = split_by_rollout(data, 0.2, np.random.default_rng(0))
    assert held is not None and held.num_rollouts == 2 and train.num_rollouts == 8
    assert not set(train.rollout.tolist()) & set(held.rollout.tolist())
    assert len(train) + len(held) == len(data)
    again, _ = split_by_rollout(data, 0.2, np.random.default_rng(0))
    np.testing.assert_array_equal(again.rollout, train.rollout)
    assert split_by_rollout(data, 0.0, np.random.default_rng(0))[1] is None
    with pytest.raises(DistillDataError, match="holdout_fraction"):
        split_by_rollout(data, 1.0, np.random.default_rng(0))


# ------------------------------------------------------------------------------------------
# Training
# ------------------------------------------------------------------------------------------


def test_feedback_net_recovers_a_constant_linear_policy() -> None:
    data, (k0, K0, x0) = _linear_dataset()
    result = train_net("feedback_net", data, None, _quick(1500, x_hat_loss="raw"), progress=False)
    with torch.no_grad():
        k, K, x_hat = (t.numpy() for t in result.net(torch.as_tensor(data.states)))
    # The heads are supervised directly, so k, K and x_hat are pinned individually (not just g).
    assert np.max(np.abs(k - k0)) < 0.02
    assert np.max(np.abs(K - K0)) < 0.03
    assert np.max(np.abs(x_hat - x0)) < 0.03
    assert result.train_metrics["torque_rmse"] < 0.01


def test_x0_repeats_weight_the_teachers_where_their_labels_disagree() -> None:
    """Two teachers answer the same states differently (+0.4 from x0^1, -0.4 from x0^2, as the
    time-varying teachers do where their trajectories cross): the time-invariant net learns the
    mean of its minibatches' labels, the midpoint unweighted and 1:3 toward x0^2 with [1, 3]."""
    rng = np.random.default_rng(3)
    per_rollout, rollouts = 100, 8
    x = np.tile(rng.normal(size=(per_rollout, 7)), (rollouts, 1))
    starts = [X0_1 if i % 2 == 0 else X0_2 for i in range(rollouts)]
    for i, start in enumerate(starts):
        x[i * per_rollout] = start
    label = np.repeat([0.4 if i % 2 == 0 else -0.4 for i in range(rollouts)], per_rollout)[:, None] * np.ones(2)
    m = len(x)
    data = DistillDataset(states=x, g=label, k=label, K=np.zeros((m, 2, 7)), x_hat=np.zeros((m, 7)),
                          rollout=np.repeat(np.arange(rollouts), per_rollout),
                          sources=tuple(f"rollout{i}" for i in range(rollouts)))
    shared = torch.as_tensor(x[1:per_rollout])  # the states both teachers visit
    for repeats, expected in (((1, 1), 0.0), ((1, 3), -0.2)):
        net = train_net("torque_net", data, None, _quick(800, lr=1e-2, x0_repeats=repeats), progress=False).net
        with torch.no_grad():
            assert float(net(shared).mean()) == pytest.approx(expected, abs=0.05), repeats


def test_x0_repeats_steps_repeat_only_the_start_of_the_weighted_teachers_rollouts() -> None:
    """``x0_repeats_steps: N``: of a rollout from x0^2 with ``x0_repeats: [1, 3]`` only its first N samples
    are three times in the minibatch table; x0^1's rollout and the rest of x0^2's once."""
    from hopper_learning.distill.training import _repeated

    per_rollout = 10
    x = np.zeros((2 * per_rollout, 7))
    x[:per_rollout] = X0_1
    x[per_rollout:] = X0_2
    m = len(x)
    data = DistillDataset(states=x, g=np.zeros((m, 2)), k=np.zeros((m, 2)), K=np.zeros((m, 2, 7)),
                          x_hat=np.zeros((m, 7)), rollout=np.repeat([0, 1], per_rollout), sources=("a", "b"))
    rows = torch.arange(2 * per_rollout)  # stand-ins for the samples: each row's index
    counts = np.bincount(_repeated(rows, data, (1, 3), steps=4).numpy(), minlength=m)
    np.testing.assert_array_equal(counts, [1] * per_rollout + [3] * 4 + [1] * (per_rollout - 4))
    whole = np.bincount(_repeated(rows, data, (1, 3)).numpy(), minlength=m)
    np.testing.assert_array_equal(whole, [1] * per_rollout + [3] * per_rollout)
    with pytest.raises(ValueError, match="x0_repeats_steps"):
        _quick(10, x0_repeats=(1, 3), x0_repeats_steps=0)


def test_ignored_inputs_give_nets_whose_output_does_not_depend_on_them(tmp_path: Path) -> None:
    # Labels that depend on h: a net that may not see h cannot follow them, and must not try.
    data, _ = _linear_dataset()
    config = _quick(300, members=2, network=NetworkShape(ignored_inputs=("h",)))
    for kind in ("feedback_net", "torque_net"):
        result = train_net(kind, data, None, config, progress=False)
        policy = to_policy(result.net)
        assert np.all(policy.weights[0][:, 0] == 0.0)  # every member's h column stayed exactly 0
        x = data.states[:50].copy()
        shifted = x.copy()
        shifted[:, 0] += np.linspace(-0.3, 0.3, 50)  # another floor height: h moves, nothing else
        # The network's outputs (torque net: u; feedback net: k, K, x_hat) ignore h. The feedback
        # law u = k + K (x - x_hat) still applies the gains to the measured h, as the paper's does.
        def terms(p, states):
            out = p.outputs(states)
            return out.u if kind == "torque_net" else np.concatenate([out.k, out.K.reshape(len(states), -1), out.x_desired], 1)
        assert np.array_equal(terms(policy, x), terms(policy, shifted))
        seen = to_policy(train_net(kind, data, None, _quick(300, members=2), progress=False).net)
        assert not np.array_equal(terms(seen, x), terms(seen, shifted))
    with pytest.raises(ValueError, match=r"network.ignored_inputs must name distinct state fields"):
        NetworkShape(ignored_inputs=("height",))
    yaml_file = tmp_path / "train.yaml"
    yaml_file.write_text("network: {ignored_inputs: [h]}\n")
    assert load_train_config(yaml_file).network.ignored_indices == (0,)


def test_floor_shift_augmentation_gives_a_feedback_law_that_moves_with_the_floor() -> None:
    # As in stance on the one recorded floor, h is fixed by the leg (here by phi_h) and the nominal
    # x_hat_h follows it. A floor and robot moved up together by d give the same motion about x_hat_h + d:
    # with the augmentation the net's x_hat_h follows h itself, and the law's torque ignores the shift.
    data, (k0, K0, x0) = _linear_dataset()
    rng = np.random.default_rng(1)
    states = data.states.copy()
    states[:, 0] = 0.5 * states[:, 2] + 0.01 * rng.normal(size=len(states))
    x_hat = np.tile(x0, (len(states), 1))
    x_hat[:, 0] = 0.5 * states[:, 2]
    K0[:, 0] = [1.0, -1.0]  # a law that pulls hard on h, so a shift it did not follow would show
    data = replace(data, states=states, x_hat=x_hat, g=k0 + np.einsum("nij,nj->ni", np.tile(K0, (len(states), 1, 1)),
                                                                      states - x_hat),
                   K=np.tile(K0, (len(states), 1, 1)))
    d = 0.1 * np.linspace(-1.0, 1.0, 50)  # within the 0.5 x leg length the net was shown
    x = states[:50].copy()
    shifted = x.copy()
    shifted[:, 0] += d
    outputs = {}
    for fraction in (0.0, 0.5):
        config = _quick(1500, x_hat_loss="raw", floor_shift_fraction=fraction)
        policy = to_policy(train_net("feedback_net", data, None, config, progress=False).net)
        outputs[fraction] = policy.outputs(x), policy.outputs(shifted)
    plain, augmented = outputs[0.0], outputs[0.5]
    assert np.max(np.abs(augmented[1].x_desired[:, 0] - augmented[0].x_desired[:, 0] - d)) < 0.03
    assert np.max(np.abs(augmented[1].u - augmented[0].u)) < 0.04
    # the recorded data alone let the net read x_hat_h off phi_h: its law pulls on the shift
    assert np.max(np.abs(plain[1].u - plain[0].u)) > 0.06
    with pytest.raises(ValueError, match=r"floor_shift_fraction must be in \[0, 1\]"):
        TrainConfig(floor_shift_fraction=-0.1)


def test_gain_weighted_x_hat_pins_what_the_gains_see_and_ignores_the_rest() -> None:
    data, (k0, K0, x0) = _linear_dataset()
    # Gains on the first two states only: x_hat[2:] never reaches the action, yet its target is
    # huge (like the iLQR nominal's joint rates); gain weighting must not chase it.
    K0 = np.zeros_like(K0)
    K0[0, 0], K0[1, 1] = 2.0, -1.5
    x0 = x0.copy()
    x0[2:] = 100.0
    m = len(data)
    data = replace(data, g=k0 + (data.states - x0) @ K0.T, K=np.tile(K0, (m, 1, 1)), x_hat=np.tile(x0, (m, 1)))
    weighted = train_net("feedback_net", data, None, _quick(1500, x_hat_anchor=0.0), progress=False)
    raw = train_net("feedback_net", data, None, _quick(1500, x_hat_loss="raw"), progress=False)
    assert weighted.train_metrics["torque_rmse"] < 0.02
    with torch.no_grad():
        x_hat = weighted.net(torch.as_tensor(data.states))[2].numpy()
    assert np.max(np.abs(x_hat[:, :2] - x0[:2])) < 0.03
    # The unweighted norm spends the same training on x_hat[2:] and leaves the action worse.
    assert raw.train_metrics["torque_rmse"] > 2 * weighted.train_metrics["torque_rmse"]
    assert raw.train_metrics["loss_x_hat"] < weighted.train_metrics["loss_x_hat"]


def test_anchored_x_hat_stays_at_its_target_where_the_gains_are_zero() -> None:
    data, (k0, K0, x0) = _linear_dataset()
    K0 = np.zeros_like(K0)
    K0[0, 0], K0[1, 1] = 2.0, -1.5  # x_hat[2:] is invisible to the gain-weighted term
    m = len(data)
    data = replace(data, g=k0 + (data.states - x0) @ K0.T, K=np.tile(K0, (m, 1, 1)), x_hat=np.tile(x0, (m, 1)))
    errors = {}
    for anchor in (0.0, 0.1):
        result = train_net("feedback_net", data, None, _quick(1500, x_hat_anchor=anchor), progress=False)
        assert result.train_metrics["torque_rmse"] < 0.03
        with torch.no_grad():
            x_hat = result.net(torch.as_tensor(data.states))[2].numpy()
        errors[anchor] = float(np.max(np.abs(x_hat[:, 2:] - x0[2:])))
        if anchor:
            assert result.train_metrics["loss"] == pytest.approx(
                result.train_metrics["loss_k"] + result.train_metrics["loss_K"]
                + result.train_metrics["loss_x_hat_weighted"] + anchor * result.train_metrics["loss_x_hat_anchored"])
    assert errors[0.1] < 0.1 < errors[0.0]


def test_losses_decrease_and_held_out_is_reported_per_head() -> None:
    data, _ = _linear_dataset(seed=1)
    rng = np.random.default_rng(2)
    data = replace(data, g=np.tanh(data.g) + 0.1 * np.sin(3 * data.states[:, :2]))  # nonlinear target
    train, held = split_by_rollout(data, 0.2, rng)
    for kind in ("torque_net", "feedback_net"):
        config = _quick(300, lr=1e-2)
        result = train_net(kind, train, held, config, progress=False)
        h = result.history
        assert h.batches[-1] == 300 and len(h.held_out) == len(h.batches) == 6
        assert h.train_loss[-1] < 0.5 * h.train_loss[0]
        assert h.held_out[-1]["loss"] < 0.5 * h.held_out[0]["loss"]
        if kind == "feedback_net":
            assert {"loss_k", "loss_K", "loss_x_hat", "torque_rmse"} <= set(h.held_out[-1])
        assert result.held_out_metrics == evaluate(result.net, held, config.x_hat_loss, config.x_hat_anchor)


def test_each_ensemble_member_is_the_net_its_seed_trains_alone() -> None:
    data, _ = _linear_dataset(seed=4)
    config = _quick(120, lr=1e-2, dtype="float64", selection=SelectionConfig(duration_s=0.1))
    for kind in ("feedback_net", "torque_net"):
        together = train_net(kind, data, None, replace(config, **{kind: replace(getattr(config, kind), members=3)}),
                             progress=False)
        assert [m.seed for m in together.members] == [0, 1, 2]
        alone = train_net(kind, data, None, replace(config, seed=2), progress=False)
        for (name, a), b in zip(alone.net.state_dict().items(), together.members[2].net.state_dict().values()):
            torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-10, msg=name)
        assert together.net is together.members[together.chosen].net


@pytest.mark.parametrize("activation", ["elu", "relu", "tanh"])
def test_ensemble_gradients_are_those_autograd_gives_the_paper_losses(activation: str) -> None:
    """The written-out backward pass (ensemble.py) against autograd on eq:loss_nn_feedback."""
    rng = np.random.default_rng(0)
    members, samples = 3, 64
    x = torch.as_tensor(rng.normal(size=(members, samples, 7)))
    labels = {"g": rng.normal(size=(members, samples, 2)), "k": rng.normal(size=(members, samples, 2)),
              "K": rng.normal(size=(members, samples, 2, 7)), "x_hat": rng.normal(scale=3.0, size=(members, samples, 7))}
    bound = 0.8  # a quarter of the torque labels sit on it (+-), as the clipped iLQR means do
    for name in ("g", "k"):
        labels[name] = np.where(np.abs(labels[name]) > 1.15, np.sign(labels[name]) * bound, labels[name])
    labels = {name: torch.as_tensor(v) for name, v in labels.items()}
    for net_cls, x_hat_loss, anchor, bound in (
            (TorqueNet, "raw", 0.0, None), (FeedbackNet, "raw", 0.0, None), (FeedbackNet, "gain_weighted", 0.0, None),
            (FeedbackNet, "gain_weighted", 0.3, None), (TorqueNet, "raw", 0.0, bound),
            (FeedbackNet, "gain_weighted", 0.3, bound)):
        nets = []
        for seed in range(members):
            torch.manual_seed(seed)
            nets.append(net_cls((10, 10, 10), activation, torch.float64))
        nets[0].set_normalization(rng.normal(loc=1.0, scale=2.0, size=(100, 7)))
        for net in nets[1:]:
            net.load_state_dict({**net.state_dict(), "input_mean": nets[0].input_mean, "input_std": nets[0].input_std})
        ensemble = NetEnsemble(nets)
        rows = [labels["g"]] if net_cls is TorqueNet else [labels["k"], labels["K"].flatten(-2), labels["x_hat"]]
        batch = torch.cat([x, *rows], dim=-1).transpose(1, 2).contiguous()
        losses, grad = ensemble.loss_and_grad(batch, x_hat_loss, anchor, bound)
        expected = []
        for e, net in enumerate(nets):
            if net_cls is TorqueNet:
                loss = torque_loss_of(net(x[e]), labels["g"][e], bound)
            else:
                loss = feedback_losses_of(net(x[e]), labels["k"][e], labels["K"][e], labels["x_hat"][e], x_hat_loss,
                                          anchor, net.input_std, bound)["total"]
            torch.testing.assert_close(losses[e], loss.detach(), rtol=1e-12, atol=0)
            names, params = zip(*net.named_parameters())
            expected.append(dict(zip(names, torch.autograd.grad(loss, params))))
        by_member = NetEnsemble([*nets])  # the gradient laid out as the ensemble's weights, read back per member
        by_member.flat.data.copy_(grad)
        for e, net in enumerate(by_member.members()):
            assert {name for name, _ in net.named_parameters()} == set(expected[e])
            for name, value in net.named_parameters():
                torch.testing.assert_close(value, expected[e][name], rtol=1e-10, atol=1e-12,
                                           msg=f"{net_cls.__name__} {x_hat_loss} {anchor} member {e} {name}")


@pytest.mark.parametrize("schedule", ["constant", "cosine"])
def test_a_lone_member_is_plain_torch_adam_on_its_seeded_minibatches(schedule: str) -> None:
    """train_net (written-out gradients, one fused Adam over the stack) == the textbook torch loop,
    with the step size held (the paper's) or annealed along a cosine to 0 over the batches."""
    data, _ = _linear_dataset(seed=5)
    config = replace(_quick(40, lr=1e-2, batch_size=128, dtype="float64"),
                                 torque_net=NetTraining(1e-2, 40, 128, 1, schedule),
                                 feedback_net=NetTraining(1e-2, 40, 128, 1, schedule))
    for kind, net_cls in (("feedback_net", FeedbackNet), ("torque_net", TorqueNet)):
        trained = train_net(kind, data, None, config, progress=False).net
        torch.manual_seed(config.seed)
        net = net_cls(config.network.hidden, config.network.activation, torch.float64)
        net.set_normalization(data.states)
        optimizer = torch.optim.Adam(net.parameters(), lr=1e-2)
        annealing = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=40)
        sampler = torch.Generator().manual_seed(config.seed)
        as_t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64))  # noqa: E731
        x, g, k, K, x_hat = (as_t(a) for a in (data.states, data.g, data.k, data.K, data.x_hat))
        for _ in range(40):
            idx = torch.randint(len(data), (128,), generator=sampler)
            if net_cls is TorqueNet:
                loss = torque_loss_of(net(x[idx]), g[idx])
            else:
                loss = feedback_losses_of(net(x[idx]), k[idx], K[idx], x_hat[idx], config.x_hat_loss,
                                          config.x_hat_anchor, net.input_std)["total"]
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            if schedule == "cosine":
                annealing.step()
        for (name, a), b in zip(net.state_dict().items(), trained.state_dict().values()):
            torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-11, msg=f"{kind} {name}")


@pytest.mark.parametrize("kind", ["feedback_net", "torque_net"])
def test_minibatches_gathered_by_rows_or_by_columns_train_the_same_members(
        kind: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The minibatch layout is chosen for speed by the samples' width; the members must not see it,
    floor shifts included (they are drawn from the members' generators between the indices)."""
    data, _ = _linear_dataset(rollouts=4, per_rollout=100)
    config = replace(_quick(30, members=3), floor_shift_fraction=0.25)
    trained = {}
    for name, threshold in (("rows", 0), ("columns", 10**6)):
        monkeypatch.setattr(Minibatches, "SAMPLE_MAJOR_ABOVE", threshold)
        trained[name] = train_net(kind, data, None, config, progress=False).members
    for by_rows, by_columns in zip(trained["rows"], trained["columns"]):
        for (name, a), b in zip(by_rows.net.state_dict().items(), by_columns.net.state_dict().values()):
            assert torch.equal(a, b), f"{kind} member {by_rows.seed} {name}"
        assert by_rows.history.train_loss == by_columns.history.train_loss


def test_training_is_seeded() -> None:
    data, _ = _linear_dataset(rollouts=4, per_rollout=100)
    a = train_net("torque_net", data, None, _quick(60), progress=False)
    b = train_net("torque_net", data, None, _quick(60), progress=False)
    c = train_net("torque_net", data, None, _quick(60, seed=1), progress=False)
    for (name, pa), pb in zip(a.net.state_dict().items(), b.net.state_dict().values()):
        assert torch.equal(pa, pb), name
    assert not torch.equal(a.net.out.weight, c.net.out.weight)


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_train_policies_writes_loadable_files_plot_and_metrics(tmp_path: Path) -> None:
    paths = _write_rollouts(tmp_path / "bags", 5)
    data = dataset_from_bags(paths)
    short = SelectionConfig(duration_s=0.2)  # the members of random data only need to be told apart
    report = train_policies(data, _quick(100, robot="sim", members=2, selection=short), tmp_path / "out",
                            progress=False)
    fb = load_policy(report.files["feedback_net"])
    tq = load_policy(report.files["torque_net"])
    assert isinstance(fb, FeedbackNetPolicy) and isinstance(tq, TorqueNetPolicy)
    prov = read_policy_file(report.files["feedback_net"]).provenance
    assert prov["config"]["feedback_net"]["batches"] == 100
    assert sorted(b["sha256"] for b in prov["training_bags"]) == sorted(bag_sha256(p) for p in paths)
    assert prov["held_out_sources"] == report.metrics["held_out_sources"] and len(prov["held_out_sources"]) == 1
    assert report.files["loss_curves"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    metrics = json.loads(report.files["metrics"].read_text())
    assert set(metrics["feedback_net"]["held_out"]) >= {"loss_k", "loss_K", "loss_x_hat", "torque_rmse"}
    assert metrics["rollouts"] == {"train": 4, "held_out": 1}
    # Five random rollouts share no step's labels: five time-indexed policies to align against.
    assert metrics["label_alignment"]["policies"] == 5 and metrics["label_alignment"]["ahead_steps"] == 15
    for kind in ("feedback_net", "torque_net"):
        members = metrics[kind]["members"]
        assert [m["seed"] for m in members] == [0, 1]
        scores = [m["validation"]["score"] for m in members]
        assert metrics[kind]["chosen_member"] == int(np.argmax(scores))
        assert prov["metrics"]["members"] == metrics["feedback_net"]["members"] or kind == "torque_net"
    scripted = torch.jit.load(str(report.files["feedback_net_torchscript"]))
    x = data.states[:5]
    terms = fb.outputs(x)  # the twin returns the raw mean; the numpy policy holds it within its torque limit
    raw = terms.k + np.einsum("nij,nj->ni", terms.K, x - terms.x_desired)
    np.testing.assert_allclose(scripted.action(torch.as_tensor(x)).detach().numpy(), raw, rtol=0, atol=1e-10)
    np.testing.assert_allclose(np.clip(raw, -fb.torque_limit, fb.torque_limit), terms.u, rtol=0, atol=1e-12)


def test_cli_trains_from_a_directory_of_bags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _write_rollouts(tmp_path / "bags", 3, steps=20)
    assert main(["--bags", str(tmp_path / "bags"), "--out", str(tmp_path / "out"), "--batches", "20",
                 "--max-noise-level", "0.2"]) == 2
    assert "max_noise_level 0.2 needs the noise level of every rollout" in capsys.readouterr().err
    assert main(["--bags", str(tmp_path / "bags"), "--out", str(tmp_path / "out"), "--batches", "20",
                 "--only", "torque_net", "--max-noise-level", "all"]) == 0
    assert "60 samples from 3 rollouts" in capsys.readouterr().out
    assert isinstance(load_policy(tmp_path / "out" / "torque_net.policy.safetensors"), TorqueNetPolicy)
    # A second run into the same folder is refused before anything is trained or written.
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "out").rglob("*")}
    assert main(["--bags", str(tmp_path / "bags"), "--out", str(tmp_path / "out"), "--batches", "20",
                 "--only", "feedback_net", "--max-noise-level", "all"]) == 2
    assert "exists and is not empty" in capsys.readouterr().err
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "out").rglob("*")} == before


def test_config_file_holds_the_paper_defaults(tmp_path: Path) -> None:
    config = load_train_config()
    assert config == TrainConfig()
    assert (config.torque_net.learning_rate, config.feedback_net.learning_rate) == (1e-4, 1e-3)
    assert config.torque_net.batches == config.feedback_net.batches == 20000
    assert config.feedback_net.batch_size == 1024 and config.network.hidden == (10, 10, 10)  # the paper's 7-10-10-10
    bad = tmp_path / "bad.yaml"
    bad.write_text("torque_net: {learning_rate: 1.0e-4, epochs: 3}\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['epochs'\]"):
        load_train_config(bad)
    bad.write_text("align_labels: {ahead_steps: 15, behind: 5}\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['behind'\]"):
        load_train_config(bad)
    bad.write_text("align_labels: null\n")
    assert load_train_config(bad).align_labels is None  # the paper's labels
