"""Distill rollout data into the torque and feedback networks (paper Section IV, "Training procedure").

Adam on stochastic minibatches (1024 samples drawn with replacement), lr 1e-4 for the torque net and
1e-3 for the feedback net, 20000 batches each (``config/train.yaml``), losses
``eq:loss_nn_feedback``. Whole rollouts are held out to report, per head, the held-out losses of k,
K and x_hat and the error of the resulting torque against the iLQR command g.

Beyond the paper (each one config key; why, and what was measured, is in docs/learning.md's
"Departures in the distillation"): ``members`` trains each network as an
ensemble of seeded members (``ensemble.py``) and writes the one that hops best in closed-loop
validation (``selection.py``); ``align_labels`` labels a state with its nearest nominal step
(``label_alignment.py``); ``max_noise_level`` (off: the paper's all levels) trains on the rollouts with gamma <= it;
``x_hat_loss: gain_weighted`` measures the x_hat term through the iLQR gains;
``saturated_labels: bound`` reads a torque label at the nominal limit as a bound. ``members: 1``,
``align_labels: null``, ``x_hat_loss: raw`` and ``saturated_labels: exact``
are the paper's recipe.

Command line (:mod:`hopper_learning.cli.train_policies`): ``train_policies --bags BAG_OR_DIR... --out DIR``
writes the two policy files (``*.policy.safetensors``), their TorchScript twins (``*.pt``), ``loss_curves.png`` and
``metrics.json`` into DIR.
"""

from __future__ import annotations

import json
import math
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch import Tensor
from tqdm import tqdm

from hopper_common.policy.file import make_provenance
from hopper_common.robot import robot_parameters
from hopper_common.state import ACTION_DIM, INITIAL_STATES, STATE_DIM, STATE_FIELDS
from hopper_learning.distill.dagger import member_rollouts
from hopper_learning.distill.data import DistillDataset, concatenate, restrict_noise, split_by_rollout
from hopper_learning.distill.ensemble import NetEnsemble
from hopper_learning.distill.fused_step import training_step
from hopper_learning.distill.label_alignment import align_labels, teacher_terms
from hopper_learning.distill.minibatches import Minibatches, TrainingTensors
from hopper_learning.distill.networks import (
    FeedbackNet,
    TorqueNet,
    export_policy_file,
    export_torchscript,
    feedback_losses_of,
    linear_layers,
    to_policy,
    torque_loss_of,
)
from hopper_learning.distill.selection import best, validate
from hopper_learning.distill.train_config import DTYPES, NetTraining, NetworkShape, TrainConfig
from hopper_learning.plots import plot_loss_curves

_H = STATE_FIELDS.index("h")

# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


@dataclass
class History:
    """Loss curves: training loss averaged over each evaluation window, held-out metrics at its end."""

    batches: list[int] = field(default_factory=list)
    train_loss: list[float] = field(default_factory=list)
    held_out: list[dict[str, float]] = field(default_factory=list)


@dataclass
class MemberResult:
    """One trained member: its seed, the float64 net, curves, metrics and (members > 1) validation."""

    seed: int
    net: TorqueNet | FeedbackNet
    history: History
    train_metrics: dict[str, float]
    held_out_metrics: dict[str, float] | None
    validation: dict[str, Any] | None = None


@dataclass
class TrainedNet:
    """The kept member (``net``, ``history``, metrics: those of ``members[chosen]``) and all members."""

    net: TorqueNet | FeedbackNet
    history: History
    train_metrics: dict[str, float]
    held_out_metrics: dict[str, float] | None
    members: list[MemberResult] = field(default_factory=list)
    chosen: int = 0


def _metrics(net: Any, t: TrainingTensors, x: Tensor, x_hat_loss: str, anchor: float = 0.0,
             bound: float | None = None) -> dict[str, Tensor]:
    """Metrics of a net (or, with x of shape (E, M, 7), an ensemble: one value per member)."""
    out: dict[str, Tensor] = {}
    prediction = net(x)
    net_class = net.net_class if isinstance(net, NetEnsemble) else type(net)
    if net_class is FeedbackNet:
        out.update({f"loss_{name}": v for name, v in feedback_losses_of(prediction, t.k, t.K, t.x_hat, x_hat_loss, anchor,
                                                                               net.input_std, bound).items()})
        out["loss"] = out.pop("loss_total")
        k, K, x_hat = prediction
        action = k + torch.einsum("...ij,...j->...i", K, x - x_hat)
    else:
        out["loss"] = torque_loss_of(prediction, t.g, bound)
        action = prediction
    if bound is not None:  # what the policy runs (hopper_common.policy.networks holds u at the limit)
        action = action.clamp(-bound, bound)
    err = action - t.g
    out["torque_rmse"] = torch.sqrt((err**2).mean(dim=(-2, -1)))
    out["torque_max_abs"] = err.abs().amax(dim=(-2, -1))
    return out


@torch.no_grad()
def evaluate(net: TorqueNet | FeedbackNet, data: DistillDataset, x_hat_loss: str = "raw",
             anchor: float = 0.0, bound: float | None = None) -> dict[str, float]:
    """Losses (per head for the feedback net) and torque errors of ``net`` against ``data``.

    ``loss`` is the loss trained (``x_hat_loss``, see ``networks.feedback_losses``); ``loss_x_hat``
    is always the unweighted term of eq:loss_nn_feedback.

    ``torque_rmse``/``torque_max_abs`` compare the net's action (g_torque, or k + K (x - x_hat) for
    the feedback net; with ``bound``, the saturated-label loss, held at the bound as the policy
    holds it) with the iLQR command g [N m].
    """
    t = TrainingTensors(data, net.input_mean.dtype)
    out = {name: float(v) for name, v in _metrics(net, t, t.x, x_hat_loss, anchor, bound).items()}
    out["samples"] = float(len(data))
    return out


@torch.no_grad()
def _evaluate_members(ensemble: NetEnsemble, t: TrainingTensors, samples: int, x_hat_loss: str,
                      anchor: float, bound: float | None) -> list[dict[str, float]]:
    values = _metrics(ensemble, t, t.x.expand(ensemble.size, *t.x.shape), x_hat_loss, anchor, bound)
    return [{**{name: float(v[e]) for name, v in values.items()}, "samples": float(samples)}
            for e in range(ensemble.size)]


def _repeated(samples: Tensor, data: DistillDataset, x0_repeats: tuple[int, int], steps: int | None = None) -> Tensor:
    """``samples`` (rows of ``data``, each rollout's rows consecutive from its start) with the rows of
    each rollout that starts at x0^i repeated ``x0_repeats[i - 1]`` times, only its first ``steps`` rows
    when given; the same tensor when every repeat is 1."""
    if all(r == 1 for r in x0_repeats):
        return samples
    _, first_rows, rollout_of_row = np.unique(data.rollout, return_index=True, return_inverse=True)
    per_rollout = np.ones(len(first_rows), dtype=np.int64)
    for index, repeats in enumerate(x0_repeats, start=1):
        starts_here = np.all(np.abs(data.states[first_rows] - INITIAL_STATES[index]) <= 1e-9, axis=1)
        per_rollout[starts_here] = repeats
    per_row = per_rollout[rollout_of_row]
    if steps is not None:
        step_of_row = np.arange(len(data)) - first_rows[rollout_of_row]
        per_row = np.where(step_of_row < steps, per_row, 1)
    return samples[torch.as_tensor(np.repeat(np.arange(len(data)), per_row))]


def train_net(
    kind: str,
    train: DistillDataset,
    held_out: DistillDataset | None,
    config: TrainConfig,
    *,
    progress: bool = True,
    grow: Callable[[list[Any], int], DistillDataset] | None = None,
    executor: Executor | None = None,
) -> TrainedNet:
    """Train the members of one network kind (``torque_net`` or ``feedback_net``) and keep the best.

    Member e is the net that ``seed + e`` alone would give: initialised under that seed, trained on
    minibatches drawn from a generator of that seed. With more than one member, the one with the
    best closed-loop validation score (``selection.validate``) is kept.

    ``grow`` (DAgger, ``dagger.py``): after each batch of ``config.dagger.round_starts``, it is given
    the members as policies and the round's index and returns the training set to go on with.

    ``executor`` (processes) validates the members side by side; the same reports as without.
    """
    if kind not in ("torque_net", "feedback_net"):
        raise ValueError(f"kind {kind!r} is not torque_net or feedback_net")
    if len(train) == 0:
        raise ValueError("the training set is empty")
    schedule: NetTraining = getattr(config, kind)
    bound = config.label_bound
    dtype = DTYPES[config.dtype]
    net_cls = FeedbackNet if kind == "feedback_net" else TorqueNet
    seeds = [config.seed + e for e in range(schedule.members)]
    ensemble = _initial_ensemble(net_cls, config.network, seeds, dtype, train)
    t = TrainingTensors(train, dtype)
    held = TrainingTensors(held_out, dtype) if held_out is not None else None
    # fused: one kernel for the one flat parameter (ensemble.py), the same update as the default
    optimizer = torch.optim.Adam(ensemble.parameters(), lr=schedule.learning_rate, fused=True)
    step_size = (torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=schedule.batches)
                 if schedule.learning_rate_schedule == "cosine" else None)
    shift = config.floor_shift_fraction * robot_parameters(config.robot).leg_length
    # the rows a floor shift moves: the state's h and, for the feedback net, the label x_hat_h
    # (features of TrainingTensors.samples: x, then k, K and x_hat)
    shifted_rows = [_H] + ([STATE_DIM + ACTION_DIM + ACTION_DIM * STATE_DIM + _H] if net_cls is FeedbackNet else [])
    table = _repeated(t.samples(net_cls), train, config.x0_repeats, config.x0_repeats_steps)
    minibatches = Minibatches(table, seeds, schedule.batch_size, shift, shifted_rows)
    histories = [History() for _ in seeds]
    window: list[Tensor] = []
    desc = kind if len(seeds) == 1 else f"{kind} x{len(seeds)}"
    rounds = dict(zip(config.dagger.round_starts(schedule.batches), range(config.dagger.rounds))) if grow else {}
    bar = tqdm(range(1, schedule.batches + 1), desc=desc, disable=not progress, leave=False, mininterval=0.5)
    step = training_step(ensemble, optimizer, config.step, x_hat_loss=config.x_hat_loss, anchor=config.x_hat_anchor,
                         bound=bound)
    for batch in bar:
        losses = step(minibatches.draw())
        if step_size is not None:
            step_size.step()
        window.append(losses)
        if batch % config.eval_every == 0 or batch == schedule.batches:
            means = torch.stack(window).mean(dim=0).tolist()
            window = []
            bad = [m for m in means if not math.isfinite(m)]
            if bad:
                raise FloatingPointError(f"{kind}: loss became {bad[0]} by batch {batch}")
            held_metrics = _evaluate_members(ensemble, held, len(held_out), config.x_hat_loss, config.x_hat_anchor,
                                             bound) if held else None
            _record(histories, batch, means, held_metrics)
            bar.set_postfix(loss=f"{min(means):.4g}")
        if batch in rounds and grow is not None:
            policies = [to_policy(net, config.robot, config.resolved_torque_limit)
                        for net in ensemble.members(torch.float64)]
            train = grow(policies, rounds[batch])
            t = TrainingTensors(train, dtype)
            minibatches.set_samples(_repeated(t.samples(net_cls), train, config.x0_repeats, config.x0_repeats_steps))
    members = [
        MemberResult(seed, net, histories[e], evaluate(net, train, config.x_hat_loss, config.x_hat_anchor, bound),
                     evaluate(net, held_out, config.x_hat_loss, config.x_hat_anchor, bound) if held_out is not None else None)
        for e, (seed, net) in enumerate(zip(seeds, ensemble.members(torch.float64)))
    ]
    return _kept(members, config, executor)


def _kept(members: list[MemberResult], config: TrainConfig, executor: Executor | None) -> TrainedNet:
    """The member that hops best in closed-loop validation (``selection.validate``); the only one if alone."""
    chosen = 0
    if len(members) > 1:
        policies = [to_policy(m.net, config.robot, config.resolved_torque_limit) for m in members]
        for m, report in zip(members, validate(policies, config.selection, config.seed, config.robot, executor)):
            m.validation = report
        chosen = best([m.validation for m in members])
    kept = members[chosen]
    return TrainedNet(kept.net, kept.history, kept.train_metrics, kept.held_out_metrics, members, chosen)


def _initial_ensemble(net_cls: type, network: NetworkShape, seeds: Sequence[int], dtype: torch.dtype,
                      train: DistillDataset) -> NetEnsemble:
    """Member e initialised under ``seeds[e]`` alone, its ignored inputs' weights zero, the input
    normalisation that of the training states."""
    initial = []
    ignored = network.ignored_indices
    for seed in seeds:
        torch.manual_seed(seed)
        net = net_cls(network.hidden, network.activation, dtype)
        with torch.no_grad():
            linear_layers(net)[0][0].weight[:, list(ignored)] = 0.0
        initial.append(net)
    initial[0].set_normalization(train.states)
    return NetEnsemble(initial, frozen_inputs=ignored)


def _record(histories: Sequence[History], batch: int, means: Sequence[float], held_metrics: Sequence[Any] | None) -> None:
    for e, h in enumerate(histories):
        h.batches.append(batch)
        h.train_loss.append(means[e])
        if held_metrics is not None:
            h.held_out.append(held_metrics[e])


class _DaggerData:
    """One network's DAgger data (``dagger.py``): the recorded rollouts plus its members' rollouts so far,
    labelled as the training set is (aligned, noise-restricted, the held-out rollouts left out)."""

    def __init__(self, recorded: DistillDataset, held_ids: Sequence[int], config: TrainConfig) -> None:
        self.data, self.held_ids, self.config = recorded, list(held_ids), config
        self.teachers = teacher_terms(recorded)
        self.added: list[int] = []

    def __call__(self, policies: list[Any], round_index: int) -> DistillDataset:
        c = self.config
        new = member_rollouts(policies, self.teachers, c.dagger, c.seed, round_index, c.robot)
        self.added.append(len(new))
        self.data = concatenate(self.data, new)
        labelled = align_labels(self.data, c.align_labels)[0] if c.align_labels is not None else self.data
        used = restrict_noise(labelled, c.max_noise_level)
        return used.select(~np.isin(used.rollout, self.held_ids))

    def summary(self) -> dict[str, Any]:
        return {"rounds": len(self.added), "samples_added": self.added, "teachers": len(self.teachers)}


@dataclass
class TrainReport:
    out_dir: Path
    files: dict[str, Path]
    metrics: dict[str, Any]


def train_policies(
    data: DistillDataset,
    config: TrainConfig,
    out_dir: str | Path,
    *,
    kinds: Sequence[str] = ("torque_net", "feedback_net"),
    progress: bool = True,
    executor: Executor | None = None,
) -> TrainReport:
    """Split by rollout, train each network, and write policy files, TorchScript, plot and metrics.

    ``executor``: processes that validate the members of a network side by side (``train_net``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    previous_threads = torch.get_num_threads()
    torch.set_num_threads(config.threads)
    try:
        # Aligned over every recorded rollout, then restricted: max_noise_level changes which
        # rollouts train, never their labels.
        recorded, alignment = data, None
        if config.align_labels is not None:
            data, alignment = align_labels(data, config.align_labels)
        used = restrict_noise(data, config.max_noise_level)
        train, held_out = split_by_rollout(used, config.holdout_fraction, np.random.default_rng(config.seed))
        held_ids = sorted(set(np.unique(held_out.rollout).tolist())) if held_out is not None else []
        growers = {kind: _DaggerData(recorded, held_ids, config) for kind in kinds} if config.dagger.rounds else {}
        results = {kind: train_net(kind, train, held_out, config, progress=progress, grow=growers.get(kind),
                                   executor=executor)
                   for kind in kinds}
    finally:
        torch.set_num_threads(previous_threads)

    metrics: dict[str, Any] = {
        "samples": {"train": len(train), "held_out": len(held_out) if held_out is not None else 0},
        "rollouts": {"train": train.num_rollouts, "held_out": len(held_ids)},
        "held_out_sources": [data.sources[i] for i in held_ids],
        "max_noise_level": config.max_noise_level,
        "label_alignment": alignment.to_dict() if alignment is not None else None,
        "warnings": list(data.warnings),
    }
    bags = [data.sources[i] for i in np.unique(used.rollout) if Path(data.sources[i]).exists()]
    files: dict[str, Path] = {}
    for kind, result in results.items():
        metrics[kind] = {"train": result.train_metrics, "held_out": result.held_out_metrics,
                         "chosen_member": result.chosen, "chosen_seed": result.members[result.chosen].seed,
                         "dagger": growers[kind].summary() if kind in growers else None,
                         "members": [{"seed": m.seed, "held_out": m.held_out_metrics, "validation": m.validation}
                                     for m in result.members]}
        provenance = make_provenance(
            config.to_dict(), bags, trained_by="hopper_learning.train", kind=kind,
            metrics=metrics[kind], held_out_sources=metrics["held_out_sources"],
        )
        files[kind] = export_policy_file(result.net, out / f"{kind}.policy.safetensors", robot=config.robot,
                                         torque_limit=config.resolved_torque_limit, provenance=provenance)
        files[f"{kind}_torchscript"] = export_torchscript(result.net, out / f"{kind}.pt")
    files["loss_curves"] = plot_loss_curves(results, out / "loss_curves.png")
    metrics["history"] = {kind: asdict(r.history) for kind, r in results.items()}
    metrics_path = out / "metrics.json"
    metrics_path.write_text(json.dumps(metrics, indent=2))
    files["metrics"] = metrics_path
    return TrainReport(out, files, metrics)


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------
