"""The two network policies of paper Section IV, in torch, with their losses and exports.

- :class:`TorqueNet`: x -> g_torque(x) in R^2 (three hidden layers of 10 ELUs).
- :class:`FeedbackNet`: x -> three hidden layers of 10 ELUs -> linear heads k(x) in R^2,
  K(x) in R^{2x7}, x_hat(x) in R^7; the action is g_fb = k + K (x - x_hat).

Both normalize their input with a mean and std held as buffers, so the normalization travels with
the weights. Losses are ``eq:loss_nn_feedback``. A trained net exports to the stack's policy file
(:func:`export_policy_file`, read by ``hopper_common.policy.file.load_policy`` and run in numpy by
the controller) and to TorchScript (:func:`export_torchscript`) for users who want torch.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch
from torch import Tensor, nn

from hopper_common.policy.file import save_policy
from hopper_common.policy.networks import FeedbackNetPolicy, MlpPolicy, TorqueNetPolicy
from hopper_common.robot import robot_parameters
from hopper_common.state import ACTION_DIM, STATE_DIM

# The paper's three hidden layers of 10 (config/train.yaml). 32 wide fit the teachers better (0.96 of their
# PHVS on the median seed against 0.91) but generalise worse: more falls after floor drops and shorter
# marathons (docs/learning.md), so the paper's width stays the default.
DEFAULT_HIDDEN = (10, 10, 10)
ACTIVATION_MODULES = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}
# Inputs whose spread in the data is below this are left unscaled (e.g. a contact flag that never
# changes): dividing by a near-zero std would blow up any later deviation.
MIN_INPUT_STD = 1e-6


def _trunk(hidden: Sequence[int], activation: str) -> nn.Sequential:
    if activation not in ACTIVATION_MODULES:
        raise ValueError(f"activation {activation!r} is not one of {sorted(ACTIVATION_MODULES)}")
    if not hidden or any(int(h) <= 0 for h in hidden):
        raise ValueError(f"hidden layer sizes must be positive, got {list(hidden)}")
    layers: list[nn.Module] = []
    fan_in = STATE_DIM
    for width in hidden:
        layers += [nn.Linear(fan_in, int(width)), ACTIVATION_MODULES[activation]()]
        fan_in = int(width)
    return nn.Sequential(*layers)


class _NormalizedNet(nn.Module):
    def __init__(self, hidden: Sequence[int], activation: str, dtype: torch.dtype) -> None:
        super().__init__()
        self.activation = activation
        self.hidden_sizes = [int(h) for h in hidden]
        self.action_dim = ACTION_DIM  # attributes, not globals: TorchScript cannot read module globals
        self.state_dim = STATE_DIM
        self.register_buffer("input_mean", torch.zeros(STATE_DIM, dtype=dtype))
        self.register_buffer("input_std", torch.ones(STATE_DIM, dtype=dtype))
        self.trunk = _trunk(hidden, activation)

    def set_normalization(self, states: Any) -> None:
        """Set the input mean/std from training states (N, 7)."""
        x = torch.as_tensor(np.asarray(states), dtype=self.input_mean.dtype)
        if x.ndim != 2 or x.shape[1] != STATE_DIM or x.shape[0] < 1:
            raise ValueError(f"states have shape {tuple(x.shape)}, expected (N, {STATE_DIM})")
        std = x.std(dim=0, unbiased=False)
        with torch.no_grad():
            self.input_mean.copy_(x.mean(dim=0))
            self.input_std.copy_(torch.where(std < MIN_INPUT_STD, torch.ones_like(std), std))

    def features(self, x: Tensor) -> Tensor:
        return self.trunk((x - self.input_mean) / self.input_std)


class TorqueNet(_NormalizedNet):
    """x -> u (Section IV, "torque neural network policy")."""

    kind = "torque_net"

    def __init__(self, hidden: Sequence[int] = DEFAULT_HIDDEN, activation: str = "elu",
                 dtype: torch.dtype = torch.float64) -> None:
        super().__init__(hidden, activation, dtype)
        self.out = nn.Linear(self.hidden_sizes[-1], ACTION_DIM)
        self.to(dtype)

    def forward(self, x: Tensor) -> Tensor:
        return self.out(self.features(x))

    @torch.jit.export
    def action(self, x: Tensor) -> Tensor:
        return self.forward(x)


class FeedbackNet(_NormalizedNet):
    """x -> (k, K, x_hat) (Section IV, "feedback neural network policy")."""

    kind = "feedback_net"

    def __init__(self, hidden: Sequence[int] = DEFAULT_HIDDEN, activation: str = "elu",
                 dtype: torch.dtype = torch.float64) -> None:
        super().__init__(hidden, activation, dtype)
        width = self.hidden_sizes[-1]
        self.k_head = nn.Linear(width, ACTION_DIM)
        self.K_head = nn.Linear(width, ACTION_DIM * STATE_DIM)
        self.x_hat_head = nn.Linear(width, STATE_DIM)
        self.to(dtype)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        h = self.features(x)
        K = self.K_head(h).reshape(-1, self.action_dim, self.state_dim)
        return self.k_head(h), K, self.x_hat_head(h)

    @torch.jit.export
    def action(self, x: Tensor) -> Tensor:
        """g_fb = k(x) + K(x) (x - x_hat(x))."""
        k, K, x_hat = self.forward(x)
        return k + torch.bmm(K, (x - x_hat).unsqueeze(-1)).squeeze(-1)


# --------------------------------------------------------------------------------------------
# Losses (eq:loss_nn_feedback)
# --------------------------------------------------------------------------------------------


# How a torque label at the nominal limit is read (TrainConfig.saturated_labels):
# - "exact": as any other value, eq:loss_nn_feedback literally;
# - "bound": as the bound it is. The iLQR mean is clipped at +-L (Section II-C), so a label L says
#   "at least L": a prediction beyond it costs nothing, as the policy's output is held at L
#   (hopper_common.policy). Read exactly, the saturated push-off (15-20 % of the labels) is
#   averaged with its unsaturated neighbours: the seed-6 feedback net gave |k| 0.75 N m where its
#   labels were 1.17 (docs/learning.md).
SATURATED_LABELS = ("exact", "bound")


def beyond_bound(label: Tensor, excess: Tensor, bound: float) -> Tensor:
    """Where the label sits at +-``bound`` and ``excess`` = prediction - label points past it.
    Labels within 1e-9 relative of the bound count as on it."""
    edge = bound * (1.0 - 1e-9)
    return ((label >= edge) & (excess > 0)) | ((label <= -edge) & (excess < 0))


def bounded_error(label: Tensor, prediction: Tensor, bound: float | None) -> Tensor:
    """``label - prediction``, zero where the label sits at +-``bound`` and the prediction lies beyond
    it (``bound=None``: the plain difference; :func:`beyond_bound`)."""
    err = label - prediction
    if bound is None:
        return err
    return torch.where(beyond_bound(label, -err, bound), torch.zeros_like(err), err)


def torque_loss(net: TorqueNet, x: Tensor, g: Tensor, bound: float | None = None) -> Tensor:
    """L_torque = 1/M sum ||g - g_torque(x)||^2 (``bound``: :func:`bounded_error`)."""
    return torque_loss_of(net(x), g, bound)


def torque_loss_of(g_pred: Tensor, g: Tensor, bound: float | None = None) -> Tensor:
    """L_torque of predictions (..., M, 2): the mean over the sample axis, one value per leading index."""
    return (bounded_error(g, g_pred, bound) ** 2).sum(dim=-1).mean(dim=-1)


# How the x_hat term of L_feedback measures the error (TrainConfig.x_hat_loss):
# - "raw": ||x_hat - x_hat_fb||^2 in state units, eq:loss_nn_feedback literally. The iLQR nominal
#   x_hat carries joint rates of tens of rad/s, so their errors make ~95 % of the loss although the
#   iLQR gains on rates are ~0.01 N m s/rad and hardly move the action: the shared 10-neuron trunk
#   is spent on them, k and the position part of x_hat stay poor, and the distilled policy stands
#   still after one hop (measured on the paper-settings data: train.py module doc).
# - "gain_weighted": ||K (x_hat - x_hat_fb)||^2 with the iLQR gain K of the sample, the torque the
#   x_hat error causes through eq:ilqr_policy (x_hat reaches the action only through K). A
#   deviation from eq:loss_nn_feedback's unweighted norm; the raw term is still reported.
X_HAT_LOSSES = ("raw", "gain_weighted")


def feedback_losses(net: FeedbackNet, x: Tensor, k: Tensor, K: Tensor, x_hat: Tensor,
                    x_hat_loss: str = "raw", bound: float | None = None) -> dict[str, Tensor]:
    """The three terms of L_feedback (K compared as a flattened vector) and ``total``, the loss trained.

    ``x_hat`` is always the unweighted term of eq:loss_nn_feedback (what reports compare); with
    ``x_hat_loss="gain_weighted"`` (:data:`X_HAT_LOSSES`) ``x_hat_weighted`` is the term ``total`` uses.
    """
    return feedback_losses_of(net(x), k, K, x_hat, x_hat_loss, bound=bound)


def feedback_losses_of(prediction: tuple[Tensor, Tensor, Tensor], k: Tensor, K: Tensor, x_hat: Tensor,
                       x_hat_loss: str = "raw", anchor: float = 0.0, state_std: Tensor | None = None,
                       bound: float | None = None) -> dict[str, Tensor]:
    """:func:`feedback_losses` of predictions (k (..., M, 2), K (..., M, 2, 7), x_hat (..., M, 7)).

    Each term is the mean over the sample axis M, one value per leading index (an ensemble member).
    ``anchor`` > 0 adds ``anchor * ||(x_hat - x_hat_fb) / state_std||^2`` (``x_hat_anchored``) to the
    gain-weighted loss: the gains are ~0 on some states (the base height in flight), so the weighted
    term leaves x_hat there free to drift to unphysical values; the error in units of the states'
    spread (the input normalisation) anchors it without letting the joint rates dominate as in "raw".
    ``bound`` reads k labels at the torque limit as bounds (:func:`bounded_error`).
    """
    if x_hat_loss not in X_HAT_LOSSES:
        raise ValueError(f"x_hat_loss {x_hat_loss!r} is not one of {list(X_HAT_LOSSES)}")
    k_pred, K_pred, x_hat_pred = prediction
    x_hat_err = x_hat - x_hat_pred
    terms = {
        "k": (bounded_error(k, k_pred, bound) ** 2).sum(dim=-1).mean(dim=-1),
        "K": ((K - K_pred) ** 2).sum(dim=(-2, -1)).mean(dim=-1),
        "x_hat": (x_hat_err**2).sum(dim=-1).mean(dim=-1),
    }
    x_hat_term = terms["x_hat"]
    if x_hat_loss == "gain_weighted":
        torque_err = torch.einsum("...ij,...j->...i", K, x_hat_err)
        x_hat_term = terms["x_hat_weighted"] = (torque_err**2).sum(dim=-1).mean(dim=-1)
        if anchor > 0.0:
            if state_std is None:
                raise ValueError("an anchored x_hat loss needs the states' std")
            terms["x_hat_anchored"] = ((x_hat_err / state_std) ** 2).sum(dim=-1).mean(dim=-1)
            x_hat_term = x_hat_term + anchor * terms["x_hat_anchored"]
    terms["total"] = terms["k"] + terms["K"] + x_hat_term
    return terms


# --------------------------------------------------------------------------------------------
# Conversion and export
# --------------------------------------------------------------------------------------------


def _np(t: Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float64).numpy().copy()


def linear_layers(net: TorqueNet | FeedbackNet) -> tuple[list[nn.Linear], list[nn.Linear]]:
    """(hidden layers, output heads); the heads side by side form the last layer of the policy file,
    in its output layout: (k, K, x_hat) for the feedback net, (g,) for the torque net."""
    hidden = [m for m in net.trunk if isinstance(m, nn.Linear)]
    heads = [net.k_head, net.K_head, net.x_hat_head] if isinstance(net, FeedbackNet) else [net.out]
    return hidden, heads


def to_policy(net: TorqueNet | FeedbackNet, robot: str = "sim", torque_limit: float | None = None) -> MlpPolicy:
    """The numpy policy (hopper_common.policy) computing exactly what ``net`` computes."""
    hidden, heads = linear_layers(net)
    weights = [_np(m.weight) for m in hidden] + [np.concatenate([_np(h.weight) for h in heads])]
    biases = [_np(m.bias) for m in hidden] + [np.concatenate([_np(h.bias) for h in heads])]
    limit = robot_parameters(robot).nominal_torque_limit if torque_limit is None else torque_limit
    cls = FeedbackNetPolicy if isinstance(net, FeedbackNet) else TorqueNetPolicy
    return cls(weights, biases, _np(net.input_mean), _np(net.input_std), activation=net.activation,
               robot=robot, torque_limit=limit)


def from_policy(policy: MlpPolicy, dtype: torch.dtype = torch.float64) -> TorqueNet | FeedbackNet:
    """A torch net with the weights of a numpy network policy (e.g. loaded from a file)."""
    hidden = policy.layer_sizes[1:-1]
    net: TorqueNet | FeedbackNet
    net = FeedbackNet(hidden, policy.activation, dtype) if isinstance(policy, FeedbackNetPolicy) \
        else TorqueNet(hidden, policy.activation, dtype)
    hidden, heads = linear_layers(net)
    with torch.no_grad():
        for m, w, b in zip(hidden, policy.weights[:-1], policy.biases[:-1]):
            m.weight.copy_(torch.as_tensor(w))
            m.bias.copy_(torch.as_tensor(b))
        set_heads(heads, torch.as_tensor(policy.weights[-1]), torch.as_tensor(policy.biases[-1]))
        net.input_mean.copy_(torch.as_tensor(policy.input_mean))
        net.input_std.copy_(torch.as_tensor(policy.input_std))
    return net


@torch.no_grad()
def set_heads(heads: Sequence[nn.Linear], weight: Tensor, bias: Tensor) -> None:
    """Load the last layer (out, n) / (out,) into the heads, split in their order (:func:`linear_layers`)."""
    start = 0
    for head in heads:
        stop = start + head.out_features
        head.weight.copy_(weight[start:stop])
        head.bias.copy_(bias[start:stop])
        start = stop


def export_policy_file(
    net: TorqueNet | FeedbackNet,
    path: str | os.PathLike[str],
    *,
    robot: str = "sim",
    torque_limit: float | None = None,
    provenance: Mapping[str, Any] | None = None,
) -> Path:
    """Save ``net`` as a stack policy file (safetensors + JSON header)."""
    return save_policy(path, to_policy(net, robot, torque_limit), provenance)


def export_torchscript(net: TorqueNet | FeedbackNet, path: str | os.PathLike[str]) -> Path:
    """Save ``net`` as a TorchScript archive (``torch.jit.load`` runs it without this code).

    Its ``action`` is the net's raw mean; the policy file's numpy policy holds it at the file's
    ``torque_limit`` (``hopper_common.policy``), so a torch user clamps there to run the same policy.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # torch 2.13 flags torch.jit as deprecated; TorchScript archives remain loadable by
        # torch.jit.load and by libtorch, which is what users of this export want.
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.jit")
        scripted = torch.jit.script(net.eval())
    scripted.save(str(path))
    return path
