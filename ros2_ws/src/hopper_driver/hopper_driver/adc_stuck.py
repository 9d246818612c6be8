"""Is the rail-height ADC stuck? Evidence that the base moved while the ADC value stayed frozen.

An honest ADC that reads one code for several samples says the base stayed within about one
converter step (0.8 mm for the 12-bit, 3.3 V input) of where it was when the value appeared. The
check asks a model where the base went meanwhile and calls the ADC stuck once the model puts the
base ``travel_m`` away from that start. The model must not be fooled by what the driver sees around
a foot contact:

* The contact flag lags the foot: the OptoForce samples every 3 ms (333 Hz) through its 150 Hz
  filter, so the flag rises and falls up to ~5 ms after the foot touches or leaves (measured on the
  emulated robot). Within ``contact_grace_s`` before a change of the flag the foot may already have
  done what the flag reports later: the flight model right before a touch-down (the foot stopped
  the base) and the stance model right before a lift-off (the foot was rising) are void. Samples
  therefore count only once they are ``contact_grace_s`` old, and the pending ones are dropped
  when the flag changes.
* Foot on the floor: base height - foot height = l1 cos(phi_h) + l2 cos(phi_h - phi_k), from the
  position frames, exactly. (The base rate of the stance kinematics needs the joint rates, which the
  board differences over several cycles and which spike at impact: integrating it reported 4.5 mm
  of travel for a base that moved 1 mm.)
* No foot force: the base flies or rests on something (a fallen robot on its hip or knee), so
  nothing but gravity and a floor under the hip or knee acts on the robot: the base accelerates
  between -g and 0. The rate at the start comes from the sensor's own samples before the value
  froze. A quadratic fit of the recent heights near -g, and well beyond what the ADC noise can
  fake on a resting base, is a free fall: the base moves ballistically from the rate fitted under
  gravity. Otherwise it starts at the slope of the last samples (zero for a resting base) and the
  evidence is the least travel of any acceleration in [-g, 0] (so a base rising slowly near its
  apex does not count as moving). The fitted rate counts ``RATE_SIGMAS`` standard deviations (from
  the ADC noise) closer to zero. The height filter's rate is not used: the stance kinematics feed
  it, also while the flag still claims a foot that has left.
* No foot force, and the robot's lowest point (hip, knee or foot sphere, from the frozen height and
  the leg angles) within ``floor_reach_m`` of the floor: the floor may have stopped the base, so
  only a rise counts as evidence. Without this a leg folding under a falling base, which lands on
  its hip sphere at 1.2 m/s, froze the ADC at h = 0.020 m and the fall's extrapolation tripped the
  check (1.00547 V, seen on the emulated robot; also at h = 0.105 m, the knee on the floor). A stuck
  ADC goes unnoticed there only while the robot lies on the floor, where its height is known anyway.

Several such segments of one frozen stretch (split by contact changes) add up. Pure Python, one
instance per driver, fed every ADC sample in arrival order.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

GRAVITY = 9.81


@dataclass
class _Sample:
    tau: float  # time since the stretch began, each sample counting at most the nominal period [s]
    t: float
    contact: bool
    kinematic_height: float
    valid: bool = True
    floor_may_stop: bool = False  # no foot force and a part of the robot within reach of the floor


class AdcStuckCheck:
    """Frozen-ADC evidence; :meth:`update` returns a reason once the model moved the base too far.

    ``travel_m``: base travel away from the frozen value's height that means the ADC is stuck.
    ``contact_grace_s``: how long the contact flag may lag the foot (see the module docstring).
    ``min_frozen_samples``: repeats of one value before it can count as stuck at all.
    ``nominal_period_s``: the board's ADC period. One sample never counts for more time, so frames
    queued during a host stall and read in a burst are not taken for motion the sensor missed.
    ``height_noise_m``: standard deviation of one ADC height sample (noise and quantisation).
    ``floor_reach_m``: how far above the floor (h = 0) the robot's lowest point may be while the floor
    can still stop the base (height calibration and ADC noise, a floor that is not quite level).
    """

    HISTORY = 60  # samples for the free-fall fit (60 ms at 1 kHz)
    FREE_FALL_SIGMAS = 4.0  # a free fall's fitted acceleration is this many standard deviations below 0
    RATE_SIGMAS = 2.0  # the flight rate counts this many standard deviations less
    SLOPE_SAMPLES = 10  # samples for the rate of a base that is not falling freely

    def __init__(
        self,
        travel_m: float,
        contact_grace_s: float,
        min_frozen_samples: int = 4,
        nominal_period_s: float = 0.001,
        height_noise_m: float = 0.0006,
        floor_reach_m: float = 0.01,
    ) -> None:
        if not (travel_m > 0 and contact_grace_s >= 0 and min_frozen_samples >= 1 and nominal_period_s > 0
                and floor_reach_m >= 0):
            raise ValueError(
                "AdcStuckCheck needs travel_m > 0, contact_grace_s >= 0, min_frozen_samples >= 1, "
                f"nominal_period_s > 0 and floor_reach_m >= 0; got {travel_m}, {contact_grace_s}, "
                f"{min_frozen_samples}, {nominal_period_s}, {floor_reach_m}")
        self.travel_m = float(travel_m)
        self.contact_grace_s = float(contact_grace_s)
        self.min_frozen_samples = int(min_frozen_samples)
        self.nominal_period_s = float(nominal_period_s)
        self.height_noise_m = float(height_noise_m)
        self.floor_reach_m = float(floor_reach_m)
        self._history: deque[tuple[float, float]] = deque(maxlen=self.HISTORY)
        self.reset()

    def reset(self) -> None:
        self._history.clear()
        self._value: float | None = None
        self._height = 0.0
        self._contact: bool | None = None
        self._since = -math.inf
        self._repeat_times: list[float] = []
        self._pending: deque[_Sample] = deque()
        self._flight_model: tuple[float, float, float, float] | None = None  # see _fit_flight_model
        self._closed = 0.0  # evidence of the finished segments of this stretch [m]
        self._segment: _Sample | None = None  # first settled sample of the open segment
        self._segment_max = 0.0
        self._segment_floor = False  # the floor may have stopped the base in the open segment
        self._last: _Sample | None = None  # last settled sample

    @property
    def frozen_samples(self) -> int:
        """Repeats of the current value (0 while it changes)."""
        return len(self._repeat_times)

    @property
    def evidence_m(self) -> float:
        """How far the model moved the base during the current frozen stretch (settled samples) [m]."""
        return self._closed + self._segment_max

    @property
    def frozen_for_s(self) -> float:
        return self._repeat_times[-1] - self._since if self._repeat_times else 0.0

    def update(self, t: float, value: float, height_m: float, contact: bool, kinematic_height_m: float,
               lowest_point_depth_m: float = 0.0) -> str | None:
        """One ADC sample at ``t``: the raw ``value`` (frozen = bit-equal to the last one), its height,
        the contact flag, the foot-fixed kinematic base height and how far below the base the robot's
        lowest point is (its deepest collision sphere). Returns why the ADC is stuck, or None."""
        changed = self._contact is not None and contact != self._contact
        self._contact = contact
        if value != self._value:
            self._start_stretch(t, value, height_m)
            self._pending.append(_Sample(0.0, t, contact, kinematic_height_m, valid=not changed,
                                         floor_may_stop=self._floor_may_stop(contact, lowest_point_depth_m)))
            return None
        previous = self._pending[-1] if self._pending else self._last
        tau = (previous.tau + min(max(t - previous.t, 0.0), self.nominal_period_s)) if previous is not None else 0.0
        self._repeat_times.append(t)
        if changed:
            # The foot may have touched or left up to the grace before the flag said so.
            for sample in self._pending:
                if sample.t > t - self.contact_grace_s + 1e-9:
                    sample.valid = False
        self._pending.append(_Sample(tau, t, contact, kinematic_height_m, valid=not changed,
                                     floor_may_stop=self._floor_may_stop(contact, lowest_point_depth_m)))
        while self._pending and self._pending[0].t <= t - self.contact_grace_s + 1e-9:
            self._settle(self._pending.popleft())
        if self.frozen_samples >= self.min_frozen_samples and self.evidence_m > self.travel_m:
            return (f"{self.frozen_samples + 1} samples over {self.frozen_for_s * 1e3:.0f} ms "
                    f"while the motion model moved the base {self.evidence_m * 1e3:.1f} mm")
        return None

    # ------------------------------------------------------------------ internals
    def _floor_may_stop(self, contact: bool, lowest_point_depth_m: float) -> bool:
        return not contact and self._height - lowest_point_depth_m <= self.floor_reach_m

    def _start_stretch(self, t: float, value: float, height_m: float) -> None:
        # The repeats of the ended stretch were honest samples of the base: keep them for the fits.
        self._history.extend((r, self._height) for r in self._repeat_times)
        self._history.append((t, height_m))
        self._value, self._height, self._since = value, height_m, t
        self._repeat_times = []
        self._pending.clear()
        self._flight_model = None
        self._closed = 0.0
        self._segment = self._last = None
        self._segment_max = 0.0

    def _settle(self, sample: _Sample) -> None:
        """Fold a sample older than the grace into the evidence."""
        last, self._last = self._last, sample
        if not sample.valid:
            self._close_segment()
            return
        if self._segment is None or last is None or not last.valid or last.contact != sample.contact:
            self._close_segment()
            self._segment = sample
            self._segment_floor = sample.floor_may_stop
            return
        if sample.contact:
            moved = abs(sample.kinematic_height - self._segment.kinematic_height)
        else:
            self._segment_floor |= sample.floor_may_stop
            moved = self._flight_travel(self._segment.tau, sample.tau, self._segment_floor)
        self._segment_max = max(self._segment_max, moved)

    def _close_segment(self) -> None:
        self._closed += self._segment_max
        self._segment = None
        self._segment_max = 0.0

    def _flight_travel(self, tau0: float, tau1: float, floor_may_stop: bool) -> float:
        """Least base travel without foot contact between ``tau0`` and ``tau1`` of the stretch [m];
        with ``floor_may_stop``, a fall may have ended at any moment (only a rise counts)."""
        if self._flight_model is None:
            self._flight_model = self._fit_flight_model()
        rate, rate_sigma, accel_low, accel_high = self._flight_model
        elapsed = tau1 - tau0
        quadratic = 0.5 * (tau1 * tau1 - tau0 * tau0)
        # The rate is uncertain by the ADC noise: count what even a rate RATE_SIGMAS lower shows.
        low = (rate - self.RATE_SIGMAS * rate_sigma) * elapsed + accel_low * quadratic
        high = (rate + self.RATE_SIGMAS * rate_sigma) * elapsed + accel_high * quadratic
        if floor_may_stop:
            return max(low, 0.0)
        return 0.0 if low <= 0.0 <= high else min(abs(low), abs(high))

    def _fit_flight_model(self) -> tuple[float, float, float, float]:
        """(rate at the stretch's start, its standard deviation, least and greatest acceleration)
        from the heights up to it."""
        if len(self._history) < 2:
            return 0.0, 0.0, -GRAVITY, 0.0
        t0 = self._history[-1][0]
        points = [(t - t0, h) for t, h in self._history]
        if len(points) >= self.HISTORY // 2 and points[0][0] < -0.01 and self._falls_freely(points):
            # Free fall: the rate of h + g/2 tau^2, a line fitted over the whole history.
            rate, sigma = _slope([(tau, h + 0.5 * GRAVITY * tau * tau) for tau, h in points], self.height_noise_m)
            return rate, sigma, -GRAVITY, -GRAVITY
        rate, sigma = _slope(points[-self.SLOPE_SAMPLES:], self.height_noise_m)
        return rate, sigma, -GRAVITY, 0.0

    def _falls_freely(self, points: list[tuple[float, float]]) -> bool:
        """Do the heights curve down like a free fall, beyond what their noise could fake?

        The quadratic fit of a resting base's quantised noise over 30 ms comes out below -g/2 in 8 %
        of the windows (its standard deviation there is 3.5 m/s^2); taken for a free fall, the model
        then moved the resting base 3 mm in 17 ms of one frozen value. So the fitted acceleration
        must also be FREE_FALL_SIGMAS of its own standard deviation below zero (0.6 m/s^2 over 60 ms).
        """
        accel, sigma = self._fitted_accel(points, self.height_noise_m)
        return accel < -0.5 * GRAVITY and accel < -self.FREE_FALL_SIGMAS * sigma

    @staticmethod
    def _fitted_accel(points: list[tuple[float, float]], noise: float = 0.0) -> tuple[float, float]:
        """2 c2 of the least-squares quadratic c0 + c1 tau + c2 tau^2 (tau in ms for conditioning) and
        its standard deviation for height noise ``noise``."""
        s = [0.0] * 5
        r = [0.0] * 3
        for tau, h in points:
            x = tau * 1e3
            p = 1.0
            for k in range(5):
                s[k] += p
                if k < 3:
                    r[k] += h * p
                p *= x
        a = ((s[0], s[1], s[2]), (s[1], s[2], s[3]), (s[2], s[3], s[4]))
        det = _det3(a)
        if det <= 0:
            return 0.0, math.inf
        c2 = _det3(((a[0][0], a[0][1], r[0]), (a[1][0], a[1][1], r[1]), (a[2][0], a[2][1], r[2]))) / det
        # Var(c2) = noise^2 [(A^T A)^-1]_22, the cofactor of the last diagonal entry over det.
        c2_sigma = noise * math.sqrt(max(s[0] * s[2] - s[1] * s[1], 0.0) / det)
        return 2.0 * c2 * 1e6, 2.0 * c2_sigma * 1e6  # per ms^2 -> per s^2


def _slope(points: list[tuple[float, float]], noise: float) -> tuple[float, float]:
    """Least-squares slope of (x, y) points and its standard deviation for y noise ``noise``
    ((0, 0) with fewer than two distinct x)."""
    n = len(points)
    sx = sum(x for x, _ in points)
    sy = sum(y for _, y in points)
    sxx = sum(x * x for x, _ in points)
    sxy = sum(x * y for x, y in points)
    denominator = n * sxx - sx * sx
    if denominator <= 0:
        return 0.0, 0.0
    return (n * sxy - sx * sy) / denominator, noise * math.sqrt(n / denominator)


def _det3(m: tuple[tuple[float, float, float], ...]) -> float:
    return (m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]))
