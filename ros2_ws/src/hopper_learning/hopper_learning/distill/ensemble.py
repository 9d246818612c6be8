"""Several networks of one kind trained side by side in one batched optimisation.

A distilled policy's closed-loop behaviour depends strongly on the training seed: on the
paper-settings data, feedback nets of four seeds reached 1 s PHVS 0.15-0.18 from x0^1 and one of
them (0.05) stood still after a hop, although their held-out losses differ by a few percent. The
regression loss does not see what decides hopping, so ``train.py`` trains E members with seeds
``seed .. seed + E - 1`` and ``selection.py`` keeps the one that hops best in the simulator.

Every member is exactly one network of its kind (:class:`~hopper_learning.distill.networks.TorqueNet` or
:class:`~hopper_learning.distill.networks.FeedbackNet`): it is initialised by that class under its own
seed, trained on its own minibatch stream, and handed back as an instance of that class
(:meth:`NetEnsemble.members`).

Why the training step is written out rather than left to autograd: the nets are so small (the
paper's 7-10-10-10: a step of 4 members x 1024 samples is ~12 MFLOP; 7-32-32-32 ~74)
that autograd, per-tensor Adam and sample-major matrices made the paper's step 6 ms on a 2-core
Xeon, ~25x the arithmetic. So

- activations are feature-major, (E, features, M): ``W @ h`` with the nn.Linear weight (out, in)
  is one fast ``baddbmm`` per layer (the sample-major ``h @ W.T`` of the same size is ~5x slower on
  CPU for these shapes);
- all weights and biases of all members live in one flat parameter, so Adam (torch's own) updates
  one tensor per step; it is element-wise, so one optimizer over the stack equals one per member;
- :meth:`NetEnsemble.loss_and_grad` computes the losses of eq:loss_nn_feedback and their exact
  gradients by backpropagation written out for this MLP (tested equal to autograd to 1e-12 in
  float64, and against a plain ``torch.optim.Adam`` training of the lone net).
"""

from __future__ import annotations

from typing import Callable, Sequence

import torch
from torch import Tensor, nn

from hopper_common.state import ACTION_DIM, STATE_DIM
from hopper_learning.distill.networks import X_HAT_LOSSES, FeedbackNet, TorqueNet, beyond_bound, linear_layers, set_heads

Net = TorqueNet | FeedbackNet
N_K = ACTION_DIM * STATE_DIM


def _elu(z: Tensor) -> Tensor:
    # max(z, exp(min(z, 0)) - 1) is ELU (e^z - 1 >= z everywhere), in vectorised CPU kernels: F.elu's
    # expm1 is not vectorised and torch.where is slow, together 2x the time. The difference to expm1
    # is float rounding near 0 (|error| < 1e-7 in float32).
    e = torch.clamp(z, max=0.0)
    e.exp_()
    e.sub_(1.0)
    return torch.maximum(z, e)


# activation, and its derivative written in terms of its output h (what the backward pass keeps)
ACTIVATIONS: dict[str, tuple[Callable[[Tensor], Tensor], Callable[[Tensor], Tensor]]] = {
    "elu": (_elu, lambda h: torch.clamp(h + 1.0, max=1.0)),  # z > 0: 1; z <= 0: exp(z) = h + 1
    "relu": (torch.relu, lambda h: (h > 0).to(h.dtype)),
    "tanh": (torch.tanh, lambda h: 1.0 - h * h),
}


class NetEnsemble(nn.Module):
    """E members of one class with one shared input normalization, run as one batched net."""

    def __init__(self, members: Sequence[Net], frozen_inputs: Sequence[int] = ()) -> None:
        """``frozen_inputs``: state indices whose first-layer weights get no gradient (a net that
        starts with them at 0 keeps ignoring those inputs: ``train_config.NetworkShape.ignored_inputs``)."""
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        if any(not 0 <= i < STATE_DIM for i in frozen_inputs):
            raise ValueError(f"frozen_inputs must be state indices 0..{STATE_DIM - 1}, got {list(frozen_inputs)}")
        self.frozen_inputs = torch.tensor(sorted(set(frozen_inputs)), dtype=torch.long)
        first = members[0]
        shape = (type(first), first.hidden_sizes, first.activation, first.input_mean.dtype)
        for m in members[1:]:
            if (type(m), m.hidden_sizes, m.activation, m.input_mean.dtype) != shape:
                raise ValueError("ensemble members must share class, hidden sizes, activation and dtype")
        if first.activation not in ACTIVATIONS:
            raise ValueError(f"activation {first.activation!r} is not one of {sorted(ACTIVATIONS)}")
        self.net_class = type(first)
        self.hidden_sizes = list(first.hidden_sizes)
        self.activation = first.activation
        self.register_buffer("input_mean", first.input_mean.clone())
        self.register_buffer("input_std", first.input_std.clone())
        self.num_hidden = len(self.hidden_sizes)
        self._size = len(members)
        pieces: list[Tensor] = []
        per_member = [linear_layers(m) for m in members]
        for layer in range(self.num_hidden):
            pieces.append(torch.stack([hidden[layer].weight.detach() for hidden, _ in per_member]))
            pieces.append(torch.stack([hidden[layer].bias.detach() for hidden, _ in per_member]).unsqueeze(-1))
        # The output layer: the heads side by side, in the policy file's order (k, K, x_hat).
        pieces.append(torch.stack([torch.cat([h.weight.detach() for h in heads]) for _, heads in per_member]))
        pieces.append(torch.stack([torch.cat([h.bias.detach() for h in heads]) for _, heads in per_member]).unsqueeze(-1))
        self._shapes = [tuple(p.shape) for p in pieces]
        self._sizes = [p.numel() for p in pieces]
        self.flat = nn.Parameter(torch.cat([p.reshape(-1) for p in pieces]))

    @property
    def size(self) -> int:
        return self._size

    def _split(self, flat: Tensor) -> list[Tensor]:
        """Views of ``flat`` as (W_1 (E, out, in), b_1 (E, out, 1), ..., W_out, b_out)."""
        return [piece.view(shape) for piece, shape in zip(torch.split(flat, self._sizes), self._shapes)]

    def _forward_fm(self, x_fm: Tensor) -> tuple[Tensor, list[Tensor]]:
        """Outputs (E, out, M) and every layer's input (E, n, M), for inputs x_fm (E, 7, M)."""
        act = ACTIVATIONS[self.activation][0]
        params = self._split(self.flat)
        h = (x_fm - self.input_mean[:, None]) / self.input_std[:, None]
        inputs = [h]
        for layer in range(self.num_hidden):
            h = act(torch.baddbmm(params[2 * layer + 1], params[2 * layer], h))
            inputs.append(h)
        return torch.baddbmm(params[-1], params[-2], h), inputs

    def raw(self, x: Tensor) -> Tensor:
        """Outputs (E, M, out) for inputs (E, M, 7): member e sees x[e]."""
        y, _ = self._forward_fm(x.transpose(-2, -1))
        return y.transpose(-2, -1)

    def forward(self, x: Tensor) -> Tensor | tuple[Tensor, Tensor, Tensor]:
        """Like the members' forward: g (E, M, 2), or (k, K (E, M, 2, 7), x_hat) for feedback nets."""
        y = self.raw(x)
        if self.net_class is TorqueNet:
            return y
        k, K, x_hat = y[..., :ACTION_DIM], y[..., ACTION_DIM:ACTION_DIM + N_K], y[..., ACTION_DIM + N_K:]
        return k, K.reshape(*K.shape[:-1], ACTION_DIM, STATE_DIM), x_hat

    @torch.no_grad()
    def loss_and_grad(self, batch: Tensor, x_hat_loss: str = "raw", anchor: float = 0.0,
                      bound: float | None = None) -> tuple[Tensor, Tensor]:
        """Each member's training loss (E,) and the gradient of their sum with respect to ``flat``.

        ``batch`` (E, F, M) is feature-major: the states x (7 rows) and then the labels, g (2) for
        the torque net or k (2), K (14, row-major 2 x 7), x_hat (7) for the feedback net. The losses
        are eq:loss_nn_feedback's (``networks.torque_loss_of`` / ``feedback_losses_of`` with
        ``x_hat_loss``, ``anchor`` (scaled by the input normalisation's std) and ``bound`` (torque
        labels at the limit read as bounds: ``networks.bounded_error``)); members share no
        parameter, so member e's slice of the gradient is that of its own loss.
        """
        if x_hat_loss not in X_HAT_LOSSES:
            raise ValueError(f"x_hat_loss {x_hat_loss!r} is not one of {list(X_HAT_LOSSES)}")
        m = batch.shape[-1]
        y, inputs = self._forward_fm(batch[:, :STATE_DIM])
        labels = batch[:, STATE_DIM:]
        if labels.shape[1] != y.shape[1]:
            raise ValueError(f"batch has {labels.shape[1]} label rows, the {self.net_class.__name__} has {y.shape[1]} outputs")
        err = y - labels
        if bound is not None:  # the torque rows (g, or k) come first in both layouts
            # networks.bounded_error's zeros, in place (y - l is exactly -(l - y) in IEEE arithmetic)
            torque = err[:, :ACTION_DIM]
            torque.masked_fill_(beyond_bound(labels[:, :ACTION_DIM], torque, bound), 0.0)
        if self.net_class is FeedbackNet and x_hat_loss == "gain_weighted":
            # x_hat term ||K (x_hat - x_hat_fb)||^2: its gradient reaches x_hat_fb through K^T.
            gains = labels[:, ACTION_DIM:ACTION_DIM + N_K].reshape(labels.shape[0], ACTION_DIM, STATE_DIM, m)
            torque_err = (gains * err[:, None, ACTION_DIM + N_K:]).sum(dim=2)
            head = err[:, :ACTION_DIM + N_K]
            per_sample = (head * head).sum(dim=1) + (torque_err * torque_err).sum(dim=1)
            d_x_hat = (gains * torque_err[:, :, None]).sum(dim=1)
            if anchor > 0.0:
                scaled = err[:, ACTION_DIM + N_K:] / self.input_std[:, None]
                per_sample = per_sample + anchor * (scaled * scaled).sum(dim=1)
                d_x_hat = d_x_hat + (anchor * scaled) / self.input_std[:, None]
            losses = per_sample.mean(dim=-1)
            # d_y = 2/m (head, d_x_hat), each part scaled straight into its rows (no cat, one pass less)
            d_y = torch.empty_like(err)
            torch.mul(head, 2.0 / m, out=d_y[:, :ACTION_DIM + N_K])
            torch.mul(d_x_hat, 2.0 / m, out=d_y[:, ACTION_DIM + N_K:])
        else:
            losses = (err * err).sum(dim=1).mean(dim=-1)
            d_y = err.mul_(2.0 / m)
        return losses, self._backward(d_y, inputs)

    def _backward(self, d_y: Tensor, inputs: list[Tensor]) -> Tensor:
        derivative = ACTIVATIONS[self.activation][1]
        params = self._split(self.flat)
        flat_grad = torch.empty_like(self.flat)
        grads = self._split(flat_grad)  # each layer's gradient is written straight into its place
        d_z = d_y
        for layer in range(self.num_hidden, -1, -1):
            h = inputs[layer]
            # (h d_z^T)^T, not d_z h^T: the same product, ~5x faster in CPU BLAS for these shapes
            grads[2 * layer].copy_(torch.bmm(h, d_z.transpose(-2, -1)).transpose(-2, -1))
            torch.sum(d_z, dim=-1, keepdim=True, out=grads[2 * layer + 1])
            if layer == 0 and len(self.frozen_inputs):
                grads[0].index_fill_(2, self.frozen_inputs, 0.0)
            if layer > 0:
                d_z = torch.bmm(params[2 * layer].transpose(-2, -1), d_z).mul_(derivative(h))
        return flat_grad

    @torch.no_grad()
    def members(self, dtype: torch.dtype | None = None) -> list[Net]:
        """Each member as a network of its own class (in ``dtype``, default the ensemble's)."""
        dtype = dtype or self.input_mean.dtype
        params = self._split(self.flat)
        out: list[Net] = []
        for e in range(self.size):
            net = self.net_class(self.hidden_sizes, self.activation, dtype)
            net.input_mean.copy_(self.input_mean)
            net.input_std.copy_(self.input_std)
            hidden, heads = linear_layers(net)
            for layer, lin in enumerate(hidden):
                lin.weight.copy_(params[2 * layer][e])
                lin.bias.copy_(params[2 * layer + 1][e, :, 0])
            set_heads(heads, params[-2][e], params[-1][e, :, 0])
            out.append(net.eval())
        return out
