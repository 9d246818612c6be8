"""The operator console's model: keys, PHVS over the window, what the screen says."""

from __future__ import annotations

import numpy as np

from hopper_common.metrics import phvs
from hopper_controller.console import KEYS, PHVS_WINDOW_S, ConsoleModel, request_for_key

CONTROLLER = "hopper_controller: policy_node"


def test_every_operator_request_has_a_key_and_other_keys_do_nothing():
    assert set(KEYS.values()) == {"estop", "reset", "arm", "start", "disarm", "quit"}
    assert request_for_key(" ") == request_for_key("e") == request_for_key("E") == "estop"
    assert request_for_key("x") is None
    assert request_for_key("\x1b") is None


def test_phvs_is_over_the_last_window_of_states():
    model = ConsoleModel()
    assert model.window_phvs() is None
    window = int(round(PHVS_WINDOW_S * 100))
    rng = np.random.default_rng(0)
    states = rng.normal(size=(window + 250, 7))
    for i, x in enumerate(states):
        model.on_state(x, float(i))
    assert model.window_phvs() == float(phvs(states[-window:]))
    assert model.states_seen == window + 250


def test_screen_shows_mode_faults_limit_and_answers():
    model = ConsoleModel()
    assert "no report from policy_node" in model.screen(0.0)[3]
    model.on_report(CONTROLLER, 2, "estop: e-stop topic /hopper/estop",
                    {"mode": "estop", "faults": "3", "torque_limit": "1.3", "robot": "sim"}, now_s=1.0)
    model.on_answer("estop", True, "e-stop latched (mode estop)", 0.004)
    model.on_answer("start", False, "cannot start from estop", 0.002)
    text = "\n".join(model.screen(2.5))
    assert "MODE: ESTOP" in text
    assert "faults 3" in text
    assert "torque limit 1.3 N m" in text
    assert "estop: ok: e-stop latched (mode estop) (4 ms)" in text
    assert "start: REFUSED: cannot start from estop" in text
    assert "(1.5 s ago)" in text


def test_the_first_state_alone_draws_without_a_phvs():
    model = ConsoleModel()
    model.on_state(np.zeros(7), 0.0)
    assert model.window_phvs() is None  # x_0 alone: no step to score yet
    assert "PHVS (last 10 s): - m^2/s^2   states 1" in "\n".join(model.screen(0.1))
    model.on_state(np.array([0.2, 1.0, 0, 0, 0, 0, 0]), 0.01)
    assert model.window_phvs() == 1.0


def test_an_estop_is_confirmed_by_the_controllers_report_and_a_deaf_graph_is_shouted():
    model = ConsoleModel()
    model.on_estop_sent(0, 1.0)
    assert "NOBODY LISTENS" in model.answers[-1]
    model.on_estop_sent(2, 1.0)
    model.on_report(CONTROLLER, 0, "running", {"mode": "running"}, 1.005)  # a report from before the latch
    assert not any("confirmed" in a for a in model.answers)
    model.on_report(CONTROLLER, 2, "estop: e-stop topic /hopper/estop", {"mode": "estop"}, 1.012)
    assert model.answers[-1] == "estop: confirmed by policy_node: estop: e-stop topic /hopper/estop (12 ms after the key)"
    model.on_report(CONTROLLER, 2, "estop: e-stop topic /hopper/estop", {"mode": "estop"}, 2.0)
    assert sum("confirmed" in a for a in model.answers) == 1  # once per press
