"""The hopper on a test stand: the base clamped on the rail, the leg swinging freely in the air.

This is the set-up the joint damping is identified in (``hopper_learning.identify``): with the base
held, the leg's dynamics are those of a two-link arm on a fixed base,

    M(q) q_dd + C(q, q_d) q_d + G(q) = s tau - D q_d,   D = diag(d_hip, d_knee),

linear in the torque scale s and the damping D given the motion. :func:`hold_rail` puts a simulator
on the stand: its rail joint becomes a velocity constraint (PyBullet's velocity motor with a force no
load reaches) at a fixed height, so the joints feel gravity and the clamped inertia, as on a real stand
(zeroing the rail's state after each step instead would leave the leg in free fall, without gravity).
Per substep the damping is the simulator's backward-Euler scheme on the joints' own mass matrix.
:func:`inverse_dynamics` is the same rigid-body model's clamped-base inverse dynamics.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pybullet as pb

from hopper_common.state import H

from .geometry import FloatArray
from .model import ACTUATED_JOINTS, ALL_JOINTS, RAIL_JOINT

if TYPE_CHECKING:
    from .simulator import HopperSimulator

# The clamp's force bound [N]: far above anything the 0.4 kg robot's leg can pull with.
CLAMP_FORCE_N = 1e5
# Closest the foot may hang over the floor on the stand [m].
STAND_CLEARANCE_M = 0.02


def hold_rail(sim: "HopperSimulator", height: float | None) -> None:
    """Clamp the base at ``height`` [m] (the leg must clear the floor at every angle), or release it.

    ValueError if the fully stretched leg would reach the floor; the simulator is then unchanged.
    """
    c, body = sim._client, sim._body
    if height is None:
        pb.setJointMotorControl2(body, RAIL_JOINT, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=0.0, physicsClientId=c)
        sim.rail_hold = None
        return
    height = float(height)
    lowest = sim.terrain.floor_height + sim.robot.leg_length + sim.config.geometry.foot_radius + STAND_CLEARANCE_M
    if not (math.isfinite(height) and height >= lowest):
        raise ValueError(f"test stand height {height!r} m: the stretched leg reaches the floor below {lowest:.3f} m")
    q_h, q_k = float(sim.state[2]), float(sim.state[4])
    for joint, q, v in ((RAIL_JOINT, height, 0.0), (ALL_JOINTS[1], q_h, float(sim.state[3])), (ALL_JOINTS[2], q_k, float(sim.state[5]))):
        pb.resetJointState(body, joint, q, v, physicsClientId=c)
    pb.setJointMotorControl2(body, RAIL_JOINT, pb.VELOCITY_CONTROL, targetVelocity=0.0, force=CLAMP_FORCE_N, physicsClientId=c)
    sim._joint_states = pb.getJointStates(body, ALL_JOINTS, physicsClientId=c)
    sim.rail_hold = height
    sim._state[H], sim._state[1] = height, 0.0


def substeps_held(sim: "HopperSimulator", u_h: float, u_k: float) -> None:
    """One step's substeps on the stand: backward-Euler joint damping, (M_j + dt D) v+ = M_j v + dt (tau - C v - G)."""
    body, c, dt, height = sim._body, sim._client, sim._dt, sim.rail_hold
    d_h, d_k = sim.robot.joint_damping
    (_, _, _, _), (q1, v1, _, _), (q2, v2, _, _) = sim._joint_states
    for _ in range(sim._n_sub):
        m = pb.calculateMassMatrix(body, (height, q1, q2), 0, c)
        m11, m12, m22 = m[1][1], m[1][2], m[2][2]
        # Gravity and Coriolis in the prediction too: the damping torque is then -D v+ of the step's
        # own v+, so the stand integrates M (v+ - v) / dt + C v + G = tau - D v+ exactly.
        _, b_h, b_k = pb.calculateInverseDynamics(body, [height, q1, q2], [0.0, v1, v2], [0.0, 0.0, 0.0], physicsClientId=c)
        w1 = m11 * v1 + m12 * v2 + dt * (u_h - b_h)
        w2 = m12 * v1 + m22 * v2 + dt * (u_k - b_k)
        a11, a22 = m11 + dt * d_h, m22 + dt * d_k
        det = a11 * a22 - m12 * m12
        torques = (u_h - d_h * (a22 * w1 - m12 * w2) / det, u_k - d_k * (a11 * w2 - m12 * w1) / det)
        pb.setJointMotorControlArray(body, ACTUATED_JOINTS, pb.TORQUE_CONTROL, forces=torques, physicsClientId=c)
        pb.stepSimulation(physicsClientId=c)
        joint_states = pb.getJointStates(body, ALL_JOINTS, physicsClientId=c)
        (_, _, _, _), (q1, v1, _, _), (q2, v2, _, _) = joint_states
    # The clamp holds the rail's velocity; its position drifts by rounding only: put it back exactly.
    pb.resetJointState(body, RAIL_JOINT, height, 0.0, physicsClientId=c)
    sim._joint_states = pb.getJointStates(body, ALL_JOINTS, physicsClientId=c)


def inverse_dynamics(sim: "HopperSimulator", q: FloatArray, qd: FloatArray, qdd: FloatArray) -> FloatArray:
    """Joint torques (n, 2) that give the accelerations ``qdd`` at ``q``, ``qd`` (each (n, 2): hip, knee)
    with the base clamped, damping excluded: M(q) qdd + C(q, qd) qd + G(q) of the rigid-body model."""
    q, qd, qdd = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, qdd))
    c, body, height = sim._client, sim._body, float(sim.state[H])
    out = np.empty((len(q), 2))
    for i in range(len(q)):
        tau = pb.calculateInverseDynamics(body, [height, *q[i]], [0.0, *qd[i]], [0.0, *qdd[i]], physicsClientId=c)
        out[i] = tau[1], tau[2]
    return out
