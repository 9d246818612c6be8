"""The driver state machine fed with hand-made frames and an explicit clock (no bus, no physics)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopper_common.robot import REAL
from hopper_common.state import CONTACT, PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, H
from hopper_driver import protocol as p
from hopper_driver.conversions import Calibration
from hopper_driver.driver_core import DriverConfig, DriverCore, HeightFilter, Mode

READY = p.Status(True, True, True, True, True, 0)


def board_cycle(core: DriverCore, now: float, revs=(0.2, 0.5), krpm=(0.0, 0.0), volts=None, fz=0, counter=0, status=READY):
    """One cycle of every stream, as the board and the sensor send it (a noisy ADC by default)."""
    if volts is None:
        volts = 0.8 + 0.0008 * (counter % 2)
    frames = [
        p.encode_status(status),
        p.encode_position(*revs),
        p.encode_velocity(*krpm),
        p.encode_adc(volts, 1.65),
        *p.encode_optoforce_sample(p.OptoForceSample(counter=counter, status=0, fx=0, fy=0, fz=fz)),
    ]
    out = []
    for frame in frames:
        out += core.on_frame(frame, now)
    return out


def references(frames) -> list[tuple[float, float]]:
    return [
        (r.motor1, r.motor2)
        for r in (p.decode_board_frame(f) for f in frames if f.arbitration_id == p.FrameId.CURRENT_REFERENCES)
    ]


def active_core(config: DriverConfig | None = None, calibration: Calibration | None = None) -> tuple[DriverCore, float]:
    core = DriverCore(config, calibration if calibration is not None else Calibration().with_offsets((0.0, 0.0)))
    core.start(0.0)
    now = 0.0
    for i in range(3):
        now = 0.001 * (i + 1)
        board_cycle(core, now, counter=i)
    core.tick(now)
    assert core.mode == Mode.ACTIVE, core.reason
    return core, now


def test_startup_frames_follow_the_reference_sequence() -> None:
    frames = DriverCore().start(0.0)
    commands = [p.decode_board_frame(f) for f in frames if f.arbitration_id == p.FrameId.COMMAND]
    assert [(c.code, c.value) for c in commands] == [(1, 1), (20, 1), (2, 1), (3, 1), (30, 100)]
    config_frames = [f for f in frames if f.arbitration_id == p.FrameId.OPTOFORCE_CONFIG]
    assembler = p.OptoForceConfigAssembler()
    assembler.feed(config_frames[0])
    assert assembler.feed(config_frames[1]) == p.OptoForceConfig(sample_rate_code=3, filter_code=2, zero=255)


def test_startup_waits_for_ready_motors_and_every_stream() -> None:
    core = DriverCore()
    core.start(0.0)
    board_cycle(core, 0.001, status=p.Status(True, True, False, True, False, 0))
    assert core.mode == Mode.STARTING
    board_cycle(core, 0.002, counter=1)
    assert core.mode == Mode.ACTIVE


def test_startup_timeout_names_what_is_missing() -> None:
    core = DriverCore()
    core.start(0.0)
    core.tick(0.3)
    assert core.mode == Mode.STARTING
    frames = core.tick(0.6)
    assert core.mode == Mode.SAFE
    assert core.reason.startswith("start-up failed after 600 ms: no status frame")
    assert "no position frames received" in core.reason and "no OptoForce packets received" in core.reason
    assert references(frames) == [(0.0, 0.0)]


def test_state_is_assembled_from_the_freshest_frames() -> None:
    calibration = Calibration(joint_offsets=(0.1, -0.2), offsets_calibrated=True)
    core, now = active_core(DriverConfig(hip_limits=(-3.0, 3.0), knee_limits=(-3.0, 3.0)), calibration)
    # 16037 counts = 40 N; 0.75 rev -> pi/2 - 0.1; 1.5 rev -> pi + 0.2; 1 krpm = 34.9066 rad/s
    board_cycle(core, now + 0.001, revs=(0.75, 1.3), krpm=(1.0, -0.5), volts=0.5, fz=16037, counter=7)
    board_cycle(core, now + 0.002, revs=(0.75, 1.5), krpm=(1.0, -0.5), volts=0.5, fz=16037, counter=8)
    reading = core.reading(now + 0.002)
    assert reading is not None
    x = reading.x
    assert x[PHI_H] == pytest.approx(math.pi / 2 - 0.1, abs=1e-6)
    assert x[PHI_K] == pytest.approx(math.pi + 0.2, abs=1e-6)
    assert x[PHI_H_DOT] == pytest.approx(34.906585, rel=1e-6)
    assert x[PHI_K_DOT] == pytest.approx(-17.453293, rel=1e-6)
    assert reading.foot_force == pytest.approx(40.0)
    assert x[CONTACT] == 1.0


def test_height_comes_from_the_adc_line() -> None:
    core, now = active_core()
    # 1.0531 - 1.0276 * 0.8 = 0.23102 m
    assert core.reading(now).x[H] == pytest.approx(0.23102, abs=1e-3)
    for k in range(1, 6):
        board_cycle(core, now + 0.001 * k, volts=0.5, counter=10 + k)
    # 1.0531 - 1.0276 * 0.5 = 0.5393 m: a jump no hop makes restarts the height filter
    assert core.reading(now + 0.005).x[H] == pytest.approx(0.5393, abs=1e-3)


def test_contact_flag_uses_the_force_threshold() -> None:
    core, now = active_core(DriverConfig(contact_force_threshold=0.6))
    board_cycle(core, now + 0.001, fz=200, counter=10)  # 0.499 N
    assert core.reading(now + 0.001).x[CONTACT] == 0.0
    board_cycle(core, now + 0.002, fz=250, counter=11)  # 0.624 N
    assert core.reading(now + 0.002).x[CONTACT] == 1.0


def test_commands_are_clamped_to_the_torque_limit() -> None:
    core, now = active_core()
    assert references(core.command(5.0, -0.3, now)) == [(pytest.approx(9.0), pytest.approx(-4.0))]
    core, now = active_core(DriverConfig(torque_limit=0.3))
    assert references(core.command(1.0, -1.0, now)) == [(pytest.approx(4.0), pytest.approx(-4.0))]
    with pytest.raises(ValueError, match="torque_limit 1.0 N m exceeds"):
        DriverConfig(torque_limit=1.0)


def test_watchdog_zeroes_the_current_without_latching() -> None:
    core, now = active_core()
    core.command(0.3, 0.3, now)
    for k in range(1, 32):
        board_cycle(core, now + 0.001 * k, counter=20 + k)
        if k == 10:  # the command is on the bus already: no repeat while it is fresh
            assert references(core.tick(now + 0.01)) == []
    assert references(core.tick(now + 0.031)) == [(0.0, 0.0)]
    assert core.mode == Mode.ACTIVE
    assert "watchdog" in core.diagnostics(now + 0.031).message
    assert references(core.command(0.3, 0.0, now + 0.031)) == [(pytest.approx(4.0), 0.0)]


def test_non_finite_command_is_a_fault() -> None:
    core, now = active_core()
    assert references(core.command(float("nan"), 0.0, now)) == [(0.0, 0.0)]
    assert core.mode == Mode.SAFE and "non-finite torque command" in core.reason


def test_limits_latch_safe_mode_when_torque_pushes_further_out() -> None:
    core, now = active_core(DriverConfig(hip_limits=(0.0, 0.5)), Calibration(offsets_calibrated=True))
    core.command(0.2, 0.2, now)
    # hip 0.25 rev = 0.5236 rad beyond 0.5, with +0.2 N m pushing it further out
    frames = board_cycle(core, now + 0.001, revs=(0.25, 0.5), counter=30)
    assert core.mode == Mode.SAFE
    assert core.reason == "hip angle 0.524 rad outside limits [0.000, 0.500] with +0.200 N m pushing it further out"
    assert references(frames) == [(0.0, 0.0)]
    assert references(core.command(0.2, 0.2, now + 0.002)) == []  # commands ignored
    # Re-arming applies zero torque, so a joint resting beyond its limit does not lock the robot out.
    ok, message, frames = core.rearm(now + 0.002)
    assert ok and core.mode == Mode.ACTIVE and references(frames) == [(0.0, 0.0)]
    # A command back inside is applied; one further out latches safe mode again.
    assert references(core.command(-0.2, 0.0, now + 0.003)) == [(pytest.approx(-4.0 * 0.2 / 0.3), 0.0)]
    board_cycle(core, now + 0.004, revs=(0.25, 0.5), counter=31)
    assert core.mode == Mode.ACTIVE
    core.command(0.1, 0.0, now + 0.005)
    board_cycle(core, now + 0.006, revs=(0.25, 0.5), counter=32)
    assert core.mode == Mode.SAFE and "pushing it further out" in core.reason


def test_clamp_keeps_outward_torque_off_a_joint_past_its_limit_and_latches_only_past_the_hard_margin() -> None:
    """joint_limit_action: clamp. Past the limit the driver zeroes the joint's outward torque itself at the
    position frame (1 kHz), keeps the other joint's, restores the command once the joint is back, and
    latches only hard_limit_margin further out."""
    config = DriverConfig(hip_limits=(0.0, 0.5), joint_limit_action="clamp", hard_limit_margin=0.1)
    core, now = active_core(config, Calibration(offsets_calibrated=True))
    assert references(core.command(0.2, 0.1, now)) == [(pytest.approx(4.0 * 0.2 / 0.3), pytest.approx(4.0 * 0.1 / 0.3))]
    # hip at 0.524 rad, past 0.5 with +0.2 N m pushing out: the hip's torque goes, the knee's stays
    frames = board_cycle(core, now + 0.001, revs=(0.25, 0.5), counter=30)
    assert core.mode == Mode.ACTIVE
    assert references(frames) == [(0.0, pytest.approx(4.0 * 0.1 / 0.3))]
    assert references(core.command(0.2, 0.1, now + 0.002)) == [(0.0, pytest.approx(4.0 * 0.1 / 0.3))]  # new commands too
    assert references(core.command(-0.2, 0.1, now + 0.003))[0][0] == pytest.approx(-4.0 * 0.2 / 0.3)  # inward passes
    core.command(0.2, 0.1, now + 0.004)
    frames = board_cycle(core, now + 0.005, revs=(0.2, 0.5), counter=31)  # back inside (0.419 rad): restored
    assert core.mode == Mode.ACTIVE and references(frames) == [(pytest.approx(4.0 * 0.2 / 0.3), pytest.approx(4.0 * 0.1 / 0.3))]
    board_cycle(core, now + 0.006, revs=(0.3, 0.5), counter=32)  # 0.628 rad: past 0.5 + 0.1 with torque out
    assert core.mode == Mode.SAFE and "outside limits [-0.100, 0.600]" in core.reason
    with pytest.raises(ValueError, match="joint_limit_action"):
        DriverConfig(joint_limit_action="ignore")


def test_a_joint_at_rest_beyond_its_limit_under_zero_torque_is_no_fault() -> None:
    """The leg folding beyond a limit after its controller stopped (zero torque) must not latch."""
    core, now = active_core(DriverConfig(hip_limits=(0.0, 0.5)), Calibration(offsets_calibrated=True))
    board_cycle(core, now + 0.001, revs=(0.25, 0.5), counter=60)  # no command: zero torque, hip at 0.524 rad
    assert core.mode == Mode.ACTIVE
    assert references(core.command(-0.1, 0.0, now + 0.002)) == [(pytest.approx(-4.0 * 0.1 / 0.3), 0.0)]  # back inside


def test_safe_damping_after_a_limit_only() -> None:
    config = DriverConfig(hip_limits=(0.0, 0.5), safe_damping=0.01)
    core, now = active_core(config, Calibration(offsets_calibrated=True))
    core.command(0.1, 0.0, now)  # pushing the hip further out beyond its limit: safe mode
    board_cycle(core, now + 0.001, revs=(0.25, 0.5), krpm=(0.5, 0.0), counter=40)
    # -0.01 * 17.45 rad/s = -0.1745 N m = -2.327 A
    assert references(core.tick(now + 0.002)) == [(pytest.approx(-2.3271, abs=1e-3), 0.0)]


def test_status_error_code_is_reported_by_name() -> None:
    core, now = active_core()
    frames = board_cycle(core, now + 0.001, status=p.Status(True, True, True, True, True, 1), counter=50)
    assert core.mode == Mode.SAFE and core.reason == "board reports error 1: encoder error"
    assert references(frames) == [(0.0, 0.0)]


def test_stale_stream_and_error_frames_are_faults() -> None:
    core, now = active_core()
    frames = core.tick(now + 0.006)
    assert core.mode == Mode.SAFE and core.reason.startswith("board stopped streaming")
    assert references(frames) == [(0.0, 0.0)]

    core, now = active_core()
    import can

    error = can.Message(is_error_frame=True, arbitration_id=0, is_extended_id=False)
    for k in range(3):
        core.on_frame(error, now + k * 0.001)
    assert core.mode == Mode.SAFE and core.reason == "CAN bus: 3 error frames within 100 ms"


def test_estop_latches_and_rearm_releases() -> None:
    core, now = active_core()
    core.command(0.3, 0.3, now)
    assert references(core.estop("operator")) == [(0.0, 0.0)]
    assert core.mode == Mode.ESTOP and core.reason == "e-stop: operator"
    assert references(core.tick(now + 0.001)) == [(0.0, 0.0)]
    board_cycle(core, now + 0.002, counter=60)
    ok, _, _ = core.rearm(now + 0.002)
    assert ok and core.mode == Mode.ACTIVE
    # the command given before the e-stop is not applied again
    assert references(core.tick(now + 0.002)) == [(0.0, 0.0)]


def test_shutdown_disables_the_system() -> None:
    core, _ = active_core()
    frames = core.shutdown()
    assert references(frames) == [(0.0, 0.0)]
    last = p.decode_board_frame(frames[-1])
    assert (last.code, last.value) == (p.CommandCode.ENABLE_SYSTEM, 0)
    assert core.mode == Mode.SHUTDOWN


def test_config_from_mapping_names_bad_keys_and_values() -> None:
    config = DriverConfig.from_mapping({"torque_limit": 0.5, "hip_limits": [-1, 2], "watchdog_periods": 4})
    assert config.torque_limit == 0.5 and config.hip_limits == (-1.0, 2.0) and config.watchdog_periods == 4
    with pytest.raises(ValueError, match=r"driver.yaml: unknown driver parameter\(s\) \['torque'\]"):
        DriverConfig.from_mapping({"torque": 1.0}, source="driver.yaml")
    with pytest.raises(ValueError, match="watchdog_periods = 2.5 is invalid"):
        DriverConfig.from_mapping({"watchdog_periods": 2.5})
    with pytest.raises(ValueError, match="no sample rate 200"):
        DriverConfig.from_mapping({"optoforce_rate_hz": 200})
    assert np.isclose(DriverConfig().motor.max_torque, 0.675)


def feed_height_filter(filter_: HeightFilter, times, heights, flags, kinematic_rates) -> list[float]:
    """h_dot estimates after each ADC sample. Hip at 90 deg, knee at 90 deg: the stance kinematics
    read h_dot = -l1 * hip rate, so the hip rate carries the kinematic reading."""
    estimates = []
    for t, h, flag, rate in zip(times, heights, flags, kinematic_rates):
        filter_.update(t, h, flag, np.array([math.pi / 2, math.pi / 2]), np.array([-rate / filter_.l1, 0.0]))
        estimates.append(filter_.estimate(t, flag)[1])
    return estimates


def test_height_filter_drops_the_stance_kinematics_the_lagging_flag_let_in_at_a_lift_off() -> None:
    """The base rises at 0.4 m/s in stance, the foot leaves at 0.2 s and folds (the kinematics read
    the base falling at 1.5 m/s) while the flag says stance 3 ms longer."""
    filter_ = HeightFilter(DriverConfig(), REAL)
    g = HeightFilter.GRAVITY
    t = np.arange(1, 261) * 1e-3
    flight = np.maximum(t - 0.2, 0.0)
    true_rate = np.where(t <= 0.2, 0.4, 0.4 - g * flight)
    heights = 0.3 + 0.4 * np.minimum(t, 0.2) + 0.4 * flight - 0.5 * g * flight**2
    flags = t <= 0.203 + 1e-9
    kinematic = np.where(t <= 0.2, 0.4, -1.5)
    estimates = np.array(feed_height_filter(filter_, t, heights, flags, kinematic))
    assert abs(estimates[189] - 0.4) < 0.02  # 0.19 s: stance
    after = t > 0.2035
    assert np.max(np.abs(estimates - true_rate)[after]) < 0.1, np.max(np.abs(estimates - true_rate)[after])


def test_height_filter_ignores_joint_rates_still_carrying_the_flight_after_a_touch_down() -> None:
    """The base falls freely, the foot lands at 0.1 s at -0.6 m/s and brakes the base at 30 m/s^2;
    the flag rises 2 ms later and the board's joint rates (4 ms differences) read the flight swing,
    0 m/s, for 4 ms after the touch-down."""
    filter_ = HeightFilter(DriverConfig(), REAL)
    g = HeightFilter.GRAVITY
    t = np.arange(1, 131) * 1e-3
    v0 = -0.6 + g * 0.1
    stance = np.maximum(t - 0.1, 0.0)
    flight = np.minimum(t, 0.1)
    true_rate = np.where(t <= 0.1, v0 - g * t, -0.6 + 30.0 * stance)
    heights = 0.5 + v0 * flight - 0.5 * g * flight**2 - 0.6 * stance + 15.0 * stance**2
    flags = t >= 0.102 - 1e-9
    kinematic = np.where(t <= 0.104 + 1e-9, 0.0, true_rate)
    estimates = np.array(feed_height_filter(filter_, t, heights, flags, kinematic))
    landing = (t > 0.1) & (t <= 0.12)
    assert np.max(np.abs(estimates - true_rate)[landing]) < 0.15, np.max(np.abs(estimates - true_rate)[landing])


def test_posture_hold_is_a_bounded_pd_that_makes_commands_wait() -> None:
    config = DriverConfig(hold_kp=1.0, hold_kd=0.0, hold_torque_limit=0.3)
    core, now = active_core(config)
    core.command(0.5, -0.5, now)
    # hip at 0.2 rev = 0.419 rad, knee at 0.5 rev = 1.047 rad (gear 3 -> / 3 * 2 pi)
    ok, message, frames = core.hold_posture((0.5, 1.0), now)
    assert ok and message == "holding hip 0.500 rad, knee 1.000 rad"
    hip_tau, knee_tau = 1.0 * (0.5 - 0.2 * 2 * math.pi / 3), 1.0 * (1.0 - 0.5 * 2 * math.pi / 3)
    assert references(frames) == [(pytest.approx(hip_tau / 0.075), pytest.approx(knee_tau / 0.075))]
    assert references(core.command(0.5, -0.5, now + 0.001)) == []  # commands wait
    assert core.diagnostics(now).message == "active, holding the start posture (commands wait)"
    # far from the target the torque stays within hold_torque_limit, every period (no watchdog)
    assert core.hold_posture((2.0, -0.3), now + 0.001)[0]  # a new target replaces the old
    for k in range(1, 41):  # 40 ms without a command: longer than the watchdog's 30
        board_cycle(core, now + 0.001 * k, counter=70 + k)
    assert references(core.tick(now + 0.04)) == [(pytest.approx(4.0), pytest.approx(-4.0))]
    ok, message, frames = core.release_posture(now + 0.04)
    assert ok and message == "released: zero torque until a command" and references(frames) == [(0.0, 0.0)]
    assert references(core.command(0.3, 0.0, now + 0.04)) == [(pytest.approx(4.0), 0.0)]


def test_posture_hold_is_refused_where_it_would_be_unsafe() -> None:
    core, now = active_core(DriverConfig(hip_limits=(0.0, 1.0)))
    assert core.hold_posture((1.5, 1.0), now)[:2] == (False, "hold posture: hip angle 1.500 rad outside limits [0.000, 1.000]")
    assert not core.hold_posture((float("nan"), 1.0), now)[0]
    uncalibrated, now = active_core(calibration=Calibration())
    ok, message, frames = uncalibrated.hold_posture((0.5, 1.0), now)
    assert not ok and "without calibrated encoder offsets" in message and frames == []
    with pytest.raises(ValueError, match="hold_torque_limit 0.5 N m exceeds torque_limit 0.3"):
        DriverConfig(torque_limit=0.3, hold_torque_limit=0.5)


def test_estop_ends_a_hold_and_rearm_does_not_resume_it() -> None:
    core, now = active_core()
    assert core.hold_posture((0.5, 1.0), now)[0]
    assert references(core.estop("operator")) == [(0.0, 0.0)]
    assert references(core.tick(now + 0.001)) == [(0.0, 0.0)] and not core.holding
    assert core.hold_posture((0.5, 1.0), now + 0.001)[:2] == (False, "cannot hold a posture while estop: e-stop: operator")
    board_cycle(core, now + 0.002, counter=80)
    assert core.rearm(now + 0.002)[0]
    assert references(core.tick(now + 0.002)) == [(0.0, 0.0)]  # neither the hold nor the old command
    assert core.diagnostics(now + 0.002).values["holding_posture"] == "no"
