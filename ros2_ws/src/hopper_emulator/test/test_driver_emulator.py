"""The driver against the emulated robot on an in-process virtual CAN bus, in lockstep time."""

from __future__ import annotations

import math
from typing import Callable

import can
import numpy as np
import pytest

from hopper_common.policies import PdHopPolicy
from hopper_common.robot import REAL
from hopper_common.state import CONTACT, H_DOT, PHI_H, PHI_K, H, initial_state
from hopper_driver import protocol as p
from hopper_driver.driver_core import Mode
from hopper_emulator.lockstep import LockstepRig

IN_AIR = [0.4, 0.0, 1.0, 0.0, 1.55, 0.0, 0.0]


def hold(reading) -> list[float]:
    """P control to the paper's x0^2 pose (the light leg is damped by its joints)."""
    x = reading.x
    return [2.0 * (1.0 - x[PHI_H]), 2.0 * (1.55 - x[PHI_K])]


def swing(reading) -> list[float]:
    return [0.3, -0.3]


def host_frames(sniffer: can.BusABC) -> list[can.Message]:
    frames = []
    while (msg := sniffer.recv(timeout=0.0)) is not None:
        if msg.arbitration_id in (p.FrameId.COMMAND, p.FrameId.CURRENT_REFERENCES, p.FrameId.OPTOFORCE_CONFIG):
            frames.append(msg)
    return frames


def zero_torque_delay(rig: LockstepRig, t0: float) -> float | None:
    """Time from t0 until the emulated motors' torque is zero for good."""
    log = [(t, a, b) for t, a, b in rig.emulator.torque_log if t > t0]
    last_nonzero = max((t for t, a, b in log if a != 0 or b != 0), default=t0)
    if log and log[-1][0] > last_nonzero:
        return next(t for t, _, _ in log if t > last_nonzero) - t0
    return None


@pytest.fixture
def rig():
    with LockstepRig(initial_state=initial_state(2)) as r:
        yield r


def test_startup_and_shutdown_sequences_on_the_bus(rig: LockstepRig) -> None:
    sniffer = can.Bus(interface="virtual", channel=rig.channel)
    try:
        assert rig.start()
        frames = host_frames(sniffer)
        commands = [p.decode_board_frame(f) for f in frames if f.arbitration_id == p.FrameId.COMMAND]
        assert [(c.code, c.value) for c in commands] == [(1, 1), (20, 1), (2, 1), (3, 1), (30, 100)]
        config = [f for f in frames if f.arbitration_id == p.FrameId.OPTOFORCE_CONFIG]
        # 333 Hz (3), 150 Hz filter (2), zero now (255): 170+0+50+3+3+2+255 = 483 = 0x01E3
        assert [bytes(f.data).hex(" ") for f in config] == ["aa 00 32 03 03 02 ff 01", "e3"]
        assert rig.emulator.system_enabled and rig.emulator.motor_enabled == [True, True]
        assert rig.emulator.receive_timeout_ms == 100
        assert rig.emulator.opto_config.sample_rate_hz == 333.0

        rig.run(0.05, hold)
        host_frames(sniffer)
        rig.link.shutdown(rig.now)
        rig.cycle()
        frames = host_frames(sniffer)
        assert p.decode_board_frame(frames[0]) == p.CurrentReferences(0.0, 0.0)
        assert p.decode_board_frame(frames[-1]) == p.Command(code=1, value=0)
        assert not rig.emulator.system_enabled and rig.emulator.motor_enabled == [False, False]
        assert rig.core.mode == Mode.SHUTDOWN
    finally:
        sniffer.shutdown()


def test_emulated_frames_are_quantized_like_the_robot(rig: LockstepRig) -> None:
    sniffer = can.Bus(interface="virtual", channel=rig.channel)
    try:
        rig.start()
        rig.run(0.02, hold)
        positions, adcs, opto = [], [], []
        assembler = p.OptoForceDataAssembler()
        while (msg := sniffer.recv(timeout=0.0)) is not None:
            if msg.arbitration_id == p.FrameId.POSITION:
                record = p.decode_board_frame(msg)
                positions += [record.motor1, record.motor2]
            elif msg.arbitration_id == p.FrameId.ADC:
                adcs.append(p.decode_board_frame(msg).a)
            elif msg.arbitration_id == p.FrameId.OPTOFORCE_DATA:
                sample = assembler.feed(msg)
                if sample is not None:
                    opto.append(sample.counter)
        counts = np.array(positions) * 5000
        np.testing.assert_allclose(counts, np.round(counts), atol=1e-3)  # whole encoder counts (Q24 aside)
        lsb = 3.3 / 4096
        np.testing.assert_allclose(np.array(adcs) / lsb, np.round(np.array(adcs) / lsb), atol=1e-3)
        assert len(positions) // 2 == pytest.approx(len(adcs)) and len(adcs) >= 20  # 1 kHz board streams
        tail = opto[-15:]
        assert np.all(np.diff(tail) == 1)
        assert 5 <= len(opto) <= 8  # 333 Hz after the driver's configuration (20 ms)
    finally:
        sniffer.shutdown()


def test_readings_track_the_true_state() -> None:
    with LockstepRig(initial_state=initial_state(2)) as rig:
        assert rig.start()
        trace = rig.run(0.6, hold)
        readings = np.array([r.x for r in trace.readings])
        truth = np.array(trace.true_states)
        error = np.abs(readings - truth)
        assert np.median(error[:, H]) < 1e-3
        assert np.median(error[:, PHI_H]) < 2e-3 and np.median(error[:, PHI_K]) < 2e-3
        assert np.median(error[:, 1]) < 0.05  # h_dot through the height filter
        assert np.mean(readings[:, CONTACT] == truth[:, CONTACT]) > 0.95
        standing = trace.readings[-1]
        assert standing.x[CONTACT] == 1.0
        # the OptoForce was zeroed in the air at start-up, so the standing force is the true one
        assert standing.foot_force == pytest.approx(rig.emulator.foot_force, abs=0.1)


FAULTS: dict[str, tuple[Callable, str, str]] = {
    # name: (inject, scenario, expected words in the reason)
    "dropped position frames": (lambda e: e.inject_drop(p.FrameId.POSITION), "stand", "position frames stale"),
    "board stops streaming": (lambda e: e.inject_drop(None), "stand", "board stopped streaming"),
    "delayed frames": (lambda e: e.inject_delay(None, 0.03), "stand", "stale"),
    "stuck OptoForce": (lambda e: e.inject_stuck("optoforce"), "stand", "OptoForce stuck"),
    "stuck encoder": (lambda e: e.inject_stuck("position"), "flight", "encoder of motor"),
    "stuck velocity": (lambda e: e.inject_stuck("velocity"), "flight", "velocity of motor"),
    "stuck height ADC": (lambda e: e.inject_stuck("adc"), "flight", "rail height ADC stuck"),
    "stuck height ADC in stance": (lambda e: e.inject_stuck("adc"), "landing", "rail height ADC stuck"),
    "OptoForce checksum errors": (lambda e: e.inject_checksum_errors(1.0), "stand", "bad packets"),
    "board reset": (lambda e: e.board_reset(), "stand", "board reset"),
    "status error code": (lambda e: e.inject_board_error(1), "stand", "board reports error 1: encoder error"),
    "CAN error frames": (lambda e: e.inject_error_frames(3), "stand", "error frames"),
}


@pytest.mark.parametrize("name", list(FAULTS))
def test_each_fault_ends_in_zero_torque_within_20_ms(name: str) -> None:
    inject, scenario, words = FAULTS[name]
    with LockstepRig(initial_state=initial_state(2) if scenario == "stand" else IN_AIR) as rig:
        assert rig.start()
        if scenario == "stand":
            rig.run(0.4, hold)
            controller = hold
        elif scenario == "landing":  # 10 ms after the touch-down: the leg compresses, the base sinks
            controller = hold
            for _ in range(100):
                rig.run(0.01, hold)
                if rig.last_reading is not None and rig.last_reading.x[CONTACT] > 0.5:
                    break
            rig.run(0.01, hold)
            assert rig.last_reading.x[CONTACT] > 0.5 and rig.emulator.state[1] < -0.5
        else:
            rig.run(0.03, hold)
            controller = swing
            rig.run(0.01, swing)
        assert rig.core.mode == Mode.ACTIVE
        assert np.any(rig.emulator.applied_torque != 0)
        t0 = rig.now
        inject(rig.emulator)
        rig.run(0.06, controller)
        delay = zero_torque_delay(rig, t0)
        assert delay is not None and delay <= 0.020, f"{name}: zero torque after {delay} s ({rig.core.reason})"
        assert rig.core.mode == Mode.SAFE
        assert words in rig.core.reason
        diagnostics = rig.core.diagnostics(rig.now)
        assert diagnostics.level == 2 and words in diagnostics.message


def test_touch_downs_with_an_honest_adc_do_not_look_like_a_stuck_adc() -> None:
    """The bundled PD hop with commands arriving as from policy_node: 1-10 ms late, some lost.

    The hops then come with light, short touch-downs: the foot force hovers around the contact
    threshold, the OptoForce flag lags the foot by up to 5 ms, and the honest ADC holds one value
    across the contact changes. The former check (base rate from the stance kinematics, integrated
    while the ADC is frozen) reported "rail height ADC stuck ... moved the base 4.1 mm" at 2.21 s
    of this run; the base had moved 0.1 mm.
    """
    policy = PdHopPolicy.for_robot(REAL)
    rng = np.random.default_rng(1000)
    adc: list[tuple[float, float]] = []  # (arrival time, volts of the height input)

    def record_adc(msg: can.Message, t: float) -> None:
        if msg.arbitration_id == p.FrameId.ADC:
            adc.append((t, p.decode_board_frame(msg).a))

    with LockstepRig(initial_state=[0.2, 0.0, 1.3, 0.0, 2.3, 0.0]) as rig:
        rig.link.on_frame_hook = record_adc
        assert rig.start()
        pending: list[tuple[int, tuple[float, float]]] = []
        flags, touch_downs, was_in_contact = [], 0, False
        for cycle in range(1, 2501):
            rig.cycle()
            while pending and pending[0][0] <= cycle:
                rig.link.command(*pending.pop(0)[1], rig.now)
            reading = rig.core.reading(rig.now)
            flags.append((rig.now, reading.x[CONTACT] if reading is not None else 0.0))
            in_contact = rig.emulator.state[CONTACT] > 0.5
            touch_downs += in_contact and not was_in_contact
            was_in_contact = in_contact
            if cycle % 10 == 0 and (reading := rig.link.tick(rig.now)) is not None:
                u = np.clip(policy.output(reading.x).u, -REAL.max_torque, REAL.max_torque)
                if rng.random() < 0.05:
                    u = np.zeros(2)  # the policy's watchdog tripped: zero torque
                if rng.random() < 0.9:
                    pending.append((cycle + int(rng.integers(1, 11)), (float(u[0]), float(u[1]))))
            assert rig.core.mode == Mode.ACTIVE, f"at {rig.now:.3f} s: {rig.core.reason}"
    assert touch_downs >= 10
    # The situation that fooled the rate integration: one ADC value held for 5+ samples while the
    # contact flag changed.
    flag_at = dict(flags)  # the frames carry the emulated time of the cycle that sent them
    across, start = 0, 0
    for i in range(1, len(adc) + 1):
        if i == len(adc) or adc[i][1] != adc[start][1]:
            held = {flag_at[t] for t, _ in adc[start:i] if t in flag_at}
            across += i - start >= 5 and len(held) == 2
            start = i
    assert across >= 1, across


def test_published_base_rate_is_not_corrupted_around_contact_changes() -> None:
    """The PD hop with jittered commands (as above): the published h_dot near every true touch-down
    and lift-off against the emulator's true base rate.

    The contact flag lags the foot by up to 5 ms. While it still said stance after a lift-off, the
    height filter took the folding leg's kinematics for the base and published h_dot -1.1 m/s for a
    true -0.15 m/s, and kept it through the following flight; right after a touch-down the board's
    joint rates (encoder differences over 4 ms) still carried the flight swing. Before the fix,
    within 20 ms of a contact change: max 0.94 m/s, p95 0.24 m/s (now 0.30 and 0.11).
    """
    policy = PdHopPolicy.for_robot(REAL)
    rng = np.random.default_rng(1000)
    published, true_contact = [], []
    with LockstepRig(initial_state=[0.2, 0.0, 1.3, 0.0, 2.3, 0.0]) as rig:
        assert rig.start()
        pending: list[tuple[int, tuple[float, float]]] = []
        for cycle in range(1, 2501):
            rig.cycle()
            while pending and pending[0][0] <= cycle:
                rig.link.command(*pending.pop(0)[1], rig.now)
            true_contact.append((rig.now, rig.emulator.state[CONTACT]))
            if cycle % 10 == 0 and (reading := rig.link.tick(rig.now)) is not None:
                published.append((rig.now, reading.x[H_DOT], rig.emulator.state[H_DOT]))
                u = np.clip(policy.output(reading.x).u, -REAL.max_torque, REAL.max_torque)
                if rng.random() < 0.05:
                    u = np.zeros(2)
                if rng.random() < 0.9:
                    pending.append((cycle + int(rng.integers(1, 11)), (float(u[0]), float(u[1]))))
        assert rig.core.mode == Mode.ACTIVE, rig.core.reason
    contact = np.array(true_contact)
    changes = contact[1:, 0][np.diff(contact[:, 1]) != 0]
    assert len(changes) >= 20
    t, rate, true_rate = np.array(published).T
    near = (np.min(np.abs(t[:, None] - changes[None, :]), axis=1) <= 0.020 + 1e-9) & (t > 0.3)
    error = np.abs(rate - true_rate)[near]
    assert near.sum() >= 50
    assert np.percentile(error, 95) < 0.16 and error.max() < 0.5, (np.percentile(error, 95), error.max())


def test_emulator_refuses_a_simulator_stepping_whole_control_steps() -> None:
    from hopper_emulator.emulator import Emulator
    from hopper_sim.simulator import HopperSimulator, SimConfig

    bus = can.Bus(interface="virtual", channel="emulator-refuses-whole-steps")
    try:
        with HopperSimulator(SimConfig(robot="real", substep_s=0.001)) as sim:
            with pytest.raises(ValueError, match=r"SimConfig\(substeps_per_step=1\)"):
                Emulator(bus, sim=sim)
    finally:
        bus.shutdown()


def test_in_process_transport_delivers_what_the_virtual_bus_does() -> None:
    """driver_node's stepped emulation uses the in-process pair: same frames, order and stamps."""
    traces = []
    for transport in ("virtual", "in_process"):
        with LockstepRig(initial_state=initial_state(1), transport=transport) as rig:
            assert rig.start()
            rig.emulator.inject_stuck("optoforce")  # repeats its last packet: resent frames must not alias
            trace = rig.run(0.1, CrouchPushHop())
            traces.append((np.array([r.x if r is not None else np.full(7, np.nan) for r in trace.readings]),
                           rig.core.frames_received, rig.core.reason))
    assert np.array_equal(traces[0][0], traces[1][0], equal_nan=True)
    assert traces[0][1:] == traces[1][1:] and "OptoForce stuck" in traces[0][2]


def test_the_emulators_logs_are_bounded_by_history_s() -> None:
    """A long-running driver_node must not grow: its emulated board logs every cycle."""
    from hopper_emulator.emulator import EmulatorConfig

    with LockstepRig(emulator_config=EmulatorConfig(history_s=0.05), initial_state=initial_state(1)) as rig:
        assert rig.start()
        rig.run(0.2, hold)
        emulator = rig.emulator
        assert all(0 < len(log) <= 50 for log in (emulator.torque_log, emulator.reference_log, emulator.host_frames))
        # The torque log has an entry per cycle: exactly the last 50 ms.
        assert len(emulator.torque_log) == 50 and emulator.time - emulator.torque_log[0][0] < 0.05


def test_light_frame_loss_is_tolerated(rig: LockstepRig) -> None:
    assert rig.start()
    rig.emulator.inject_drop(None, 0.01)
    rig.run(1.0, hold)
    assert rig.core.mode == Mode.ACTIVE, rig.core.reason


def test_board_receive_timeout_stops_the_motors_when_the_driver_goes_silent(rig: LockstepRig) -> None:
    assert rig.start()
    rig.run(0.3, hold)
    assert np.any(rig.emulator.applied_torque != 0)
    last_reference = rig.emulator.reference_log[-1][0]
    for _ in range(120):  # the driver process "dies": only the board keeps running
        rig.emulator.step()
    emulator = rig.emulator
    assert emulator.motor_enabled == [False, False]
    assert emulator.status.error_code == p.BoardError.CAN_RECV_TIMEOUT
    delay = zero_torque_delay(rig, last_reference)
    assert delay is not None and 0.099 <= delay <= 0.103
    # The driver, back, reads the queued frames at their own time stamps: the board's error is the
    # first fault it meets; a re-arm re-runs the start-up.
    rig.run(0.01, hold)
    assert rig.core.mode == Mode.SAFE and "CAN receive timeout" in rig.core.reason, rig.core.reason
    ok, message = rig.link.rearm(rig.now)
    assert ok and "start-up" in message
    rig.run(0.02, hold)
    assert rig.core.mode == Mode.ACTIVE and emulator.motor_enabled == [True, True]


def test_board_reset_needs_a_new_calibration_before_rearming(rig: LockstepRig) -> None:
    assert rig.start()
    rig.run(0.3, hold)
    rig.emulator.board_reset()
    rig.run(0.02, hold)
    assert rig.core.mode == Mode.SAFE
    ok, message = rig.link.rearm(rig.now)
    assert not ok and "calibrate" in message
    rig.core.set_calibration(rig.core.calibration.with_offsets(rig.emulator.true_joint_offsets()))
    ok, _ = rig.link.rearm(rig.now)
    assert ok
    rig.run(0.03, hold)
    assert rig.core.mode == Mode.ACTIVE
    assert rig.core.reading(rig.now).x[PHI_K] == pytest.approx(rig.emulator.state[PHI_K], abs=2e-3)


def test_estop_through_the_link(rig: LockstepRig) -> None:
    assert rig.start()
    rig.run(0.3, hold)
    t0 = rig.now
    rig.link.estop("test", rig.now)
    rig.run(0.03, hold)
    assert rig.core.mode == Mode.ESTOP and rig.core.reason == "e-stop: test"
    assert zero_torque_delay(rig, t0) <= 0.002


class CrouchPushHop:
    """A scripted hop for the real robot's torque limit: crouch, push the knee straight, fold."""

    def __init__(self) -> None:
        self.phase, self.grounded = "crouch", 0.0

    def __call__(self, reading) -> list[float]:
        x, limit = reading.x, REAL.max_torque
        if self.phase == "crouch":
            self.grounded = self.grounded + 0.01 if x[CONTACT] > 0.5 else 0.0
            if self.grounded >= 0.3:
                self.phase = "push"
        if self.phase == "push":
            if x[PHI_K] > 0.5 and x[CONTACT] > 0.5:
                return [0.0, -limit]
            self.phase = "fold"
        return list(np.clip([3.0 * (1.0 - x[PHI_H]), 3.0 * (2.0 - x[PHI_K])], -limit, limit))


def test_scripted_hop_through_the_driver_lifts_the_base() -> None:
    with LockstepRig(initial_state=initial_state(1)) as rig:
        assert rig.start()
        hop = CrouchPushHop()
        trace = rig.run(1.2, hop)
        truth = np.array(trace.true_states)
        assert rig.core.mode == Mode.ACTIVE, rig.core.reason
        assert hop.phase == "fold"
        push = next(i for i, r in enumerate(trace.readings) if r.x[PHI_K] < 1.9 and i > 30)
        crouched = truth[push, H]
        airborne = truth[push:, CONTACT] < 0.5
        assert airborne.sum() >= 5  # at least 50 ms of flight after the push
        assert truth[push:, H].max() > crouched + 0.05


def test_fallen_robot_reads_still_not_falling() -> None:
    """Resting on its hip (no foot force), the base must read h_dot = 0, not a free fall."""
    with LockstepRig(initial_state=initial_state(2)) as rig:
        assert rig.start()
        trace = rig.run(1.5)  # no commands: zero torque, the leg folds and the base sinks to the floor
        truth, reading = trace.true_states[-1], trace.readings[-1]
        assert abs(truth[1]) < 0.01 and reading.x[CONTACT] == truth[CONTACT]
        assert abs(reading.x[1]) < 0.05, reading.x
        assert rig.core.mode == Mode.ACTIVE, rig.core.reason


def test_the_emulated_floor_moves_with_the_emulated_clock_and_a_fixed_floor_stops_it() -> None:
    """The paper's moving slope on the emulated robot: the floor follows hopper_sim.moving_floor on the
    board's clock; a fixed floor that would bury the robot is refused and changes nothing."""
    from hopper_sim.moving_floor import MovingFloor

    floor = MovingFloor(frequency_hz=2.0)
    with LockstepRig(initial_state=initial_state(1)) as rig:
        assert rig.start()
        rig.emulator.set_moving_floor(floor)
        seen = []
        for _ in range(30):
            rig.run(0.01)
            seen.append(rig.emulator.terrain)
            assert rig.emulator.terrain.slope == pytest.approx(floor.slope_at(rig.emulator.time - rig.emulator.dt), abs=1e-12)
        assert len({t.slope for t in seen}) == 30
        with pytest.raises(ValueError, match="bury"):
            rig.emulator.set_terrain(0.19, 0.0)
        assert rig.emulator.moving_floor is floor  # refused: nothing changed
        fixed = rig.emulator.set_terrain(-0.02, 0.1)
        rig.run(0.05)
        assert rig.emulator.moving_floor is None and rig.emulator.terrain == fixed


def test_on_a_slope_the_optoforce_sees_the_floors_normal_in_the_shanks_frame() -> None:
    """The ground pushes along the floor's normal: with the shank along that normal the sensor reads
    the force on its z axis only, whatever the slope (on a 25 deg floor a vertical force would put
    42 % of it on x)."""
    slope = math.radians(25.0)
    with LockstepRig(initial_state=initial_state(1)) as rig:
        rig.emulator.set_terrain(0.0, slope)
        # The shank along the normal (phi_h - phi_k = slope), the foot 3 cm above the floor.
        phi_h, phi_k = 0.7, 0.7 - slope
        foot_drop = REAL.thigh_length * math.cos(phi_h) + REAL.shank_length * math.cos(phi_h - phi_k)
        foot_x = REAL.thigh_length * math.sin(phi_h) + REAL.shank_length * math.sin(phi_h - phi_k)
        rig.emulator.reset([foot_drop + foot_x * math.tan(slope) + 0.03, 0.0, phi_h, 0.0, phi_k, 0.0])
        for _ in range(400):
            rig.emulator.step()
            if rig.emulator.foot_force > 0.5:
                break
        force = rig.emulator._sensor_force()
        assert rig.emulator.foot_force > 0.5
        x = rig.emulator.state
        assert math.atan2(force[0], force[2]) == pytest.approx(x[PHI_H] - x[PHI_K] - slope, abs=1e-9)
        assert abs(force[0]) < 0.1 * force[2] and np.linalg.norm(force) == pytest.approx(rig.emulator.foot_force)


def test_posture_hold_brings_the_held_leg_to_the_start_angles() -> None:
    """The robot's reset between runs: the base held on the rail (the operator's hand, here the
    emulator's clamp), the driver's hold brings the joints to x0^1's angles whatever is commanded."""
    with LockstepRig(initial_state=[0.35, 0.0, 0.9, 0.0, 1.4, 0.0, 0.0]) as rig:
        rig.emulator.clamp_base(0.35)
        assert rig.start()
        assert rig.link.hold_posture((initial_state(1)[PHI_H], initial_state(1)[PHI_K]), rig.now)[0]
        trace = rig.run(0.6, swing)
        angles = np.array([r.x[[PHI_H, PHI_K]] for r in trace.readings])
        np.testing.assert_allclose(angles[-10:], np.tile([1.3, 2.3], (10, 1)), atol=0.01)
        torques = np.array([(a, b) for _, a, b in rig.emulator.torque_log])
        assert np.abs(torques).max() <= rig.core.config.hold_torque_limit + 1e-3
        assert rig.link.release_posture(rig.now) == (True, "released: commands apply")
        rig.run(0.05, swing)
        assert rig.emulator.torque_log[-1][1:] == pytest.approx((0.3, -0.3), abs=1e-3)
