"""Base height and rate from the rail ADC: a Kalman filter of (h, h_dot) at the board's rate
(:class:`HeightFilter`), used by :class:`hopper_driver.driver_core.DriverCore`.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from hopper_common.robot import RobotParameters
from hopper_common.urdf import CollisionGeometry

from .conversions import FloatArray
from .driver_config import DriverConfig


@dataclass
class _HeightSample:
    """One ADC sample as the height filter saw it; ``trusted`` falls when a later contact-flag
    change says the foot may already have done what the flag reports only now."""

    t: float
    height: float
    contact: bool
    ballistic: bool  # no foot force and the recent heights fit a free fall
    kinematic_rate: float
    trusted: bool = True


@dataclass
class _KalmanState:
    t: float = -math.inf
    h: float = 0.0
    v: float = 0.0
    p: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 100.0)  # P00, P01, P10, P11


class HeightFilter:
    """Kalman filter of (h, h_dot) from the rail-height ADC at the board's rate.

    The ADC gives only h, and differencing 1 kHz samples of a sub-millimetre-noisy sensor gives
    h_dot noise of ~0.1 m/s. The filter's process model is free fall in flight (h_ddot = -g, small
    process noise) and an unmodelled acceleration in stance, where the leg kinematics measure h_dot
    instead: with the foot fixed on the floor, foot height = h - l1 cos(phi_h) - l2 cos(phi_h - phi_k)
    is constant, so h_dot = -l1 sin(phi_h) phi_h_dot - l2 sin(phi_h - phi_k) (phi_h_dot - phi_k_dot).
    No foot force does not always mean flight: a fallen robot rests on its hip or knee. A quadratic
    fit of the last ``FIT_SAMPLES`` heights tells free fall (h_ddot near -g) from support; supported,
    the model is the stance one without the kinematic measurement.

    The contact flag lags the foot by up to ``DriverConfig.contact_flag_lag_s`` (5 ms, see
    :mod:`hopper_driver.adc_stuck`). Right before a lift-off the flag still reports stance while the
    foot already rises with the folding leg, and the kinematics then read the base falling at
    1 m/s; right before a touch-down the free-fall model runs while the foot already brakes the
    base. So, as in :class:`hopper_driver.adc_stuck.AdcStuckCheck`, samples settle into the filter
    only once they are that old, and a flag change marks the pending ones untrusted: they keep their
    height, but neither the kinematic rate nor the free-fall model (a zero-mean acceleration with the
    stance noise covers both). The published estimate is the settled state run through the pending
    samples, rebuilt only when a flag change re-labels them. After a rising flag the kinematic rate
    stays out for ``DriverConfig.joint_rate_window_s`` more: the board's joint rates are encoder
    differences over that span, so until then they still carry the leg's swing in flight (at a
    touch-down they read the base rising at 0 m/s while it sinks at 0.65 m/s).
    """

    GRAVITY = 9.81
    FIT_SAMPLES = 30
    FIT_EVERY = 10

    def __init__(self, config: DriverConfig, robot: RobotParameters, geometry: CollisionGeometry = CollisionGeometry()) -> None:
        self.config = config
        self.l1, self.l2 = robot.thigh_length, robot.shank_length
        self.geometry = geometry
        self.flag_lag_s = config.contact_flag_lag_s
        self.rate_window_s = config.joint_rate_window_s
        self.reset()

    def reset(self) -> None:
        self._settled = _KalmanState()
        self._live = _KalmanState()
        self._pending: deque[_HeightSample] = deque()
        self._last_contact: bool | None = None
        self._kinematics_from = -math.inf  # stance samples before this carry flight joint rates
        self.free_fall = True  # without foot contact: falling freely (True) or resting on something
        self._recent: deque[tuple[float, float]] = deque(maxlen=self.FIT_SAMPLES)
        self._since_fit = 0

    @property
    def t(self) -> float:
        return self._live.t

    @property
    def h(self) -> float:
        return self._live.h

    @property
    def v(self) -> float:
        return self._live.v

    def _update_free_fall(self, t: float, height: float) -> None:
        self._recent.append((t, height))
        self._since_fit += 1
        if len(self._recent) < self.FIT_SAMPLES or self._since_fit < self.FIT_EVERY:
            return
        self._since_fit = 0
        times, heights = np.array(self._recent).T
        times = times - times[-1]
        if times[0] > -1e-4:
            return
        accel = 2.0 * float(np.polyfit(times, heights, 2)[0])
        self.free_fall = accel < -0.5 * self.GRAVITY

    def _ballistic(self, contact: bool) -> bool:
        return not contact and self.free_fall

    def update(self, t: float, height: float, contact: bool, angles: FloatArray, rates: FloatArray) -> None:
        self._update_free_fall(t, height)
        changed = self.observe_contact(t, contact)
        sample = _HeightSample(t, height, contact, self._ballistic(contact),
                               self.kinematic_rate(angles, rates) if contact else 0.0,
                               trusted=not changed and (not contact or t >= self._kinematics_from - 1e-9))
        self._pending.append(sample)
        self._step(self._live, sample)
        while self._pending and self._pending[0].t <= t - self.flag_lag_s + 1e-9:
            self._step(self._settled, self._pending.popleft())

    def observe_contact(self, t: float, contact: bool) -> bool:
        """The contact flag at ``t`` (also between ADC samples, as each OptoForce packet lands);
        on a change, the pending samples within the flag lag lose their trust and the published
        estimate is rebuilt without them. Returns whether the flag changed."""
        changed = self._last_contact is not None and contact != self._last_contact
        self._last_contact = contact
        if not changed:
            return False
        if contact:
            self._kinematics_from = t + self.rate_window_s
        relabelled = False
        for old in self._pending:
            if old.trusted and old.t > t - self.flag_lag_s + 1e-9:
                old.trusted = False
                relabelled = True
        if relabelled:
            self._live = replace(self._settled)
            for old in self._pending:
                self._step(self._live, old)
        return True

    def _step(self, state: _KalmanState, sample: _HeightSample) -> None:
        """One sample into ``state``: predict, the ADC height, and (trusted stance) the kinematic rate."""
        cfg = self.config
        t, height = sample.t, sample.height
        ballistic = sample.ballistic and sample.trusted
        # (Re)start on the first sample, after a gap, or on a jump no hop can make in one sample.
        if not math.isfinite(state.t) or t - state.t > 0.1 or abs(height - self._extrapolate(state, t, ballistic)[0]) > 0.05:
            state.t, state.h, state.v = t, height, 0.0
            state.p = (cfg.height_noise_m**2, 0.0, 0.0, 1.0)
        dt = t - state.t
        p00, p01, p10, p11 = state.p
        if dt > 0:
            accel = -self.GRAVITY if ballistic else 0.0
            q = (cfg.flight_accel_noise if ballistic else cfg.stance_accel_noise) ** 2
            state.h += state.v * dt + 0.5 * accel * dt * dt
            state.v += accel * dt
            p00 = p00 + dt * (p10 + p01) + dt * dt * p11 + q * dt**4 / 4
            p01 = p01 + dt * p11 + q * dt**3 / 2
            p10 = p10 + dt * p11 + q * dt**3 / 2
            p11 = p11 + q * dt * dt
            state.t = t
        s = p00 + cfg.height_noise_m**2
        k0, k1 = p00 / s, p10 / s
        innovation = height - state.h
        state.h += k0 * innovation
        state.v += k1 * innovation
        p00, p01, p10, p11 = (1 - k0) * p00, (1 - k0) * p01, p10 - k1 * p00, p11 - k1 * p01
        if sample.contact and sample.trusted:
            s = p11 + cfg.kinematic_rate_noise**2
            k0, k1 = p01 / s, p11 / s
            innovation = sample.kinematic_rate - state.v
            state.h += k0 * innovation
            state.v += k1 * innovation
            p00, p01, p10, p11 = p00 - k0 * p10, p01 - k0 * p11, (1 - k1) * p10, (1 - k1) * p11
        state.p = (p00, p01, p10, p11)

    def kinematic_height(self, angles: FloatArray) -> float:
        """Base height above the foot; with the foot on the floor, h minus the foot's height."""
        phi_h, phi_k = float(angles[0]), float(angles[1])
        return self.l1 * math.cos(phi_h) + self.l2 * math.cos(phi_h - phi_k)

    def lowest_point_depth(self, angles: FloatArray, kinematic_height: float) -> float:
        """How far below the base's centre the robot's lowest point is: the bottom of the hip, knee or
        foot collision sphere (:class:`hopper_common.urdf.CollisionGeometry`); ``kinematic_height`` is
        :meth:`kinematic_height` of the same angles (the ADC path has it already)."""
        g = self.geometry
        knee = self.l1 * math.cos(float(angles[0]))
        return max(g.hip_radius, knee + g.knee_radius, kinematic_height + g.foot_radius)

    def kinematic_rate(self, angles: FloatArray, rates: FloatArray) -> float:
        """h_dot of the base with the foot fixed on the floor."""
        phi_h, phi_k = float(angles[0]), float(angles[1])
        rate_h, rate_k = float(rates[0]), float(rates[1])
        return -self.l1 * math.sin(phi_h) * rate_h - self.l2 * math.sin(phi_h - phi_k) * (rate_h - rate_k)

    @classmethod
    def _extrapolate(cls, state: _KalmanState, t: float, ballistic: bool) -> tuple[float, float]:
        dt = max(0.0, t - state.t) if math.isfinite(state.t) else 0.0
        accel = -cls.GRAVITY if ballistic else 0.0
        return state.h + state.v * dt + 0.5 * accel * dt * dt, state.v + accel * dt

    def estimate(self, t: float, contact: bool) -> tuple[float, float]:
        """(h, h_dot) extrapolated to ``t`` without changing the filter."""
        return self._extrapolate(self._live, t, self._ballistic(contact))


