"""Identify the joint damping (and the motors' torque scale) from a test-stand excitation.

The excitation (:class:`Excitation`, run by ``excite``): the base clamped on the rail
(``driver_node emulate:=true emulator_test_stand:=H``, or the robot's stand), the joints swinging in
the air, each tracking a sum of sines with a soft PD loop plus a square-wave torque, so that the
torque, the joint rate and the gravity load vary independently. Nothing in it depends on the damping.

The model (:mod:`hopper_sim.stand`, the simulator's rigid-body model): with the base held,

    M(q) q_dd + C(q, q_d) q_d + G(q) = s tau - D q_d,   D = diag(d_hip, d_knee).

Integrated over one control period k (states k -> k+1, the command held between them), with the
integrals of q_d taken exactly from the encoders (``Delta q``) so no velocity is differentiated twice:

    y_k = M(q_m) Delta q_d + T (C q_d + G)(q_m, q_d,m) = s T tau_k - D Delta q_k,

``q_m`` the interval's midpoint. That is linear in (s, d_hip, d_knee): one least-squares problem over
both joints (s is shared). The command reaches the motors a fraction ``lag`` of a period late
(bus and driver); the torque held over interval k is then (1 - lag) tau_k + lag tau_{k-1}, and ``lag``
is the one on a grid with the smallest residual. Uncertainties are the spread of a moving-block
bootstrap over the intervals (blocks keep the residuals' correlation in time); they cover the noise,
not the model's own error. On the CAN-level emulator that error is the larger one: the board's
velocity (an encoder difference over 4 ms) lags the true rate, which biases the hip damping low by a
few per cent (fitted on the emulator's true states instead, the estimates land within 1 %). A parameter whose
relative uncertainty exceeds ``max_relative_std`` is reported as not identifiable from the data; an
unidentifiable torque scale is fixed at 1 and the damping re-fitted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from hopper_common.robot import PLAUSIBLE_JOINT_DAMPING, RobotParameters
from hopper_common.state import CONTACT, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, H

FloatArray = NDArray[np.float64]
JOINTS = ("hip", "knee")
# The base counts as clamped when its height varies less than this over a bag [m].
CLAMP_TOLERANCE_M = 0.002
# Intervals closer than this to a joint stop are left out (the stops' torque is not in the model) [rad].
STOP_MARGIN_RAD = 0.1
MIN_INTERVALS = 100  # 1 s at 100 Hz
MIN_TORQUE_RMS = 0.005  # [N m] below this the commands say nothing about the torque scale


@dataclass(frozen=True)
class Excitation:
    """The test-stand excitation: a soft PD loop around sums of sines, plus square-wave torques.

    The angles stay well inside the joint stops (hip -1.0..2.8, knee -0.5..3.0 rad). Torques
    stay below ``torque_limit`` [N m] so the motors never saturate (a clipped torque would bias s).
    """

    duration_s: float = 4.0  # four values' identification in 16 s of robot time
    center: tuple[float, float] = (0.9, 1.4)  # [rad] hip, knee
    amplitude: tuple[float, float] = (0.6, 0.7)  # [rad] of the reference, per joint
    frequencies_hz: tuple[float, ...] = (0.31, 0.73, 1.37)
    kp: tuple[float, float] = (0.25, 0.06)  # [N m / rad]
    kd: tuple[float, float] = (0.004, 0.0008)  # [N m s / rad]
    square_torque: tuple[float, float] = (0.06, 0.02)  # [N m]
    square_hz: tuple[float, float] = (2.9, 4.1)
    torque_limit: float = 0.35
    ramp_s: float = 0.5  # the reference starts at the current posture and blends in

    def __post_init__(self) -> None:
        if not (0.5 <= self.duration_s <= 60.0):
            raise ValueError(f"excitation duration_s must be in [0.5, 60] s, not {self.duration_s!r}")
        if not (0.0 < self.torque_limit <= 0.6):
            raise ValueError(f"excitation torque_limit must be in (0, 0.6] N m, not {self.torque_limit!r}")

    def reference(self, t: float) -> tuple[FloatArray, FloatArray]:
        """Reference angles and rates (hip, knee) at time ``t`` [s] after the start."""
        f = np.asarray(self.frequencies_hz)
        phase = 2 * np.pi * f * t
        q = np.empty(2)
        qd = np.empty(2)
        for j in range(2):
            shift = 1.3 * j  # the joints out of phase
            q[j] = self.center[j] + self.amplitude[j] / len(f) * float(np.sum(np.sin(phase + shift)))
            qd[j] = self.amplitude[j] / len(f) * float(np.sum(2 * np.pi * f * np.cos(phase + shift)))
        return q, qd

    def torque(self, t: float, q: Sequence[float], qd: Sequence[float], start: Sequence[float]) -> FloatArray:
        """The command (hip, knee) [N m] at ``t`` for joint angles ``q`` and rates ``qd``; ``start``
        is the posture at t = 0 (the reference blends from it over ``ramp_s``)."""
        ref, ref_d = self.reference(t)
        blend = min(1.0, t / self.ramp_s) if self.ramp_s > 0 else 1.0
        ref = blend * ref + (1 - blend) * np.asarray(start, dtype=float)
        ref_d = blend * ref_d
        kp, kd = np.asarray(self.kp), np.asarray(self.kd)
        square = np.asarray(self.square_torque) * np.sign(np.sin(2 * np.pi * np.asarray(self.square_hz) * t)) * blend
        u = kp * (ref - np.asarray(q, dtype=float)) + kd * (ref_d - np.asarray(qd, dtype=float)) + square
        return np.clip(u, -self.torque_limit, self.torque_limit)


@dataclass(frozen=True)
class Estimate:
    name: str
    value: float
    std: float
    identified: bool
    note: str = ""

    def line(self) -> str:
        if not self.identified:
            return f"{self.name}: not identifiable from these bags ({self.note})"
        rel = f" ({100 * self.std / abs(self.value):.1f} %)" if self.value else ""
        return f"{self.name} = {self.value:.5g} +- {self.std:.2g}{rel}" + (f"  [{self.note}]" if self.note else "")


@dataclass(frozen=True)
class Identification:
    damping: tuple[Estimate, Estimate]
    torque_scale: Estimate
    lag: float  # fraction of a control period the torque arrives late
    intervals: int
    duration_s: float
    residual_rms: float  # [N m s] of the integrated equation
    warnings: tuple[str, ...] = field(default_factory=tuple)

    def lines(self) -> list[str]:
        out = [f"{self.intervals} intervals ({self.duration_s:.2f} s of test-stand data), torque lag "
               f"{self.lag:.2f} of a period, residual rms {self.residual_rms:.3g} N m s"]
        out += [e.line() for e in (*self.damping, self.torque_scale)]
        out.append("+- is the block-bootstrap spread over the data (noise); model error is not in it")
        return out + [f"warning: {w}" for w in self.warnings]


@dataclass
class StandData:
    """Consecutive test-stand intervals: states k, k+1 and commands k, k-1 (all in the bag's order)."""

    q0: FloatArray  # (n, 2)
    q1: FloatArray
    qd0: FloatArray
    qd1: FloatArray
    tau: FloatArray  # (n, 2) command held from state k
    tau_prev: FloatArray  # (n, 2) the command before it
    dt: FloatArray  # (n,)
    segment: NDArray[np.int64]  # (n,) which bag/episode

    @property
    def count(self) -> int:
        return len(self.dt)


class NotIdentifiable(ValueError):
    """The data cannot identify anything (no stand data, too short, no motion); the message says why."""


def stand_intervals(states: FloatArray, commands: FloatArray, stamps_ns: NDArray[np.int64], name: str,
                    segment: int = 0) -> tuple[StandData, list[str]]:
    """The usable intervals of one episode (states (T+1, 7), commands (T, 2)), and notes on what was dropped.

    Refuses (NotIdentifiable) an episode whose base moved: it was not recorded on the test stand.
    """
    states = np.asarray(states, dtype=float)
    if len(states) < 3:
        raise NotIdentifiable(f"{name}: {len(states)} states, too short")
    spread = float(np.ptp(states[:, H]))
    if spread > CLAMP_TOLERANCE_M or np.any(states[:, CONTACT] > 0):
        raise NotIdentifiable(f"{name}: the base moved {1e3 * spread:.1f} mm or the foot touched: not a test-stand "
                              "recording (identify needs the base clamped: driver_node emulator_test_stand:=H, then excite)")
    q = states[:, [PHI_H, PHI_K]]
    qd = states[:, [PHI_H_DOT, PHI_K_DOT]]
    dt = np.diff(stamps_ns).astype(float) * 1e-9
    k = np.arange(1, len(commands))  # interval k needs the command before it
    period = float(np.median(dt))
    keep = np.abs(dt[k] - period) < 0.2 * period  # a lost state breaks the interval
    near_stop = np.zeros(len(k), dtype=bool)
    for j, (lo, hi) in enumerate(((-1.0, 2.8), (-0.5, 3.0))):
        for qq in (q[k, j], q[k + 1, j]):
            near_stop |= (qq < lo + STOP_MARGIN_RAD) | (qq > hi - STOP_MARGIN_RAD)
    notes = []
    if np.any(~keep):
        notes.append(f"{name}: {int(np.sum(~keep))} intervals with a missing state left out")
    if np.any(near_stop & keep):
        notes.append(f"{name}: {int(np.sum(near_stop & keep))} intervals near a joint stop left out")
    k = k[keep & ~near_stop]
    data = StandData(q[k], q[k + 1], qd[k], qd[k + 1], commands[k], commands[k - 1], dt[k],
                     np.full(len(k), segment, dtype=np.int64))
    return data, notes


def concatenate(parts: Sequence[StandData]) -> StandData:
    return StandData(*(np.concatenate([getattr(p, f) for p in parts]) for f in
                       ("q0", "q1", "qd0", "qd1", "tau", "tau_prev", "dt", "segment")))


def integrated_model(data: StandData, inverse_dynamics) -> tuple[FloatArray, FloatArray]:
    """``y`` (n, 2): the rigid-body side of the integrated equation; ``dq`` (n, 2): the angle changes.

    ``inverse_dynamics(q, qd, qdd)`` is the clamped-base model's (n, 2) torques without damping.
    """
    dt = data.dt[:, None]
    q_m, qd_m = 0.5 * (data.q0 + data.q1), 0.5 * (data.qd0 + data.qd1)
    y = inverse_dynamics(q_m, qd_m, (data.qd1 - data.qd0) / dt) * dt
    return y, data.q1 - data.q0


def _design(data: StandData, y: FloatArray, dq: FloatArray, lag: float, fixed_scale: float | None
            ) -> tuple[FloatArray, FloatArray]:
    """Rows (hip intervals, then knee intervals) of  y = s T tau_eff - d_j dq  in (s, d_hip, d_knee)."""
    tau = ((1.0 - lag) * data.tau + lag * data.tau_prev) * data.dt[:, None]
    n = data.count
    a = np.zeros((2 * n, 3))
    a[:n, 0], a[n:, 0] = tau[:, 0], tau[:, 1]
    a[:n, 1], a[n:, 2] = -dq[:, 0], -dq[:, 1]
    b = np.concatenate([y[:, 0], y[:, 1]])
    if fixed_scale is not None:
        b = b - fixed_scale * a[:, 0]
        a = a[:, 1:]
    return a, b


def _solve(a: FloatArray, b: FloatArray, n: int) -> tuple[FloatArray, FloatArray]:
    """Least squares with each joint's rows weighted by its residual spread (the knee's torques are smaller)."""
    weights = np.ones(2 * n)
    for _ in range(2):
        theta = np.linalg.lstsq(a * weights[:, None], b * weights, rcond=None)[0]
        r = b - a @ theta
        for rows in (slice(0, n), slice(n, 2 * n)):
            weights[rows] = 1.0 / max(float(np.std(r[rows])), 1e-12)
    return theta, r


def fit_stand(data: StandData, inverse_dynamics, *, rng: np.random.Generator, fixed_scale: float | None = None,
              lags: Sequence[float] = tuple(np.linspace(0.0, 1.0, 21)), bootstrap: int = 300, block: int = 25,
              max_relative_std: float = 0.2, max_scale_std: float = 0.05) -> Identification:
    """Least-squares damping (and torque scale unless ``fixed_scale``) with block-bootstrap uncertainties."""
    n = data.count
    if n < MIN_INTERVALS:
        raise NotIdentifiable(f"{n} usable test-stand intervals ({float(np.sum(data.dt)):.2f} s): at least "
                              f"{MIN_INTERVALS} are needed; record a longer excitation")
    y, dq = integrated_model(data, inverse_dynamics)
    motion = np.sqrt(np.mean(dq ** 2, axis=0)) / np.median(data.dt)
    best = None
    for lag in lags:
        a, b = _design(data, y, dq, float(lag), fixed_scale)
        theta, r = _solve(a, b, n)
        # Gaussian likelihood with a variance per joint (floored: a leg at rest fits exactly).
        score = float(np.log(max(float(np.std(r[:n])), 1e-300)) + np.log(max(float(np.std(r[n:])), 1e-300)))
        if best is None or score < best[0]:
            best = (score, float(lag), theta, r)
    _, lag, theta, r = best
    a, b = _design(data, y, dq, lag, fixed_scale)
    starts = np.arange(0, max(1, n - block + 1))
    draws = np.empty((bootstrap, len(theta)))
    for i in range(bootstrap):
        picks = rng.choice(starts, size=int(math.ceil(n / block)))
        idx = (picks[:, None] + np.arange(block)[None, :]).ravel()
        idx = idx[idx < n][:n]
        rows = np.concatenate([idx, idx + n])
        draws[i] = _solve(a[rows], b[rows], len(idx))[0]
    std = draws.std(axis=0)
    if fixed_scale is None:
        scale_value, scale_std, d_values, d_std = float(theta[0]), float(std[0]), theta[1:], std[1:]
    else:
        scale_value, scale_std, d_values, d_std = fixed_scale, 0.0, theta, std
    damping = []
    low, high = PLAUSIBLE_JOINT_DAMPING
    for j, joint in enumerate(JOINTS):
        value, spread = float(d_values[j]), float(d_std[j])
        if motion[j] < 0.2:
            damping.append(Estimate(f"{joint} damping [N m s/rad]", value, spread, False,
                                    f"the {joint} hardly moved ({motion[j]:.2f} rad/s rms): no excitation"))
            continue
        ok = value > 0 and spread <= max_relative_std * value
        note = "" if ok else f"uncertainty {spread:.2g} exceeds {100 * max_relative_std:.0f} % of {value:.3g}"
        if ok and not (0.5 * low <= value <= 2 * high):
            note = f"outside the plausible {low}-{high} N m s/rad"
        damping.append(Estimate(f"{joint} damping [N m s/rad]", value, spread, ok, note))
    if fixed_scale is None:
        torque_rms = float(np.sqrt(np.mean(data.tau ** 2)))
        if torque_rms < MIN_TORQUE_RMS:
            scale = Estimate("torque scale", scale_value, scale_std, False, f"no torque was commanded ({torque_rms:.2g} N m rms)")
        else:
            ok = scale_value > 0 and scale_std <= max_scale_std * scale_value
            scale = Estimate("torque scale", scale_value, scale_std, ok,
                             "" if ok else f"uncertainty {scale_std:.2g} exceeds {100 * max_scale_std:.0f} % of {scale_value:.3g}")
    else:
        scale = Estimate("torque scale", scale_value, 0.0, True, "fixed, not fitted")
    return Identification((damping[0], damping[1]), scale, lag, n, float(np.sum(data.dt)), float(np.sqrt(np.mean(r ** 2))))


def identify_stand(data: StandData, inverse_dynamics, *, rng: np.random.Generator, fit_scale: bool = True) -> Identification:
    """:func:`fit_stand` with the torque scale free; when the data cannot pin it, fixed at 1 and refitted."""
    if fit_scale:
        result = fit_stand(data, inverse_dynamics, rng=rng)
        if result.torque_scale.identified:
            return result
        refit = fit_stand(data, inverse_dynamics, rng=rng, fixed_scale=1.0)
        scale = Estimate("torque scale", result.torque_scale.value, result.torque_scale.std, False,
                         f"{result.torque_scale.note}; the damping is fitted with the scale fixed at 1")
        return Identification(refit.damping, scale, refit.lag, refit.intervals, refit.duration_s, refit.residual_rms)
    return fit_stand(data, inverse_dynamics, rng=rng, fixed_scale=1.0)


def identified_robot(base: RobotParameters, result: Identification, source: str) -> RobotParameters:
    """``base`` with the identified damping (a joint that was not identified keeps the base's value)."""
    damping = tuple(e.value if e.identified else base.joint_damping[j] for j, e in enumerate(result.damping))
    parts = [f"{JOINTS[j]} {e.value:.5g} +- {e.std:.2g}" if e.identified else f"{JOINTS[j]} not identified (base value)"
             for j, e in enumerate(result.damping)]
    return base.with_overrides({"joint_damping": damping,
                                "damping_source": f"unknown: identified ({', '.join(parts)}) from {source}"})
