"""The safety rules of policy_node's supervisor, one test per rule a user relies on."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.robot import REAL, SIM
from hopper_common.state import CONTROL_PERIOD_S, X0_1
from hopper_controller.safety import Level, Mode, SafetyConfig, SafetySupervisor

PERIOD_NS = int(CONTROL_PERIOD_S * 1e9)
BIG = np.array([5.0, -5.0])


class Stream:
    """Feeds states 10 ms apart to a supervisor, like a 100 Hz state topic."""

    def __init__(self, supervisor: SafetySupervisor) -> None:
        self.sup = supervisor
        self.t = 0.0
        self.stamp = 1_000_000_000

    def send(self, state=X0_1, torque=BIG, *, stamp: int | None = None, dt: float = CONTROL_PERIOD_S):
        self.t += dt
        if stamp is None:
            self.stamp += PERIOD_NS
            stamp = self.stamp
        verdict = self.sup.accept_state(np.asarray(state, dtype=float), stamp, self.t)
        return verdict, self.sup.command(torque, verdict)


def make(autostart=False, auto_recover=True, robot=SIM, periods=3.0):
    sup = SafetySupervisor(SafetyConfig(robot.max_torque, autostart=autostart, auto_recover=auto_recover,
                                        watchdog_periods=periods))
    return sup, Stream(sup)


def running(**kw):
    sup, s = make(**kw)
    s.send()
    assert sup.arm(s.t).success and sup.start(s.t).success
    return sup, s


def test_zero_torque_unless_running():
    sup, s = make()
    assert sup.mode is Mode.IDLE
    _, u = s.send()
    assert np.all(u == 0.0)
    assert sup.arm(s.t).success and sup.mode is Mode.ARMED
    _, u = s.send()
    assert np.all(u == 0.0)
    assert sup.start(s.t).success and sup.mode is Mode.RUNNING
    _, u = s.send(torque=[0.3, -0.2])
    np.testing.assert_array_equal(u, [0.3, -0.2])


def test_start_needs_arming_and_a_fresh_valid_state():
    sup, s = make()
    assert not sup.start(0.0).success  # idle
    assert sup.arm(0.0).success
    refused = sup.start(0.0)
    assert not refused.success and "no valid state" in refused.message
    s.send()
    stale = s.t + 10 * CONTROL_PERIOD_S
    refused = sup.start(stale)
    assert not refused.success and "ms ago" in refused.message and sup.mode is Mode.ARMED
    assert sup.start(s.t).success


def test_torque_is_clamped_to_the_robot_limit():
    sup, s = running(robot=REAL)
    _, u = s.send(torque=[5.0, -0.1])
    np.testing.assert_array_equal(u, [REAL.max_torque, -0.1])
    _, u = s.send(torque=[-9.0, 9.0])
    np.testing.assert_array_equal(u, [-REAL.max_torque, REAL.max_torque])


def test_non_finite_torque_is_zeroed_and_faults():
    sup, s = running()
    _, u = s.send(torque=[np.nan, 0.1])
    assert np.all(u == 0.0)
    assert sup.mode is Mode.FAULT and "unusable torque" in sup.fault_reason


def test_autostart_runs_on_first_valid_state_once():
    sup, s = make(autostart=True)
    v, u = s.send(state=np.full(7, np.nan))
    assert not v.valid and sup.mode is Mode.IDLE and np.all(u == 0.0)
    v, u = s.send()
    assert v.apply and sup.mode is Mode.RUNNING and np.all(np.abs(u) == SIM.max_torque)
    # An operator's disarm is not undone by autostart.
    assert sup.disarm().success
    _, u = s.send()
    assert sup.mode is Mode.IDLE and np.all(u == 0.0)


@pytest.mark.parametrize("field,value,words", [(1, np.nan, "h_dot is nan"), (0, 7.0, "h = 7 outside"),
                                                (5, np.inf, "phi_k_dot is inf")])
def test_invalid_state_gives_zero_torque_and_names_the_field(field, value, words):
    sup, s = running()
    bad = X0_1.copy()
    bad[field] = value
    v, u = s.send(state=bad)
    assert not v.valid and np.all(u == 0.0)
    assert any(words in r for r in v.reasons), v.reasons
    assert sup.mode is Mode.FAULT and words in sup.fault_reason
    events = sup.drain_events()
    assert any(e.level is Level.ERROR and words in e.message for e in events)


def test_auto_recover_resumes_on_the_next_valid_state():
    sup, s = running(auto_recover=True)
    s.send(state=np.full(7, np.nan))
    v, u = s.send()
    assert v.apply and sup.mode is Mode.RUNNING and np.any(u != 0)


def test_without_auto_recover_a_fault_latches_until_acknowledged():
    sup, s = running(auto_recover=False)
    s.send(state=np.full(7, np.nan))
    for _ in range(5):
        v, u = s.send()
        assert v.valid and not v.apply and np.all(u == 0.0)
    assert sup.mode is Mode.FAULT
    assert not sup.start(s.t).success  # must acknowledge first
    assert sup.arm(s.t).success and sup.mode is Mode.ARMED and sup.fault_reason is None
    assert sup.start(s.t).success
    _, u = s.send()
    assert np.any(u != 0)


@pytest.mark.parametrize("offset_ns,kind", [(0, "duplicate"), (-3 * PERIOD_NS, "out of order")])
def test_stamps_must_increase(offset_ns, kind):
    sup, s = running()
    s.send()
    v, u = s.send(stamp=s.stamp + offset_ns)
    assert not v.valid and np.all(u == 0.0)
    assert any(kind in r for r in v.reasons), v.reasons
    # The stream continues from the rejected stamp: a restarted clock costs one state.
    v, u = s.send(stamp=s.stamp + offset_ns + PERIOD_NS)
    assert v.valid and v.apply


def test_watchdog_fires_once_after_the_configured_periods():
    sup, s = running(periods=3.0)
    last = s.t
    assert sup.check_watchdog(last + 2.9 * CONTROL_PERIOD_S) is None
    assert sup.mode is Mode.RUNNING
    reason = sup.check_watchdog(last + 3.5 * CONTROL_PERIOD_S)
    assert reason is not None and "watchdog" in reason and "35 ms" in reason
    assert sup.mode is Mode.FAULT
    assert sup.check_watchdog(last + 1.0) is None  # once per stall
    v, u = s.send(dt=1.0)  # the stream is back: auto recovery
    assert v.apply and sup.mode is Mode.RUNNING


def test_watchdog_latches_without_auto_recover():
    sup, s = running(auto_recover=False)
    assert sup.check_watchdog(s.t + 1.0) is not None
    _, u = s.send(dt=1.0)
    assert sup.mode is Mode.FAULT and np.all(u == 0.0)


def test_watchdog_is_silent_before_the_first_state_and_not_a_fault_when_idle():
    sup, s = make()
    assert sup.check_watchdog(100.0) is None
    s.send()
    assert sup.check_watchdog(s.t + 1.0) is not None
    assert sup.mode is Mode.IDLE  # torque was zero anyway
    assert any(e.level is Level.WARN for e in sup.drain_events())


def test_estop_latches_until_explicit_reset():
    sup, s = running(autostart=True)
    assert sup.trigger_estop("operator pressed the button").success
    assert sup.mode is Mode.ESTOP
    for request in (sup.disarm, lambda: sup.arm(s.t), lambda: sup.start(s.t)):
        result = request()
        assert not result.success and sup.mode is Mode.ESTOP
    for _ in range(3):
        v, u = s.send()
        assert v.valid and np.all(u == 0.0)
    assert sup.trigger_estop("again").success and sup.estop_reason == "operator pressed the button"
    assert sup.reset_estop().success and sup.mode is Mode.IDLE
    _, u = s.send()  # reset leads to idle, never back to torque (no autostart either)
    assert sup.mode is Mode.IDLE and np.all(u == 0.0)
    assert not sup.reset_estop().success


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="max_torque"):
        SafetyConfig(0.0)
    with pytest.raises(ValueError, match="watchdog_periods"):
        SafetyConfig(1.0, watchdog_periods=-1)


def logged(sup):
    return [e.message for e in sup.drain_events() if e.log]


def test_recoverable_faults_are_one_line_per_episode_with_a_count():
    sup, s = running(auto_recover=True)
    sup.drain_events()
    for _ in range(50):  # fault, recover, fault, ... (the flood of one line per state)
        s.send(state=np.full(7, np.nan))
        s.send()
    during = logged(sup)
    assert len(during) == 1 and "running -> fault" in during[0] and "invalid state" in during[0], during
    for _ in range(int(1.2 / CONTROL_PERIOD_S)):  # a quiet second of the robot's time ends the episode
        s.send()
        sup.check_watchdog(s.t)
    after = logged(sup)
    assert len(after) == 1 and "50 fault(s)" in after[0], after
    assert sup.fault_episodes == 1 and sup.faults == 50 and sup.latched_faults == 0
    s.send(state=np.full(7, np.nan))  # a new episode is reported again
    assert len(logged(sup)) == 1 and sup.fault_episodes == 2


def test_a_latched_fault_is_reported_once_with_its_cause_and_counted_at_acknowledgement():
    sup, s = running(auto_recover=False)
    sup.drain_events()
    s.send(state=np.full(7, np.nan))
    for _ in range(30):
        s.send(state=np.full(7, np.inf))
        sup.check_watchdog(s.t + 1.0)
    lines = logged(sup)
    assert len(lines) == 1 and "nan" in lines[0].lower() and "latched" in lines[0], lines
    assert sup.latched_faults == 1 and "nan" in sup.fault_reason.lower()
    assert sup.arm(s.t).success
    (ack,) = logged(sup)
    assert "fault acknowledged" in ack and "60 more fault(s)" in ack, ack  # 30 invalid states, 30 watchdog
