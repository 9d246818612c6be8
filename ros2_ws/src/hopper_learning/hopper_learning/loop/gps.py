"""Teachers re-optimised against the network they teach (guided policy search's coupling, ours).

The paper distils two iLQR policies optimised on their own; a time-invariant network then has to
average what each does at one time step of its clock (README, "Learning core"). Mirror-descent guided
policy search (Montgomery & Levine, NIPS 2016) closes that gap from the teacher's side: its C-step
optimises each local policy under a KL bound to the global policy, linearised along the local
policy's trajectory, instead of to the previous local policy. Here that is an iLQR step
(:func:`hopper_learning.traj_opt.ilqr.ilqr_update` with ``anchor``) whose trust region is centred on
:func:`linearized_policy` of the distilled network along the teacher's sample mean.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hopper_common.state import ACTION_DIM, CONTACT, STATE_DIM
from hopper_learning.loop.iteration import iterate, loop_metadata, loop_state_from_metadata
from hopper_learning.loop.optimize import gmm_prior, loop_settings, run_simulator
from hopper_learning.loop.sample_sources import SimulatorRolloutSource

FloatArray = NDArray[np.float64]

# Central differences on the continuous coordinates; the contact flag is a bit, its column stays 0.
CONTINUOUS = tuple(i for i in range(STATE_DIM) if i != CONTACT)
STEP = 1e-5


def linearized_policy(policy: Any, states: FloatArray, step: float = STEP) -> tuple[FloatArray, FloatArray]:
    """(K (T, 2, 7), k (T, 2)) with u ~ K x + k about each of ``states`` (T, 7), for a policy's held mean.

    The mean is the one ``policy.outputs`` returns (held within the policy's torque limit), so a
    saturated output has zero gain, as the box QP gives a clamped control.
    """
    x = np.asarray(states, dtype=float)
    if x.ndim != 2 or x.shape[1] != STATE_DIM or not np.all(np.isfinite(x)):
        raise ValueError(f"states must be a finite (T, {STATE_DIM}) array, got shape {x.shape}")
    T = x.shape[0]
    n = len(CONTINUOUS)
    probes = np.repeat(x[None], 2 * n + 1, axis=0)  # (2n + 1, T, 7): x, then x + e_i h, x - e_i h
    for j, i in enumerate(CONTINUOUS):
        probes[1 + j, :, i] += step
        probes[1 + n + j, :, i] -= step
    u = np.asarray(policy.outputs(probes.reshape(-1, STATE_DIM)).u, dtype=float).reshape(2 * n + 1, T, ACTION_DIM)
    K = np.zeros((T, ACTION_DIM, STATE_DIM))
    for j, i in enumerate(CONTINUOUS):
        K[:, :, i] = (u[1 + j] - u[1 + n + j]) / (2.0 * step)
    k = u[0] - np.einsum("tij,tj->ti", K, x)
    return K, k


def anchor_of(policy: Any) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    """The loop's ``LoopSettings.anchor`` for ``policy``: its linearisation along each nominal.

    The nominal is a sample mean, whose contact flag is a fraction where the samples disagree; the
    network is asked at the flag its majority reads (a net has only ever seen 0 or 1 there).
    """
    def anchor(states: FloatArray) -> tuple[FloatArray, FloatArray]:
        x = np.array(states, dtype=float)
        x[:, CONTACT] = (x[:, CONTACT] >= 0.5).astype(float)
        return linearized_policy(policy, x)
    return anchor


def reoptimize(teacher: Any, config: Any, x0_index: int, iterations: int, network: Any | None,
               seed: int = 0, progress: bool = False) -> tuple[Any, list[dict[str, Any]]]:
    """``iterations`` more iterations of ``teacher``'s loop (its :class:`~hopper_learning.loop.optimize.OptimizeConfig`
    ``config``, in-process rollouts, a fresh GMM prior), the trust region centred on ``network``'s
    linearisation (``None``: on the old policy, the control). Returns the last policy and each
    iteration's metrics row (``algorithm.iterate``'s, with the noise-free evaluation)."""
    config = replace(config, run=replace(config.run, x0=x0_index, seed=seed))
    sim = run_simulator(config)
    try:
        rng = np.random.default_rng([seed, x0_index])
        prior = gmm_prior(config, rng)
        state = loop_state_from_metadata(teacher.copy(), prior, rng)
        state.step_mult, state.last_step = 1.0, None  # a new run of the loop: the trust region starts afresh
        settings = loop_settings(config, learned_dynamics=True, use_ill_conditioned=False,
                                 anchor=None if network is None else anchor_of(network))
        source = SimulatorRolloutSource(sim, config.ilqr.torque_limit)
        first = int(teacher.metadata.get("iteration", 0)) + 1
        rows = []
        for it in tqdm(range(first, first + iterations), desc=f"re-optimise x0^{x0_index}", disable=not progress):
            horizon = state.horizon
            rows.append(iterate(state, settings, source, sim, it, evaluate=True).row)
            state.policy.metadata.update(loop_metadata(it, horizon, state))
        return state.policy, rows
    finally:
        sim.close()
