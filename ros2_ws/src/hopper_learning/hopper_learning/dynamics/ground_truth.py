"""Ground-truth reference dynamics: the simulator linearised by finite differences along a trajectory.

The paper's reference ("Performance with ground truth dynamics is shown as a reference",
``fig:result_dyn_learning``) runs the same iLQR with the true model instead of the fitted one. The
simulator's ``reset(x)``/``step(u)`` is a pure function of (x, u), so central differences about the
nominal (x_bar_t, u_bar_t) give f_xu; f_c makes the model pass through the simulated next state.
The contact flag is an output of the simulator, not an input (``reset`` recomputes it), so its
column is zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hopper_common.state import ACTION_DIM, CONTACT, STATE_DIM
from hopper_learning.dynamics.linear_gaussian import XU_DIM, LinearGaussianDynamics
from hopper_learning.loop.sample_sources import Simulator

FloatArray = NDArray[np.float64]

# Perturbation per input (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c, u_h, u_k).
DEFAULT_STEPS = np.array([1e-5, 1e-4, 1e-5, 1e-4, 1e-5, 1e-4, 0.0, 1e-4, 1e-4])


def linearize_simulator(
    sim: Simulator,
    x_bar: FloatArray,
    u_bar: FloatArray,
    steps: FloatArray = DEFAULT_STEPS,
    noise_variance: float = 1e-8,
) -> LinearGaussianDynamics:
    """Finite-difference model along the nominal x_bar (T+1, 7), u_bar (T, 2)."""
    x_bar = np.asarray(x_bar, dtype=float)
    u_bar = np.asarray(u_bar, dtype=float)
    T = u_bar.shape[0]
    if x_bar.shape != (T + 1, STATE_DIM) or u_bar.shape != (T, ACTION_DIM):
        raise ValueError(f"need x_bar (T+1, {STATE_DIM}) and u_bar (T, {ACTION_DIM}), got {x_bar.shape}, {u_bar.shape}")
    Fxu = np.zeros((T, STATE_DIM, XU_DIM))
    fc = np.zeros((T, STATE_DIM))

    def f(x: FloatArray, u: FloatArray) -> FloatArray:
        sim.reset(x)
        return np.array(sim.step(u), dtype=float)

    for t in range(T):
        z = np.concatenate([x_bar[t], u_bar[t]])
        nxt = f(x_bar[t], u_bar[t])
        for i in range(XU_DIM):
            if i == CONTACT or steps[i] == 0.0:
                continue
            dz = np.zeros(XU_DIM)
            dz[i] = steps[i]
            plus, minus = z + dz, z - dz
            Fxu[t, :, i] = (f(plus[:STATE_DIM], plus[STATE_DIM:]) - f(minus[:STATE_DIM], minus[STATE_DIM:])) / (2 * steps[i])
        Fxu[t, CONTACT, :] = 0.0  # c_{t+1} is a step function of the state: no useful derivative
        fc[t] = nxt - Fxu[t] @ z
    return LinearGaussianDynamics(
        Fxu=Fxu,
        fc=fc,
        F=np.broadcast_to(noise_variance * np.eye(STATE_DIM), (T, STATE_DIM, STATE_DIM)).copy(),
        x0_mean=x_bar[0].copy(),
        x0_cov=noise_variance * np.eye(STATE_DIM),
    )
