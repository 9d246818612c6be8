"""The two-term hopping cost ``eq:cost_hopper_jump`` and its quadratic expansion for iLQR.

    l_jump = w (phi_h - 0.0)^2 + w (phi_k - 0.0)^2 + w_u (u_h^2 + u_k^2)     near the ground
    l_land = w (phi_h - 1.3)^2 + w (phi_k - 2.3)^2 + w_u (u_h^2 + u_k^2)     in the air

with w = 0.2 and w_u = 0.001.

Not in the paper: ``joint_limit_weight`` > 0 adds w_lim (max(0, lo + m - phi)^2 + max(0, phi - hi + m)^2)
per joint, the robot's joint safety limits (``hopper_common.robot.HIP_LIMITS``, ``KNEE_LIMITS``) less a
margin m: the driver ends a run where a command pushes a joint past them, which the paper's stretch
target phi_k = 0 does on a lightly damped knee. Default 0: the paper's cost, bit for bit.

Not in the paper either: ``knee_clearance_weight`` > 0 adds w_knee max(0, c - z_knee)^2, z_knee = h - l_1 cos(phi_h)
the knee's height above the flat floor and c = ``knee_clearance``. The hopper fails when its knee touches
the floor (the simulator's ``knee_ground_contact``, at 11 mm on the knee's 10-mm sphere); the paper's
cost sees the knee only through that failure, and a landing optimised to end 1-2 mm above it collapses
on a robot a little lighter than the one it was optimised on. Gauss-Newton curvature: 2 w_knee J J^T
with J = dz_knee/dx where the term is active. Default 0: the paper's cost, bit for bit.

Switch criterion (the paper only says "close to the ground" / "in the air"): a step is a *jump* step
when the foot is on the ground, i.e. the measured contact flag c is set **or** the foot point of
``hopper_common.state.foot_height`` is at most ``foot_clearance`` (5 mm) above the flat floor (with
the simulator's 5 mm foot sphere, whose centre that point is, this means touching the floor).
Why this and not a base-height threshold: the landing
posture (1.3, 2.3) puts the foot 8 cm below the hip and the stretched leg 20 cm, so any base-height
threshold either stretches the leg in the air before touch-down (nothing left to push with) or
starts folding it before take-off. The foot is what touches the ground; the contact flag is what
the robot measures, and the clearance catches the touch-down step, where the force-threshold flag
can lag one control step behind.

"During the backward pass of iLQR, the value and Q function derivatives are reset whenever the
cost switches": :attr:`CostExpansion.switch_after` marks the steps t whose successor t+1 is in the
other mode; the backward pass zeroes V_{t+1} before computing Q_t there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hopper_common.robot import HIP_LIMITS, KNEE_LIMITS, SIM, RobotParameters
from hopper_common.state import ACTION_DIM, CONTACT, PHI_H, PHI_K, STATE_DIM, H, foot_height

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class CostExpansion:
    """Second-order expansion of the cost about (x, u) for each of T steps."""

    l: FloatArray  # (T,)  # noqa: E741 -- the paper's cost symbol l, beside lx, lu, lxx
    lx: FloatArray  # (T, 7)
    lu: FloatArray  # (T, 2)
    lxx: FloatArray  # (T, 7, 7)
    luu: FloatArray  # (T, 2, 2)
    lux: FloatArray  # (T, 2, 7)
    jump: BoolArray  # (T,) True where l_jump applies
    switch_after: BoolArray  # (T,) True where step t+1 uses the other cost term

    @property
    def horizon(self) -> int:
        return int(self.l.shape[0])


@dataclass(frozen=True)
class HopperJumpCost:
    """``eq:cost_hopper_jump`` with the paper's weights and targets as defaults."""

    angle_weight: float = 0.2
    torque_weight: float = 0.001
    jump_target: tuple[float, float] = (0.0, 0.0)  # (phi_h, phi_k): stretched leg
    land_target: tuple[float, float] = (1.3, 2.3)  # (phi_h, phi_k): crouched landing posture
    foot_clearance: float = 0.005  # m above the floor that still counts as "on the ground"
    joint_limit_weight: float = 0.0  # w_lim of the joint-limit term (0: none, the paper's cost)
    joint_limit_margin: float = 0.1  # rad inside each limit where the term starts
    knee_clearance_weight: float = 0.0  # w_knee of the knee-clearance term (0: none, the paper's cost)
    knee_clearance: float = 0.025  # m: knee height above the floor below which the term starts
    robot: RobotParameters = field(default=SIM)

    def _limit_excess(self, x: FloatArray) -> FloatArray:
        """Per joint (..., 2), how far phi is beyond its limit less the margin: negative below, positive above, else 0."""
        angles = x[..., [PHI_H, PHI_K]]
        m = self.joint_limit_margin
        lo = np.array([HIP_LIMITS[0], KNEE_LIMITS[0]]) + m
        hi = np.array([HIP_LIMITS[1], KNEE_LIMITS[1]]) - m
        return np.minimum(angles - lo, 0.0) + np.maximum(angles - hi, 0.0)

    def _knee_deficit(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """How far the knee is below ``knee_clearance`` (..., >= 0), and dz_knee/dphi_h (...)."""
        phi_h = x[..., PHI_H]
        knee_z = x[..., H] - self.robot.thigh_length * np.cos(phi_h)
        return np.maximum(self.knee_clearance - knee_z, 0.0), self.robot.thigh_length * np.sin(phi_h)

    def jump_mode(self, x: FloatArray) -> BoolArray:
        """True where the jump term applies, for states (..., 7)."""
        x = np.asarray(x, dtype=float)
        return (x[..., CONTACT] >= 0.5) | (foot_height(x, self.robot) <= self.foot_clearance)

    def nominal_modes(self, states: FloatArray) -> BoolArray:
        """Cost mode per step of a set of rollouts (N, T, 7): the strict majority of the samples.

        A tie (an even count split in half) keeps the previous step's mode, so neither term wins
        ties by construction (a ``>= 0.5`` vote made every even rollout count jump earlier); a tie
        at the first step goes to the mean state's foot clearance.
        """
        states = np.asarray(states, dtype=float)
        if states.ndim == 2:
            return self.jump_mode(states)
        votes = self.jump_mode(states).mean(axis=0)
        modes = votes > 0.5
        for t in np.flatnonzero(votes == 0.5):
            modes[t] = modes[t - 1] if t > 0 else foot_height(states[:, 0].mean(axis=0), self.robot) <= self.foot_clearance
        return modes

    def _targets(self, jump: BoolArray) -> FloatArray:
        return np.where(jump[..., None], np.asarray(self.jump_target), np.asarray(self.land_target))

    def cost(self, x: FloatArray, u: FloatArray, jump: BoolArray | None = None) -> FloatArray:
        """Per-step cost for states (..., 7) and actions (..., 2); mode from ``x`` unless given."""
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        jump = self.jump_mode(x) if jump is None else np.asarray(jump, dtype=bool)
        err = x[..., [PHI_H, PHI_K]] - self._targets(jump)
        cost = self.angle_weight * np.sum(err**2, axis=-1) + self.torque_weight * np.sum(u**2, axis=-1)
        if self.joint_limit_weight > 0.0:
            cost = cost + self.joint_limit_weight * np.sum(self._limit_excess(x) ** 2, axis=-1)
        if self.knee_clearance_weight > 0.0:
            cost = cost + self.knee_clearance_weight * self._knee_deficit(x)[0] ** 2
        return cost

    def expand(self, x: FloatArray, u: FloatArray, jump: BoolArray | None = None) -> CostExpansion:
        """Derivatives at (x_t, u_t), t < T, for arrays x (T, 7) and u (T, 2).

        ``jump`` fixes the mode per step (e.g. from :meth:`nominal_modes` of the samples); the cost
        is quadratic within a mode, so the expansion is exact there.
        """
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        T = x.shape[0]
        if x.shape != (T, STATE_DIM) or u.shape != (T, ACTION_DIM):
            raise ValueError(f"cost expansion needs x (T, {STATE_DIM}) and u (T, {ACTION_DIM}), got {x.shape}, {u.shape}")
        jump = self.jump_mode(x) if jump is None else np.asarray(jump, dtype=bool)
        if jump.shape != (T,):
            raise ValueError(f"cost mode has shape {jump.shape}, expected ({T},)")
        angles = [PHI_H, PHI_K]
        err = x[:, angles] - self._targets(jump)
        lx = np.zeros((T, STATE_DIM))
        lx[:, angles] = 2.0 * self.angle_weight * err
        lxx = np.zeros((T, STATE_DIM, STATE_DIM))
        lxx[:, angles, angles] = 2.0 * self.angle_weight
        if self.joint_limit_weight > 0.0:  # piecewise quadratic: exact on each side of the limit
            excess = self._limit_excess(x)
            lx[:, angles] += 2.0 * self.joint_limit_weight * excess
            for j, i in enumerate(angles):
                lxx[:, i, i] += 2.0 * self.joint_limit_weight * (excess[:, j] != 0.0)
        if self.knee_clearance_weight > 0.0:  # d deficit / dx = -J where active, J = (dz/dh = 1, dz/dphi_h)
            deficit, dz_dphi = self._knee_deficit(x)
            jac = np.zeros((T, STATE_DIM))
            jac[:, H] = 1.0
            jac[:, PHI_H] = dz_dphi
            lx -= 2.0 * self.knee_clearance_weight * deficit[:, None] * jac
            active = (deficit > 0.0)[:, None, None]
            lxx += 2.0 * self.knee_clearance_weight * active * jac[:, :, None] * jac[:, None, :]
        luu = np.broadcast_to(2.0 * self.torque_weight * np.eye(ACTION_DIM), (T, ACTION_DIM, ACTION_DIM)).copy()
        switch_after = np.zeros(T, dtype=bool)
        switch_after[:-1] = jump[1:] != jump[:-1]
        return CostExpansion(
            l=self.cost(x, u, jump),
            lx=lx,
            lu=2.0 * self.torque_weight * u,
            lxx=lxx,
            luu=luu,
            lux=np.zeros((T, ACTION_DIM, STATE_DIM)),
            jump=jump,
            switch_after=switch_after,
        )
