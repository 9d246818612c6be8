"""Run summaries count what the nodes' diagnostics report, and say when a run fell behind real time."""

from __future__ import annotations

from hopper_common.run_health import summarize

CONTROLLER = "hopper_controller: policy_node"
SIM = "hopper_sim: hopper_sim"


def test_counters_of_every_node_become_counts_and_sentences():
    health = summarize({
        CONTROLLER: {"mode": "running", "faults": "2", "watchdog_trips": "2", "states_rejected": "0"},
        SIM: {"commands_ok": "980", "commands_stale": "12", "commands_missing": "1", "realtime_overruns": "3",
              "sim_time_s": "10.00", "wall_time_s": "10.05", "real_time_factor": "0.9950"},
    })
    assert health.counts == {"stale commands": 12, "missing commands": 1, "controller faults": 2,
                             "watchdog trips": 2, "real-time overruns": 3}
    assert f"{SIM}: 12 stale commands" in health.warnings
    assert f"{CONTROLLER}: 2 watchdog trips" in health.warnings
    assert not health.slower_than_real_time
    assert health.real_time_factor == 0.995


def test_a_clean_run_has_no_warnings_and_a_slow_one_says_so():
    clean = summarize({CONTROLLER: {"faults": "0", "watchdog_trips": "0"}, SIM: {"commands_ok": "1000"}})
    assert clean.warnings == [] and clean.counts == {}
    slow = summarize({SIM: {"commands_ok": "500", "sim_time_s": "5.00", "wall_time_s": "10.00",
                            "real_time_factor": "0.5000"}})
    assert slow.slower_than_real_time
    assert slow.warnings == [f"{SIM}: slower than real time: 5.00 s simulated in 10.00 s of wall time (factor 0.500)"]


def test_a_driver_in_safe_mode_is_reported():
    health = summarize({"driver_node: hopper CAN driver": {"mode": "safe", "reason": "encoder timeout",
                                                            "stale_commands": "4"}})
    assert health.counts == {"driver stale commands": 4, "safe mode": 1}
    assert "driver_node: hopper CAN driver: in safe mode (encoder timeout)" in health.warnings
