"""PyBullet simulation core of the rail-mounted hopper ("Experimental platform", ``fig:hopper_setup``).

One :meth:`HopperSimulator.step` is one 100 Hz control step (``CONTROL_PERIOD_S``) made of physics
substeps. Per substep the commanded torques are re-applied (PyBullet clears them) together with the
joint damping ``-d * phi_dot`` of ``fig:hopper_setup``. ``SimConfig.substeps_per_step`` makes a step
shorter (hopper_driver's emulated board advances one 1 ms substep per board cycle); the physics is
the same: n steps of one substep are bit-identical to one step of n substeps.

Why the damping needs care: the knee of the ``sim`` robot sees an effective inertia of only
~2e-5 kg m^2 (0.01 kg shank), so the damping time constant I/d is ~0.4 ms and ``-d * phi_dot``
from the previous substep's velocity is unstable above dt = 2 / max eig(M^-1 D) = 0.78 ms.
The default ``damping="mixed"`` scheme solves the backward-Euler damping of the coupled system,

    (M(q) + dt D) v+ = M(q) v + dt tau,   tau_damping = -D v+,   D = diag(0, d_hip, d_knee),

with ``M`` from ``calculateMassMatrix``, whenever nothing touches the floor (unconditionally stable)
and uses the explicit damping in contact, where constraints raise the inertia (see
``_substeps_mixed``). With the default 0.5 ms substeps both branches are stable in every contact
mode; the convergence against 0.1 ms substeps is measured in the tests (apex of the scripted hop
within 1 mm). ``damping="explicit"`` is the naive scheme, kept to show its instability.

``reset(x)`` followed by ``step(u)`` is a pure function of ``(x, u, terrain)``: a reset rebuilds
the contact cache so no warm-start impulse of an earlier step leaks into the next one (the learning
code finite-differences the true model through it). With the same seed and actions every state is
bit-identical, also across processes.
"""

from __future__ import annotations

import math
import os
import tempfile
from typing import Literal, Sequence

import numpy as np
import pybullet as pb

from hopper_common.state import (
    CONTACT,
    H_DOT,
    PHI_H,
    PHI_H_DOT,
    PHI_K,
    PHI_K_DOT,
    STATE_DIM,
    STATE_FIELDS,
    STATE_LOWER_BOUND,
    STATE_UPPER_BOUND,
    X0_1,
    H,
)

from .geometry import FloatArray, Terrain
from .model import (
    ACTUATED_JOINTS,
    ALL_JOINTS,
    KNEE_JOINT,
    SHANK_LINK,
    hopper_urdf,
)
from .sim_config import FALL_HIP_HEIGHT_M, SimConfig
from .stand import hold_rail, substeps_held

GRAVITY = 9.81
# A knee or hip sphere closer than this to the floor counts as touching it.
GROUND_CONTACT_TOLERANCE_M = 1e-3
# Closer than this to the floor, a substep uses the contact branch of the damping scheme.
TOUCH_MARGIN_M = 1e-4
# A reset may put the foot this far into the floor: visited stance states sit ~0.01 mm deep (the
# scripted hop's deepest), so recorded states always pass. Deeper, the contact solver pushes the
# robot out with a speed it never had: ~160 m/s per metre of depth (0.7 m/s at 5 mm; a reset well
# below the floor left at 800 m/s).
RESET_PENETRATION_TOLERANCE_M = 2e-3
# Knee and hip: a reset touching the floor with them is a failure from the first step (the latch
# reports it and rollouts end there; evaluate's x0^1 on a 60 degree slope has the knee 6.8 mm deep).
LIMB_RESET_PENETRATION_TOLERANCE_M = 1e-2
# A floor this far below the rail is no floor: the free-fall tests put it at -10 and -100 m.
# Larger magnitudes only lose precision (a floor at 1e9 m was accepted once).
MAX_FLOOR_DEPTH_M = 1000.0

# setJointMotorControlArray's target position/velocity and gain slots, positional so that the call
# skips keyword parsing; TORQUE_CONTROL reads none of them.
_UNUSED_TARGETS = (0.0, 0.0)

Failure = Literal["fall", "knee_ground_contact", "hip_ground_contact"]


class HopperSimulator:
    """The hopper in its own PyBullet DIRECT client. Not thread-safe; one instance per thread."""

    def __init__(self, config: SimConfig | None = None) -> None:
        self.config = config if config is not None else SimConfig()
        self.robot = self.config.parameters
        self._client = pb.connect(pb.DIRECT)
        if self._client < 0:
            raise RuntimeError("could not start a PyBullet DIRECT client")
        self._rng = np.random.default_rng(self.config.seed)
        self._dt = self.config.substep_s
        self._n_sub = self.config.step_substeps
        self._build_world()
        self._terrain = Terrain()
        self._state = np.zeros(STATE_DIM)
        self._foot_force = 0.0
        # PyBullet's (q, v, reaction, torque) per joint as last read: the substeps start from it, so
        # whatever moves the joints outside them (only reset() does) must read it again.
        self._joint_states: tuple = ()
        self._steps = 0
        self._failure: Failure | None = None
        self.applied_torque = np.zeros(2)
        self.torque_clamped = np.zeros(2, dtype=bool)
        self.rail_hold: float | None = None  # the test stand's clamp height (hopper_sim.stand)
        self.reset()

    # ----------------------------------------------------------------- set-up
    def _build_world(self) -> None:
        c = self._client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self._dt,
            numSubSteps=0,
            numSolverIterations=self.config.solver_iterations,
            deterministicOverlappingPairs=1,
            restitutionVelocityThreshold=1e3,  # hard contact, no bounce
            physicsClientId=c,
        )
        with tempfile.TemporaryDirectory(prefix="hopper_sim_") as tmp:
            path = os.path.join(tmp, "hopper.urdf")
            with open(path, "w", encoding="utf-8") as f:
                f.write(hopper_urdf(self.robot, self.config.geometry))
            self._body = pb.loadURDF(
                path, useFixedBase=True, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
            )
        for j in ALL_JOINTS:
            # Default motors would hold the joints; default link damping and the 100 rad/s velocity
            # clamp would change the dynamics (the knee exceeds 200 rad/s in flight).
            pb.setJointMotorControl2(self._body, j, pb.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
            pb.changeDynamics(
                self._body, j, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                maxJointVelocity=1e4, restitution=0.0, spinningFriction=0.0, rollingFriction=0.0, physicsClientId=c,
            )
            # A call of its own: PyBullet drops a lateralFriction passed together with maxJointVelocity.
            pb.changeDynamics(self._body, j, lateralFriction=self.config.friction, physicsClientId=c)
        self._ground_shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self._ground = pb.createMultiBody(0.0, self._ground_shape, physicsClientId=c)
        pb.changeDynamics(
            self._ground, -1, lateralFriction=1.0, restitution=0.0, spinningFriction=0.0,
            rollingFriction=0.0, physicsClientId=c,
        )

    def close(self) -> None:
        if self._client >= 0:
            try:
                pb.disconnect(physicsClientId=self._client)
            except pb.error:
                pass
            self._client = -1

    def __enter__(self) -> "HopperSimulator":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()

    # ------------------------------------------------------------- properties
    @property
    def state(self) -> FloatArray:
        """x = (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c), a copy."""
        return self._state.copy()

    @property
    def foot_force(self) -> float:
        """Foot normal force at the last substep [N]; 0 right after a reset."""
        return self._foot_force

    @property
    def time(self) -> float:
        """Simulated time since the last reset [s]."""
        return self._steps * self.config.step_s

    @property
    def step_count(self) -> int:
        return self._steps

    @property
    def failure(self) -> Failure | None:
        """The first failure since the last reset (latched), or None."""
        return self._failure

    @property
    def terrain(self) -> Terrain:
        return self._terrain

    def seed(self, seed: int) -> None:
        """Restart the action-noise generator from ``seed``."""
        self._rng = np.random.default_rng(seed)

    # ---------------------------------------------------------------- terrain
    def set_terrain(self, height: float, slope_rad: float = 0.0, *, on_rail: bool = False) -> Terrain:
        """Move the floor; allowed at any moment, it acts from the next substep on.

        The floor must lie at least a leg length below the top of the rail (``STATE_UPPER_BOUND``
        of h) and at most ``MAX_FLOOR_DEPTH_M`` below zero (no floor at all, for free-fall tests).
        ``on_rail`` (sim_node's service) asks for a floor on the rail's range (:attr:`floor_range`)
        that does not bury the robot where it stands (the solver would launch it). A refused floor
        raises ValueError and changes nothing.
        """
        terrain = Terrain(float(height), float(slope_rad))
        low, high = self.floor_range if on_rail else (-MAX_FLOOR_DEPTH_M, self.floor_range[1])
        if not low <= terrain.floor_height <= high:
            raise ValueError(
                f"floor_height {terrain.floor_height:.6g} m is off the rail: it must be in [{low:g}, {high:g}] m"
            )
        if on_rail:
            buried = self._buried_spheres(self._state, terrain)
            if buried:
                raise ValueError(f"the new floor would bury the robot where it stands ({buried}); reset it first")
        orientation = pb.getQuaternionFromEuler((0.0, -terrain.slope, 0.0))
        pb.resetBasePositionAndOrientation(
            self._ground, (0.0, 0.0, terrain.floor_height), orientation, physicsClientId=self._client
        )
        self._terrain = terrain
        return terrain

    @property
    def floor_range(self) -> tuple[float, float]:
        """Floor heights [m] that leave the whole leg on the rail's range of h (``hopper_common.state``)."""
        return float(STATE_LOWER_BOUND[H]), float(STATE_UPPER_BOUND[H]) - self.robot.leg_length

    def _buried_spheres(self, x: FloatArray, terrain: Terrain) -> str:
        """Which collision spheres of state ``x`` lie deeper in ``terrain`` than their reset tolerance."""
        l1, l2, g = self.robot.thigh_length, self.robot.shank_length, self.config.geometry
        h, phi_h, phi_k = float(x[H]), float(x[PHI_H]), float(x[PHI_K])
        knee = (l1 * math.sin(phi_h), h - l1 * math.cos(phi_h))
        foot = (knee[0] + l2 * math.sin(phi_h - phi_k), knee[1] - l2 * math.cos(phi_h - phi_k))
        buried = []
        limb, foot_tolerance = LIMB_RESET_PENETRATION_TOLERANCE_M, RESET_PENETRATION_TOLERANCE_M
        for name, (px, pz), radius, tolerance in (("hip", (0.0, h), g.hip_radius, limb),
                                                  ("knee", knee, g.knee_radius, limb),
                                                  ("foot", foot, g.foot_radius, foot_tolerance)):
            depth = radius - float(terrain.signed_distance(px, pz))
            if depth > tolerance:
                buried.append(f"{name} {1e3 * depth:.1f} mm into the floor")
        return ", ".join(buried)

    def reset_problems(self, state: Sequence[float] | FloatArray) -> list[str]:
        """Why the robot cannot be put in ``state`` (6 or 7 entries, c ignored): empty when it can.

        The state must be finite, within the physical envelope of ``hopper_common.state`` (rail
        range, joint angles, velocity bounds) and no collision sphere deeper in the floor than
        ``RESET_PENETRATION_TOLERANCE_M`` (foot) or ``LIMB_RESET_PENETRATION_TOLERANCE_M`` (knee, hip).
        """
        x = np.asarray(state, dtype=float).reshape(-1)
        if x.shape not in ((STATE_DIM,), (STATE_DIM - 1,)):
            return [f"reset state must have 6 or 7 entries, got shape {x.shape}"]
        problems = [f"{STATE_FIELDS[i]} is {x[i]} (non-finite)" for i in np.flatnonzero(~np.isfinite(x[:6]))]
        if problems:
            return problems
        for i in np.flatnonzero((x[:6] < STATE_LOWER_BOUND[:6]) | (x[:6] > STATE_UPPER_BOUND[:6])):
            problems.append(f"{STATE_FIELDS[i]} = {x[i]:.6g} outside [{STATE_LOWER_BOUND[i]:g}, {STATE_UPPER_BOUND[i]:g}]")
        if not problems:
            buried = self._buried_spheres(x, self._terrain)
            if buried:
                problems.append(buried)
        return problems

    # ------------------------------------------------------------------ reset
    def reset(self, state: Sequence[float] | FloatArray | None = None) -> FloatArray:
        """Put the robot in ``state`` (7-D with c ignored, or 6-D); default x0^1. Returns the state.

        The time, failure latch and foot force restart; c is 1 iff the foot touches the floor.
        A state :meth:`reset_problems` refuses raises ValueError naming the problems and leaves
        the simulator as it was (PyBullet is not touched: a reset to 1e300 broke its broadphase
        for good).
        """
        x = np.array(X0_1 if state is None else state, dtype=float).reshape(-1)
        problems = self.reset_problems(x)
        if problems:
            raise ValueError("cannot reset to this state: " + "; ".join(problems))
        if self.rail_hold is not None:
            hold_rail(self, None)  # a reset takes the robot off the test stand
        c = self._client
        positions = (x[H], x[PHI_H], x[PHI_K])
        velocities = (x[H_DOT], x[PHI_H_DOT], x[PHI_K_DOT])
        for j, q, v in zip(ALL_JOINTS, positions, velocities):
            pb.resetJointState(self._body, j, float(q), float(v), physicsClientId=c)
        self._clear_contact_cache()
        # What the first substep starts from; every later read comes from the substep before.
        self._joint_states = pb.getJointStates(self._body, ALL_JOINTS, physicsClientId=c)
        self._steps = 0
        self._failure = None
        self._foot_force = 0.0
        self.applied_torque = np.zeros(2)
        self.torque_clamped = np.zeros(2, dtype=bool)
        self._state = np.array([*x[:6], 0.0])
        self._state[CONTACT] = float(self._foot_touches())
        self._update_failure()
        return self.state

    def _clear_contact_cache(self) -> None:
        """Drop the persistent contact manifolds (and their warm-start impulses).

        Removing the broadphase pair is the only public way: move the floor out of reach, run
        collision detection (Bullet frees manifolds of pairs that no longer overlap), move it back.
        """
        c = self._client
        pos, orn = pb.getBasePositionAndOrientation(self._ground, physicsClientId=c)
        pb.resetBasePositionAndOrientation(self._ground, (0.0, 0.0, -1e4), (0, 0, 0, 1), physicsClientId=c)
        pb.performCollisionDetection(physicsClientId=c)
        pb.resetBasePositionAndOrientation(self._ground, pos, orn, physicsClientId=c)
        # Fresh manifold points (no impulses yet) so the first substep sees the contact.
        pb.performCollisionDetection(physicsClientId=c)

    def _foot_touches(self) -> bool:
        closest = pb.getClosestPoints(
            self._body, self._ground, GROUND_CONTACT_TOLERANCE_M, linkIndexA=SHANK_LINK,
            physicsClientId=self._client,
        )
        return len(closest) > 0

    # ------------------------------------------------------------------- step
    def step(self, torque: Sequence[float] | FloatArray) -> FloatArray:
        """Advance one step (a control step unless ``substeps_per_step`` says otherwise) with
        (hip, knee) torques [N m]; returns the new state.

        Action noise (if configured) is added first, then the torques are clamped to +-max_torque;
        ``applied_torque`` and ``torque_clamped`` report what was applied.
        """
        try:
            u_h, u_k = (float(v) for v in torque)  # plain floats: numpy costs ~10 us a step here
        except (TypeError, ValueError):
            raise ValueError(f"torque must have 2 entries (hip, knee), got {torque!r}") from None
        if not (math.isfinite(u_h) and math.isfinite(u_k)):
            raise ValueError(f"torque must be finite, got {[u_h, u_k]}")
        if self.config.action_noise > 0.0:
            noise = self._rng.normal(0.0, math.sqrt(self.config.action_noise), size=2)
            u_h, u_k = u_h + float(noise[0]), u_k + float(noise[1])
        limit = self.robot.max_torque
        self.torque_clamped = np.array([abs(u_h) > limit, abs(u_k) > limit])
        u_h, u_k = min(max(u_h, -limit), limit), min(max(u_k, -limit), limit)
        self.applied_torque = np.array([u_h, u_k])
        if self.config.torque_scale != 1.0:  # the host never sees this error: applied_torque stays the command
            u_h, u_k = u_h * self.config.torque_scale, u_k * self.config.torque_scale
        if self.rail_hold is not None:
            substeps_held(self, u_h, u_k)
        elif self.config.damping == "mixed":
            self._substeps_mixed(u_h, u_k)
        else:
            self._substeps_explicit(u_h, u_k)
        self._steps += 1
        self._read_state()
        self._update_failure()
        return self.state

    def _substeps_mixed(self, u_h: float, u_k: float) -> None:
        """Backward-Euler damping while nothing touches the floor, explicit damping in contact.

        In flight the free mass matrix is the right one for the implicit solve. In contact it is
        not: the floor constraint raises the effective inertia, and the free-space solve then
        over-damps the push-off (the apex of the scripted hop came out 30 % low at 1 ms). Explicit
        damping is stable in contact because constraints only raise the inertia; the largest
        damping rate of M^-1 D with the foot on the floor is 2420 1/s (foot sliding, 740 1/s
        sticking) for ``sim``, so dt < 0.83 ms keeps it stable.

        Cost: a substep is one stepSimulation plus the fewest calls the scheme needs (joint states,
        the mass matrix in flight, the torques), all with positional arguments (PyBullet's keyword
        parsing costs ~0.5 us a call; the torque call then needs ``_UNUSED_TARGETS`` in the target
        and gain slots, which TORQUE_CONTROL ignores), and the joint states read after a substep
        serve the next one and the step's state (:meth:`_read_state`), so no read is repeated.
        """
        body, c, dt = self._body, self._client, self._dt
        d_h, d_k = self.robot.joint_damping
        get_states, mass_matrix = pb.getJointStates, pb.calculateMassMatrix
        set_torques, step, torque_mode = pb.setJointMotorControlArray, pb.stepSimulation, pb.TORQUE_CONTROL
        joints, actuated, unused = ALL_JOINTS, ACTUATED_JOINTS, _UNUSED_TARGETS
        sin, cos = math.sin, math.cos
        l1, l2 = self.robot.thigh_length, self.robot.shank_length
        n_x, n_z = self._terrain.normal
        floor = self._terrain.floor_height
        g = self.config.geometry
        # Geometry instead of getContactPoints (half the cost): a sphere within this of the floor
        # is treated as touching.
        foot_reach, knee_reach, hip_reach = (r + TOUCH_MARGIN_M for r in (g.foot_radius, g.knee_radius, g.hip_radius))
        dtd_h, dtd_k = dt * d_h, dt * d_k
        (q0, v0, _, _), (q1, v1, _, _), (q2, v2, _, _) = joint_states = self._joint_states
        for _ in range(self._n_sub):
            knee_x = l1 * sin(q1)
            knee_z = q0 - l1 * cos(q1) - floor
            if (  # the foot first: in contact it is the one that touches
                (knee_x + l2 * sin(q1 - q2)) * n_x + (knee_z - l2 * cos(q1 - q2)) * n_z < foot_reach
                or knee_x * n_x + knee_z * n_z < knee_reach
                or (q0 - floor) * n_z < hip_reach
            ):
                set_torques(body, actuated, torque_mode, unused, unused, (u_h - d_h * v1, u_k - d_k * v2), unused, unused, c)
            else:
                (m00, m01, m02), (_, m11, m12), (_, _, m22) = mass_matrix(body, (q0, q1, q2), 0, c)  # flags 0: fixed base
                # (M + dt D) v+ = M v + dt tau, tau_damping = -D v+, by Cramer's rule.
                w0 = m00 * v0 + m01 * v1 + m02 * v2
                w1 = m01 * v0 + m11 * v1 + m12 * v2 + dt * u_h
                w2 = m02 * v0 + m12 * v1 + m22 * v2 + dt * u_k
                a11, a22 = m11 + dtd_h, m22 + dtd_k
                c01 = m02 * m12 - m01 * a22
                c02 = m01 * m12 - m02 * a11
                c12 = m01 * m02 - m00 * m12
                det = m00 * (a11 * a22 - m12 * m12) + m01 * c01 + m02 * c02
                tau_h = u_h - d_h * (c01 * w0 + (m00 * a22 - m02 * m02) * w1 + c12 * w2) / det
                tau_k = u_k - d_k * (c02 * w0 + c12 * w1 + (m00 * a11 - m01 * m01) * w2) / det
                set_torques(body, actuated, torque_mode, unused, unused, (tau_h, tau_k), unused, unused, c)
            step(c)
            (q0, v0, _, _), (q1, v1, _, _), (q2, v2, _, _) = joint_states = get_states(body, joints, c)
        self._joint_states = joint_states

    def _substeps_explicit(self, u_h: float, u_k: float) -> None:
        """Damping from the previous substep's velocity: unstable above ~0.78 ms for ``sim``."""
        body, c = self._body, self._client
        d_h, d_k = self.robot.joint_damping
        get_states, set_torques, step = pb.getJointStates, pb.setJointMotorControlArray, pb.stepSimulation
        joints, actuated, torque_mode, unused = ALL_JOINTS, ACTUATED_JOINTS, pb.TORQUE_CONTROL, _UNUSED_TARGETS
        _, (_, v1, _, _), (_, v2, _, _) = joint_states = self._joint_states
        for _ in range(self._n_sub):
            set_torques(body, actuated, torque_mode, unused, unused, (u_h - d_h * v1, u_k - d_k * v2), unused, unused, c)
            step(c)
            _, (_, v1, _, _), (_, v2, _, _) = joint_states = get_states(body, joints, c)
        self._joint_states = joint_states

    def _read_state(self) -> None:
        """The state after a step from the joint states its last substep read."""
        (q0, v0, _, _), (q1, v1, _, _), (q2, v2, _, _) = self._joint_states
        contacts = pb.getContactPoints(self._body, self._ground, SHANK_LINK, -2, self._client)  # -2: any link of the floor
        force = 0.0
        for point in contacts:
            force += point[9]
        self._foot_force = force
        self._state = np.array(
            [q0, v0, q1, v1, q2, v2, 1.0 if force > self.config.contact_threshold else 0.0]
        )

    def _update_failure(self) -> None:
        """Scalar geometry of :func:`hopper_sim.geometry.leg_points` (numpy costs 10x here)."""
        if self._failure is not None:
            return
        h, phi_h = float(self._state[H]), float(self._state[PHI_H])
        geometry, terrain = self.config.geometry, self._terrain
        n_x, n_z = terrain.normal
        knee_x = self.robot.thigh_length * math.sin(phi_h)
        knee_z = h - self.robot.thigh_length * math.cos(phi_h) - terrain.floor_height
        if knee_x * n_x + knee_z * n_z < geometry.knee_radius + GROUND_CONTACT_TOLERANCE_M:
            self._failure = "knee_ground_contact"
        elif (h - terrain.floor_height) * n_z < geometry.hip_radius + GROUND_CONTACT_TOLERANCE_M:
            self._failure = "hip_ground_contact"
        elif h - terrain.floor_height < self.config.fall_height:
            self._failure = "fall"

    # ---------------------------------------------------------- conveniences
    def rollout(
        self, actions: FloatArray, initial_state: FloatArray | None = None
    ) -> FloatArray:
        """Reset to ``initial_state`` (default x0^1) and apply ``actions`` (T, 2); states (T+1, 7)."""
        a = np.asarray(actions, dtype=float)
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"actions must have shape (T, 2), got {a.shape}")
        states = np.empty((a.shape[0] + 1, STATE_DIM))
        states[0] = self.reset(initial_state)
        for t, u in enumerate(a):
            states[t + 1] = self.step(u)
        return states

    def mass_matrix(self) -> FloatArray:
        """Joint-space inertia M(q) (rail, hip, knee) at the current configuration."""
        q = [float(self._state[H]), float(self._state[PHI_H]), float(self._state[PHI_K])]
        return np.array(pb.calculateMassMatrix(self._body, q, physicsClientId=self._client))

    def closest_ground_distance(self, link: int = SHANK_LINK, max_distance: float = 0.05) -> float:
        """Signed distance between a link's collision sphere and the floor (negative = penetration)."""
        points = pb.getClosestPoints(
            self._body, self._ground, max_distance, linkIndexA=link, physicsClientId=self._client
        )
        return min((p[8] for p in points), default=math.inf)


__all__ = [
    "FALL_HIP_HEIGHT_M",
    "Failure",
    "HopperSimulator",
    "SimConfig",
    "Terrain",
    "KNEE_JOINT",
]
