"""One iteration of the paper's learning loop (Sections II-III, "Training procedure"), without I/O.

    policy --rollouts--> (X, U) --fit--> p(x_t+1 | x_t, u_t) --iLQR step--> new policy --> metrics

:func:`iterate` runs the TVLG policy ``samples`` times from x0 (through a :class:`RolloutSource`),
fits per-step linear-Gaussian dynamics with the GMM prior (or linearises the simulator along the
noise-free rollout for the ``ground_truth`` reference of ``fig:result_dyn_learning``), takes one
KL-constrained iLQR step on the switching cost and adapts the horizon. It writes no file and
prints nothing: :mod:`hopper_learning.loop.optimize` stores what it returns.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from hopper_common.metrics import count_liftoffs, min_base_height, phvs
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.state import H
from hopper_learning.dynamics.gmm_prior import GMMPrior
from hopper_learning.dynamics.ground_truth import linearize_simulator
from hopper_learning.dynamics.linear_gaussian import (
    DynamicsFitConfig,
    FitDiagnostics,
    IllConditionedDynamicsError,
    LinearGaussianDynamics,
    fit_dynamics,
    shifted_transitions,
)
from hopper_learning.loop.sample_sources import RolloutBatch, RolloutSource, Simulator, run_policy
from hopper_learning.traj_opt.cost import HopperJumpCost
from hopper_learning.traj_opt.horizon import AdaptiveHorizon
from hopper_learning.traj_opt.ilqr import ILQRConfig, expected_cost, ilqr_update, nominal_actions
from hopper_learning.traj_opt.step_size import StepRecord, next_step_mult

LOG = logging.getLogger("hopper_learning.loop.optimize")
# Failures that mean the leg collapsed, as opposed to the crouched posture dipping below the
# simulator's 0.1 m "fall" line (which the landing posture itself does).
COLLAPSE_FAILURES = ("knee_ground_contact", "hip_ground_contact")


@dataclass(frozen=True)
class LoopSettings:
    """What stays fixed over a run's iterations."""

    x0: np.ndarray
    samples: int
    cost: HopperJumpCost
    ilqr: ILQRConfig
    dynamics: DynamicsFitConfig
    horizon: AdaptiveHorizon
    learned_dynamics: bool  # False: the simulator's finite-difference linearisation (ground truth)
    use_ill_conditioned: bool  # on_ill_conditioned == "use"
    trajectory_steps: int  # length of the noise-free evaluation rollout
    # states (T, 7) -> (K (T, 2, 7), k (T, 2)): the trust region's centre along the nominal instead of
    # the old policy (ilqr_update's anchor; guided policy search's C-step, :mod:`hopper_learning.loop.gps`)
    anchor: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None


@dataclass
class LoopState:
    """What one iteration hands to the next: the policy, the GMM prior, the horizon T, eta, the rng,
    and the trust region's multiplier with the last update's costs (:mod:`hopper_learning.traj_opt.step_size`)."""

    policy: TvlgPolicy
    prior: GMMPrior
    horizon: int
    eta: float
    rng: np.random.Generator
    step_mult: float = 1.0
    last_step: tuple[StepRecord, np.ndarray] | None = None  # the last update's costs and its cost modes


def loop_metadata(iteration: int, horizon: int, state: LoopState) -> dict[str, str]:
    """What a policy carries of the loop that made it, so the next step can run offline
    (:func:`loop_state_from_metadata`): its iteration, the horizon it was optimised over, the
    horizon its own samples run for, eta, the trust region's multiplier and the update to judge."""
    meta = {"iteration": str(iteration), "horizon": str(horizon), "rollout_horizon": str(state.horizon),
            "eta": repr(float(state.eta)), "step_mult": repr(float(state.step_mult))}
    if state.last_step is not None:
        record, modes = state.last_step
        meta["last_step"] = json.dumps({"horizon": record.horizon, "previous": record.previous,
                                        "predicted": record.predicted, "modes": [int(m) for m in modes]})
    return meta


def loop_state_from_metadata(policy: TvlgPolicy, prior: GMMPrior, rng: np.random.Generator) -> LoopState:
    """The loop's state as :func:`loop_metadata` wrote it into ``policy``'s metadata (defaults: a first iteration)."""
    meta = policy.metadata
    last_step = None
    if "last_step" in meta:
        d = json.loads(meta["last_step"])
        last_step = (StepRecord(int(d["horizon"]), float(d["previous"]), float(d["predicted"])),
                     np.asarray(d["modes"], dtype=bool))
    return LoopState(policy=policy, prior=prior, horizon=int(meta.get("rollout_horizon", policy.horizon)),
                     eta=float(meta.get("eta", 1.0)), rng=rng, step_mult=float(meta.get("step_mult", 1.0)),
                     last_step=last_step)


@dataclass(frozen=True)
class Iteration:
    """One iteration's outcome; ``row`` holds the metrics named by ``optimize.METRIC_FIELDS``."""

    row: dict[str, Any]
    batch: RolloutBatch
    dynamics: LinearGaussianDynamics | None  # None when the update was skipped
    x_bar: np.ndarray
    diagnostics: FitDiagnostics | None  # None for the ground-truth linearisation


def iterate(state: LoopState, settings: LoopSettings, source: RolloutSource, sim: Simulator,
            iteration: int, evaluate: bool) -> Iteration:
    """Advance ``state`` by one iteration of the loop (in place) and return what it measured.

    ``evaluate``: also run the new policy once without noise for the ``*_eval`` metrics.
    """
    cost, ilqr_cfg = settings.cost, settings.ilqr
    policy = state.policy
    row: dict[str, Any] = {"iteration": iteration, "horizon": state.horizon, "message": ""}
    t_start = time.perf_counter()
    batch = source.collect(policy, settings.x0, settings.samples, state.horizon, state.rng, f"iter_{iteration:03d}")
    X, U = batch.states, batch.actions
    t_rollouts = time.perf_counter()
    row.update(
        phvs_samples=float(np.mean(phvs(X))), min_h_samples=min_base_height(X), n_rollouts=len(batch.rollouts),
        n_rejected=len(batch.rejected),
        cost_samples=float(np.mean(np.sum(cost.cost(X[:, :-1], U), axis=1))),
    )
    dynamics = None
    diag = None
    if settings.learned_dynamics:
        dynamics, diag, x_bar = _fit(state.prior, X, U, settings, row, iteration)
    else:
        nominal = run_policy(sim, policy, settings.x0, state.horizon, None, mean_limit=ilqr_cfg.torque_limit)
        x_bar = nominal.states
        dynamics = linearize_simulator(sim, x_bar, nominal_actions(policy, x_bar, ilqr_cfg.torque_limit))
    t_fit = time.perf_counter()
    if dynamics is not None:
        modes = cost.nominal_modes(X[:, :-1])
        u_bar = nominal_actions(policy, x_bar, ilqr_cfg.torque_limit)
        expansion = cost.expand(x_bar[:-1], u_bar, modes)
        cost_fn = (lambda m: lambda x, u: cost.cost(x, u, m))(modes)
        _judge_last_step(state, dynamics, ilqr_cfg, cost, row)
        update_cfg = replace(ilqr_cfg, kl_epsilon=ilqr_cfg.kl_epsilon * state.step_mult)
        row.update(step_mult=state.step_mult, kl_epsilon=update_cfg.kl_epsilon)
        anchor = settings.anchor(x_bar[:-1]) if settings.anchor is not None else None
        result = ilqr_update(dynamics, x_bar, expansion, policy, update_cfg, eta_init=state.eta, cost_fn=cost_fn,
                             anchor=anchor)
        row.update(kl=result.kl, eta=result.eta, converged=result.converged, retreated=result.retreated,
                   n_backward_passes=result.n_backward_passes, n_clamped=result.n_clamped,
                   predicted_cost=result.predicted_cost)
        state.last_step = None
        if result.retreated:
            row["message"] = (row["message"] + "; " if row["message"] else "") + result.message
        else:
            state.eta = result.eta
            state.last_step = (StepRecord(dynamics.horizon, expected_cost(dynamics, policy, cost_fn),
                                          expected_cost(dynamics, result.policy, cost_fn)), modes)
        state.policy = policy = result.policy
    t_ilqr = time.perf_counter()
    collapsed = any(r.failure in COLLAPSE_FAILURES for r in batch.rollouts)
    horizon_next = settings.horizon.next(state.horizon, X[:, :, H], failed=collapsed)
    if evaluate:
        evaluation = source.evaluate(policy, settings.x0, settings.trajectory_steps)
        row.update(
            phvs_eval=phvs(evaluation.states), liftoffs_eval=count_liftoffs(evaluation.states, sim.robot),
            min_h_eval=min_base_height(evaluation.states), failure_eval=evaluation.failure or "",
            cost_eval=float(np.sum(cost.cost(evaluation.states[:-1], evaluation.actions))),
        )
    t_eval = time.perf_counter()
    row.update(
        t_rollouts_s=t_rollouts - t_start, t_fit_s=t_fit - t_rollouts, t_ilqr_s=t_ilqr - t_fit,
        t_eval_s=t_eval - t_ilqr, t_iteration_s=t_eval - t_start,
    )
    state.horizon = horizon_next
    return Iteration(row=row, batch=batch, dynamics=dynamics, x_bar=x_bar, diagnostics=diag)


def _judge_last_step(state: LoopState, dynamics: LinearGaussianDynamics, ilqr_cfg: ILQRConfig,
                     cost: HopperJumpCost, row: dict[str, Any]) -> None:
    """The last update judged in the dynamics fitted from its own policy's rollouts; with
    ``step_adaptation: gps`` the trust region's multiplier follows (:mod:`hopper_learning.traj_opt.step_size`)."""
    if state.last_step is None or dynamics.horizon < state.last_step[0].horizon:
        return
    record, modes = state.last_step
    record_cost = (lambda m: lambda x, u: cost.cost(x, u, m))(modes)
    actual = expected_cost(dynamics.truncated(record.horizon), state.policy, record_cost)
    row.update(predicted_improvement=record.previous - record.predicted, actual_improvement=record.previous - actual)
    if ilqr_cfg.step_adaptation == "gps":
        state.step_mult = next_step_mult(state.step_mult, record, actual, ilqr_cfg.min_step_mult, ilqr_cfg.max_step_mult)


def _fit(prior: GMMPrior, X: np.ndarray, U: np.ndarray, settings: LoopSettings, row: dict[str, Any],
         iteration: int) -> tuple[LinearGaussianDynamics | None, FitDiagnostics | None, np.ndarray]:
    """The learned dynamics of ``eq:dynamics`` with the GMM prior; None when the fit is unusable."""
    dynamics = diag = None
    prior_ok = True
    if settings.dynamics.use_gmm_prior:
        try:
            prior.update(shifted_transitions(X, U))
        except ValueError as err:
            prior_ok = False
            row["message"] = f"GMM prior update failed: {err}"
    try:
        if prior_ok:
            dynamics, diag = fit_dynamics(X, U, settings.dynamics, prior,
                                          allow_ill_conditioned=settings.use_ill_conditioned)
    except IllConditionedDynamicsError as err:
        diag = err.diagnostics
        row["message"] = f"skipped update: {err}"
        LOG.warning("iteration %d: %s", iteration, row["message"])
    if prior_ok:
        row.update(cond_median=float(np.median(diag.condition)), cond_max=diag.worst_condition,
                   n_ill_conditioned=int(diag.ill_conditioned.sum()))
        if dynamics is not None and diag.any_ill_conditioned:
            row["message"] = "used ill-conditioned fit (on_ill_conditioned=use): " + diag.summary()
    return dynamics, diag, X.mean(axis=0)
