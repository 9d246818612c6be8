"""One control step of policy_node: policy terms, action noise, safety gate.

Pure Python (no rclpy, no torch): the policy is one of ``hopper_common.policy`` (numpy forward
passes). For a state x the step computes the policy's terms of ``eq:ilqr_policy``,
``u = k + K (x - x_hat)`` (Section IV, feedback network), samples the action
``N(u, Sigma)`` with ``Sigma = beta I`` (the paper's "action noise", Section "Comparison of
policies on trained initial states") and lets :class:`~hopper_controller.safety.SafetySupervisor`
decide whether and how much of it reaches the motors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hopper_common.policy.base import Policy
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.state import ACTION_DIM, STATE_DIM

from .safety import Mode, SafetySupervisor, Verdict

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ControlStep:
    """What one state was answered with (the node publishes command and terms)."""

    command: FloatArray  # (2,) torque sent (hip, knee) [N m]: noisy, clamped, zero unless running
    k: FloatArray  # (2,) feedforward
    K: FloatArray  # (2, 7) gains
    x_desired: FloatArray  # (7,) x_hat
    u_mean: FloatArray  # (2,) the policy's action mean, before noise and clamping
    verdict: Verdict
    policy_error: str | None = None  # why the policy gave no usable answer, if it did not

    @property
    def mode(self) -> Mode:
        return self.verdict.mode


_ZERO_TERMS = (np.zeros(ACTION_DIM), np.zeros((ACTION_DIM, STATE_DIM)), np.zeros(STATE_DIM), np.zeros(ACTION_DIM))


class PolicyController:
    """Answers states with torques: ``step(x, stamp_ns, now_s)``.

    ``beta`` is the action-noise variance [N^2 m^2] (``Sigma = beta I``), sampled from ``rng``
    only for torques that are applied, so a run is reproducible from its seed. A time-indexed
    ``tvlg`` policy starts at its step 0 whenever the supervisor enters ``running`` from idle or
    armed, and advances one step per applied command (a fault recovery continues in time).
    """

    def __init__(
        self,
        policy: Policy,
        supervisor: SafetySupervisor,
        *,
        beta: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        if not (math.isfinite(beta) and beta >= 0.0):
            raise ValueError(f"action noise beta must be a non-negative variance, got {beta}")
        if beta > 0.0 and rng is None:
            raise ValueError("action noise beta > 0 needs a seeded numpy Generator (rng)")
        self.policy = policy
        self.supervisor = supervisor
        self.beta = float(beta)
        self._std = math.sqrt(self.beta)
        self._rng = rng
        self._tvlg_step = 0
        self._previous_mode = supervisor.mode
        # Once, not per step: isinstance against the Policy ABC goes through abc's hook (~2 us).
        self._time_indexed = isinstance(policy, TvlgPolicy)

    def set_beta(self, beta: float) -> None:
        """A new action-noise variance for the next applied command (the generator goes on)."""
        if not (math.isfinite(beta) and beta >= 0.0):
            raise ValueError(f"action noise beta must be a non-negative variance, got {beta}")
        if beta > 0.0 and self._rng is None:
            raise ValueError("action noise beta > 0 needs a seeded numpy Generator (rng)")
        self.beta = float(beta)
        self._std = math.sqrt(self.beta)

    @property
    def policy_name(self) -> str:
        return str(getattr(self.policy, "name", self.policy.kind))

    def _terms(self, x: FloatArray, starting: bool) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        if self._time_indexed:
            if starting:
                self._tvlg_step = 0
            terms = self.policy.output_at(x, self._tvlg_step)  # type: ignore[attr-defined]
        else:
            terms = self.policy.output(x)
        return terms.k, terms.K, terms.x_desired, terms.u

    def step(self, state: Any, stamp_ns: int, now_s: float, wall_s: float | None = None) -> ControlStep:
        """Answer one state received at ``now_s`` of the robot's clock (``wall_s`` of the wall's;
        see :meth:`SafetySupervisor.accept_state`)."""
        verdict = self.supervisor.accept_state(state, stamp_ns, now_s, wall_s)
        previous, self._previous_mode = self._previous_mode, verdict.mode
        if not verdict.valid:
            k, K, x_hat, u = (a.copy() for a in _ZERO_TERMS)
            return ControlStep(self.supervisor.command(u, verdict), k, K, x_hat, u, verdict)

        x = np.asarray(state, dtype=np.float64)
        starting = verdict.mode is Mode.RUNNING and previous in (Mode.IDLE, Mode.ARMED)
        try:
            k, K, x_hat, u = self._terms(x, starting)
            # One sum instead of four isfinite passes (a third of the step's time otherwise): a NaN
            # or inf anywhere makes it non-finite; finite values near 1e308 would too, rightly.
            # Python's sum over the 25 floats: a numpy reduction costs ~1.4 us a call on 2-14 values.
            finite = math.isfinite(sum(k.tolist()) + sum(K.ravel().tolist()) + sum(x_hat.tolist()) + sum(u.tolist()))
            error = None if finite else "policy output is not finite"
        except Exception as exc:  # a broken policy must not take the control loop down
            k, K, x_hat, u = (a.copy() for a in _ZERO_TERMS)
            error = f"policy {self.policy_name} failed: {type(exc).__name__}: {exc}"
        if error is not None:
            # Published terms stay finite (zeros) so a recorded bag remains readable; the error
            # string says what the policy did.
            k, K, x_hat, u = (a.copy() for a in _ZERO_TERMS)
            self.supervisor.report_fault(error)
            self._previous_mode = self.supervisor.mode
            return ControlStep(np.zeros(ACTION_DIM), k, K, x_hat, u,
                               Verdict(True, False, self.supervisor.mode, (error,)), error)

        action = u
        if verdict.apply:
            if self._std > 0.0:
                assert self._rng is not None
                action = u + self._std * self._rng.standard_normal(ACTION_DIM)
            if self._time_indexed:
                self._tvlg_step += 1
        command = self.supervisor.command(action, verdict)
        self._previous_mode = self.supervisor.mode
        return ControlStep(command, k, K, x_hat, u, verdict)
