"""The ensemble's training step (forward, written-out backward, Adam), op by op or as one compiled graph.

:class:`EagerStep`, :meth:`NetEnsemble.loss_and_grad <hopper_learning.distill.ensemble.NetEnsemble.loss_and_grad>`
with torch's fused Adam, is the reference (``TrainConfig.step: eager``). At these sizes (a 4-member
feedback-net step is ~12 MFLOP in ~60 tensor calls) torch's per-call overhead, not the arithmetic,
sets its time. :class:`FusedStep` (``step: fused``, the default) writes the same step as one pure
function compiled by ``torch.compile`` (inductor, C++ on the CPU): the normalisation, the
activations, the losses of eq:loss_nn_feedback and their gradients and Adam's update become nine
fused loops around the eleven batched matrix products, one Python call per step.

The nets are the reference's up to float rounding (the order of the sums differs), which Adam then
carries along: tested against the reference's steps from the same state, and judged on the seed sweep.

Compiling needs a C++ compiler (inductor's ``cpp.cxx``, ``g++`` here). The compiled code is cached
on disk between runs (inductor's FX graph cache under ``TORCHINDUCTOR_CACHE_DIR``, which
``scripts/env.sh`` sets to the checkout's ``.cache/torchinductor``): a cold compile takes tens of
seconds once, a warm one a few. Where no compiler is found, :func:`compiler_missing` says so and
the training runs the reference step with a one-line notice.
"""

from __future__ import annotations

import sys
from typing import Callable

import torch
from torch import Tensor
from torch.optim.adam import adam

from hopper_common.state import ACTION_DIM, STATE_DIM
from hopper_learning.distill.ensemble import N_K, NetEnsemble
from hopper_learning.distill.networks import FeedbackNet, beyond_bound

STEP_IMPLEMENTATIONS = ("fused", "eager")  # TrainConfig.step

# activation (compiled into one vectorised loop), and its derivative written in terms of its output h
_ACTIVATIONS: dict[str, tuple[Callable[[Tensor], Tensor], Callable[[Tensor], Tensor]]] = {
    "elu": (torch.nn.functional.elu, lambda h: torch.clamp(h + 1.0, max=1.0)),
    "relu": (torch.relu, lambda h: (h > 0).to(h.dtype)),
    "tanh": (torch.tanh, lambda h: 1.0 - h * h),
}


def compiler_missing() -> str | None:
    """Why ``torch.compile`` cannot build the step here (no C++ compiler), or None when it can."""
    try:
        from torch._inductor import cpp_builder

        cpp_builder.cpp_compiler_search.cache_clear()  # the compiler of this process's PATH now
        cpp_builder.get_cpp_compiler()
    except Exception as error:  # noqa: BLE001 - whatever the search raises means: no compiler
        return f"no C++ compiler for torch.compile ({str(error).splitlines()[0] if str(error) else type(error).__name__})"
    return None


class EagerStep:
    """The reference step: :meth:`NetEnsemble.loss_and_grad` and torch's fused Adam, op by op."""

    def __init__(self, ensemble: NetEnsemble, optimizer: torch.optim.Adam, *, x_hat_loss: str, anchor: float,
                 bound: float | None) -> None:
        self.ensemble, self.optimizer = ensemble, optimizer
        self.x_hat_loss, self.anchor, self.bound = x_hat_loss, anchor, bound

    def __call__(self, batch: Tensor) -> Tensor:
        """One Adam step on the members' minibatches ``batch`` (E, F, M); each member's loss (E,) before it."""
        losses, self.ensemble.flat.grad = self.ensemble.loss_and_grad(batch, self.x_hat_loss, self.anchor, self.bound)
        _adam_step(self.optimizer)
        return losses


def _adam_step(optimizer: torch.optim.Adam) -> None:
    """``optimizer.step()`` for the fused Adam of one parameter, through torch's functional Adam.

    The same kernel on the same state, so the same update bit for bit (``test_train.py``); it skips
    ``Optimizer.step``'s hooks and checks, ~70 us of the ~2.5 ms step of a feedback-net ensemble.
    The optimizer's first step makes its state; the learning rate is read from its group, where
    a learning-rate scheduler sets it."""
    group = optimizer.param_groups[0]
    (param,) = group["params"]
    state = optimizer.state.get(param)
    if not state:
        optimizer.step()
        return
    adam([param], [param.grad], [state["exp_avg"]], [state["exp_avg_sq"]], [], [state["step"]], fused=True,
         amsgrad=False, beta1=group["betas"][0], beta2=group["betas"][1], lr=group["lr"],
         weight_decay=group["weight_decay"], eps=group["eps"], maximize=False)



class FusedStep:
    """Adam steps of ``ensemble`` (its ``flat`` updated in place), compiled (``compile=False``: the
    same function run op by op, what a failed build falls back to).

    The learning rate is read from ``optimizer``'s group on every step (a scheduler sets it there);
    Adam's hyper-parameters are the group's, its moments and step count live here.
    """

    def __init__(self, ensemble: NetEnsemble, optimizer: torch.optim.Adam, *, x_hat_loss: str, anchor: float,
                 bound: float | None, compile: bool = True) -> None:
        self.ensemble, self.group = ensemble, optimizer.param_groups[0]
        if self.group["weight_decay"] or self.group["amsgrad"] or self.group["maximize"]:
            raise ValueError("the fused step implements Adam without weight decay, amsgrad or maximize")
        flat = ensemble.flat.detach()
        self.exp_avg, self.exp_avg_sq = torch.zeros_like(flat), torch.zeros_like(flat)
        # (1,), not 0-d: the compiled graph did not write an in-place change of a 0-d input back
        self.count = torch.zeros(1, dtype=flat.dtype)
        self.lr = torch.zeros(1, dtype=flat.dtype)
        self.frozen_mask = torch.ones(ensemble.size, 1, STATE_DIM, dtype=flat.dtype)
        self.frozen_mask[..., ensemble.frozen_inputs] = 0.0
        self._eager = _make_step(ensemble, x_hat_loss, anchor, bound)
        self._step = self._eager
        self.compiled, self._built = compile, False
        if compile:
            # Every ensemble's step is a closure of one code object, which dynamo caches per shape and
            # setting; a test session trains many of them, more than its default of 8 entries.
            torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
            self._step = torch.compile(self._eager, fullgraph=True, dynamic=False)

    @torch.no_grad()
    def __call__(self, batch: Tensor) -> Tensor:
        """One Adam step on the members' minibatches ``batch`` (E, F, M), ``loss_and_grad``'s layout;
        returns each member's loss (E,) before the step."""
        self.lr.fill_(self.group["lr"])
        beta1, beta2 = self.group["betas"]
        args = (self.ensemble.flat.detach(), self.exp_avg, self.exp_avg_sq, self.count, self.lr,
                self.ensemble.input_mean, self.ensemble.input_std, batch, self.frozen_mask, beta1, beta2,
                self.group["eps"])
        if self.compiled and not self._built:
            try:  # the first call compiles before it runs: a failed build leaves the state untouched
                losses = self._step(*args)
                self._built = True
                return losses
            except torch._dynamo.exc.BackendCompilerFailed as error:
                notice(f"torch.compile failed ({str(error).splitlines()[0]})", "the same step uncompiled")
                self._step, self.compiled = self._eager, False
        return self._step(*args)


def training_step(ensemble: NetEnsemble, optimizer: torch.optim.Adam, implementation: str, *, x_hat_loss: str,
                  anchor: float, bound: float | None) -> EagerStep | FusedStep:
    """The step ``TrainConfig.step`` asks for: ``fused`` (:class:`FusedStep`; where no C++ compiler
    is found, the reference with :func:`notice`'s line) or ``eager`` (:class:`EagerStep`)."""
    if implementation not in STEP_IMPLEMENTATIONS:
        raise ValueError(f"step {implementation!r} is not one of {list(STEP_IMPLEMENTATIONS)}")
    losses = {"x_hat_loss": x_hat_loss, "anchor": anchor, "bound": bound}
    if implementation == "fused":
        missing = compiler_missing()
        if missing is None:
            return FusedStep(ensemble, optimizer, **losses)
        notice(missing, "the eager reference step")
    return EagerStep(ensemble, optimizer, **losses)


def _make_step(ensemble: NetEnsemble, x_hat_loss: str, anchor: float, bound: float | None) -> Callable[..., Tensor]:
    """The step as a pure function of tensors (what ``torch.compile`` traces), for this ensemble's shapes."""
    act, derivative = _ACTIVATIONS[ensemble.activation]
    sizes, shapes, layers = list(ensemble._sizes), list(ensemble._shapes), ensemble.num_hidden
    members, feedback = ensemble.size, ensemble.net_class is FeedbackNet
    gain_weighted = feedback and x_hat_loss == "gain_weighted"

    def step(flat: Tensor, exp_avg: Tensor, exp_avg_sq: Tensor, count: Tensor, lr: Tensor, mean: Tensor, std: Tensor,
             batch: Tensor, frozen_mask: Tensor, beta1: float, beta2: float, eps: float) -> Tensor:
        m = batch.shape[-1]
        params = [p.view(s) for p, s in zip(torch.split(flat, sizes), shapes)]
        h = (batch[:, :STATE_DIM] - mean[:, None]) / std[:, None]
        inputs = [h]
        for layer in range(layers):
            h = act(torch.baddbmm(params[2 * layer + 1], params[2 * layer], h))
            inputs.append(h)
        y = torch.baddbmm(params[-1], params[-2], h)
        labels = batch[:, STATE_DIM:]
        err = y - labels
        if bound is not None:  # the torque rows (g, or k) come first in both layouts
            torque = err[:, :ACTION_DIM]
            torque = torch.where(beyond_bound(labels[:, :ACTION_DIM], torque, bound), 0.0, torque)
            err = torch.cat([torque, err[:, ACTION_DIM:]], dim=1)
        if gain_weighted:
            gains = labels[:, ACTION_DIM:ACTION_DIM + N_K].reshape(members, ACTION_DIM, STATE_DIM, m)
            x_hat_err = err[:, ACTION_DIM + N_K:]
            torque_err = (gains * x_hat_err[:, None]).sum(dim=2)
            head = err[:, :ACTION_DIM + N_K]
            per_sample = (head * head).sum(dim=1) + (torque_err * torque_err).sum(dim=1)
            d_x_hat = (gains * torque_err[:, :, None]).sum(dim=1)
            if anchor > 0.0:
                scaled = x_hat_err / std[:, None]
                per_sample = per_sample + anchor * (scaled * scaled).sum(dim=1)
                d_x_hat = d_x_hat + (anchor * scaled) / std[:, None]
            losses = per_sample.mean(dim=-1)
            d_z = torch.cat([head, d_x_hat], dim=1) * (2.0 / m)
        else:
            losses = (err * err).sum(dim=1).mean(dim=-1)
            d_z = err * (2.0 / m)
        grads: list[Tensor] = [flat] * (2 * layers + 2)
        for layer in range(layers, -1, -1):
            grads[2 * layer] = torch.bmm(d_z, inputs[layer].transpose(1, 2))
            grads[2 * layer + 1] = d_z.sum(dim=-1, keepdim=True)
            if layer > 0:
                d_z = torch.bmm(params[2 * layer].transpose(1, 2), d_z) * derivative(inputs[layer])
        grads[0] = grads[0] * frozen_mask
        grad = torch.cat([g.reshape(-1) for g in grads])
        # torch.optim.Adam's update (no weight decay, no amsgrad), its moments kept in this function's inputs
        count.add_(1.0)
        exp_avg.lerp_(grad, 1.0 - beta1)
        exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1.0 - beta2)
        step_size = lr / (1.0 - torch.pow(beta1, count))
        denom = exp_avg_sq.sqrt() / torch.sqrt(1.0 - torch.pow(beta2, count)) + eps
        flat.sub_(step_size * exp_avg / denom)
        return losses

    return step


def notice(reason: str, instead: str) -> None:
    """The one line a run that cannot compile its step prints before it trains with ``instead``."""
    print(f"hopper_learning: {reason}; training with {instead} (slower, same recipe)", file=sys.stderr)


