"""The stuck-ADC evidence on sample sequences worked out by hand (1 kHz, 3 mm, 5 ms grace)."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_driver.adc_stuck import GRAVITY, AdcStuckCheck

PERIOD = 0.001


def check() -> AdcStuckCheck:
    return AdcStuckCheck(travel_m=0.003, contact_grace_s=0.005, height_noise_m=0.0006)


def feed(c: AdcStuckCheck, samples) -> list[tuple[float, str]]:
    """samples: (t, height, contact, kinematic height); the raw value is the height itself."""
    return [(t, reason) for t, h, contact, k in samples if (reason := c.update(t, h, h, contact, k)) is not None]


def ballistic(t: float, v0: float = 0.0) -> float:
    return 0.3 + v0 * t - 0.5 * GRAVITY * t * t


def test_stuck_during_a_free_fall_is_found_from_the_ballistic_model() -> None:
    c = check()
    falling = [(k * PERIOD, ballistic(k * PERIOD, -0.2), False, 0.15) for k in range(40)]
    assert feed(c, falling) == []
    frozen = falling[-1][1]
    stuck = feed(c, [((40 + k) * PERIOD, frozen, False, 0.15) for k in range(30)])
    # From 40 ms the base falls at 0.2 + 0.39 = 0.59 m/s: 3 mm after ~4.6 ms, counted 5 ms later.
    t_first, reason = stuck[0]
    assert 0.040 + 0.0095 <= t_first <= 0.040 + 0.012
    assert "samples over" in reason and "while the motion model moved the base 3." in reason


def test_a_frozen_value_at_the_apex_or_on_a_resting_base_is_no_evidence() -> None:
    c = check()
    # Rising to the apex at 60 ms: an honest 12-bit ADC holds one code for ~20 ms around it.
    rising = [(k * PERIOD, ballistic(k * PERIOD, 0.6), False, 0.15) for k in range(52)]
    feed(c, rising)
    assert feed(c, [((52 + k) * PERIOD, rising[-1][1], False, 0.15) for k in range(18)]) == []
    assert c.evidence_m < 0.001
    c = check()
    resting = [(k * PERIOD, 0.05, False, 0.03) for k in range(200)]  # fallen on its hip: no foot force
    assert feed(c, resting) == [] and c.evidence_m == 0.0


def test_stance_evidence_is_the_kinematic_height_and_a_lift_off_voids_the_last_grace() -> None:
    # Foot on the floor, ADC frozen, the leg compresses 1.2 mm per ms: stuck once 3 mm are settled.
    c = check()
    compress = [(k * PERIOD, 0.2, True, 0.15 - 0.0012 * k) for k in range(20)]
    t_first, _ = feed(c, compress)[0]
    assert t_first == pytest.approx(0.003 + 0.005)  # 3.6 mm at 3 ms, counted once 5 ms old
    # The same kinematic change, but the flag falls 4 ms later: the foot was leaving, not the base
    # moving (the flag lags the foot), so nothing counts.
    c = check()
    leaving = [(k * PERIOD, 0.2, True, 0.15) for k in range(10)]
    leaving += [((10 + k) * PERIOD, 0.2, True, 0.15 - 0.0015 * k) for k in range(4)]  # 4.5 mm
    leaving += [((14 + k) * PERIOD, 0.2, False, 0.1455 - 0.0015 * k) for k in range(3)]
    assert feed(c, leaving) == []
    assert c.evidence_m == 0.0


LSB_M = 1.0276 * 3.3 / 4096  # one code of the 12-bit, 3.3 V rail ADC in metres
NOISE_M = 1.0276 * 0.0004  # the emulated ADC's noise


def resting_adc(rng: np.random.Generator, height: float, samples: int) -> np.ndarray:
    """An honest ADC on a base at rest: noise, then the converter's codes."""
    return np.round((height + rng.normal(0.0, NOISE_M, samples)) / LSB_M) * LSB_M


def test_a_resting_base_whose_noise_curves_down_is_no_free_fall() -> None:
    """Rest after an e-stop or a killed controller: no foot force, the base still, the ADC's noise
    flickering between codes until one code holds for 25 samples (as an honest ADC does now and
    then). The former free-fall test (quadratic fit below -g/2) took the noise of 7 % of these
    windows for a fall and reported "moved the base 3.0 mm" after 22 samples of one value."""
    rng = np.random.default_rng(42)
    trips, windows = 0, 2000
    for _ in range(windows):
        c = check()
        history = resting_adc(rng, 0.02 + rng.uniform(0.0, LSB_M), 80)
        samples = [(k * PERIOD, float(h), False, 0.02) for k, h in enumerate(history)]
        samples += [((80 + k) * PERIOD, float(history[-1]), False, 0.02) for k in range(25)]
        trips += bool(feed(c, samples))
    assert trips == 0, f"{trips} of {windows} resting windows reported a stuck ADC"


def test_a_slow_drift_with_an_honest_adc_is_no_evidence_and_a_stuck_one_is() -> None:
    """The base sinking 5 mm/s on its foot (a leg yielding under zero torque): the honest ADC follows
    it code by code; once the ADC freezes, the stance kinematics carry the 3 mm alone."""
    rng = np.random.default_rng(7)
    c = check()
    t = np.arange(4000) * PERIOD
    heights = 0.15 - 0.005 * t
    honest = np.round((heights + rng.normal(0.0, NOISE_M, t.size)) / LSB_M) * LSB_M
    assert feed(c, [(tk, float(v), True, float(h)) for tk, v, h in zip(t, honest, heights)]) == []
    frozen = float(honest[-1])
    t_stuck = np.arange(4000, 5000) * PERIOD
    found = feed(c, [(tk, frozen, True, float(0.15 - 0.005 * tk)) for tk in t_stuck])
    assert found, "a stuck ADC on a sinking base was not found"
    assert found[0][0] - 4.0 == pytest.approx(0.6 + 0.005, abs=0.05)  # 3 mm at 5 mm/s, settled after the grace


def test_a_fall_the_floor_stopped_is_no_evidence_but_the_same_fall_in_the_air_is() -> None:
    """The leg folds under a falling base (no foot force, 1.2 m/s down, the driving torque adding to
    gravity) and the base lands on its hip sphere: the ADC then holds one code, as an honest one
    does. Seen on the emulated robot, where the fall's extrapolation tripped the check at h = 0.020 m
    (1.00547 V). Near the floor a stop is possible; 0.2 m above it, the same frozen code is a stuck ADC."""
    def fall_then_freeze(bottom: float, depth: float) -> list[tuple[float, str]]:
        c = check()
        heights = [bottom + 0.040 - (0.93 * t + 3.5 * t * t) for t in (k * PERIOD for k in range(34))]
        found = [(t, r) for k, h in enumerate(heights)
                 if (r := c.update(t := k * PERIOD, h, h, False, 0.013, lowest_point_depth_m=depth)) is not None]
        frozen = heights[-1]
        found += [(t, r) for k in range(30)
                  if (r := c.update(t := (34 + k) * PERIOD, frozen, frozen, False, 0.013, lowest_point_depth_m=depth))
                  is not None]
        return found

    # Lying on the hip sphere (radius 0.02 m): the robot's lowest point is at the floor.
    assert fall_then_freeze(bottom=0.0205, depth=0.02) == []
    # The knee 0.11 m below a base at 0.105 m: also on the floor.
    assert fall_then_freeze(bottom=0.105 + 0.0057, depth=0.11) == []
    # The same fall frozen with every part of the robot 0.1 m above the floor: stuck.
    assert fall_then_freeze(bottom=0.2, depth=0.1)


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="floor_reach_m >= 0"):
        AdcStuckCheck(travel_m=0.003, contact_grace_s=0.005, floor_reach_m=-0.01)
