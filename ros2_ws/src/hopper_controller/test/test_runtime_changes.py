"""What policy_node lets an operator change while it runs (pure rules; the node test drives them)."""

from __future__ import annotations

import numpy as np
import pytest

from hopper_common.node_parameters import ParameterError, check_runtime_update, parameter_specs
from hopper_common.policy.pd_hop import PdHopPolicy
from hopper_common.state import X0_2
from hopper_controller.controller import PolicyController
from hopper_controller.runtime_changes import RUNTIME_PARAMETERS, check_runtime_change
from hopper_controller.safety import Mode, SafetyConfig, SafetySupervisor

pytest.importorskip("hopper_msgs")
from hopper_controller.policy_node import Settings, safety_config  # noqa: E402


def test_runtime_parameters_are_declared_ones():
    assert set(RUNTIME_PARAMETERS) <= {spec.name for spec in parameter_specs(Settings)}


@pytest.mark.parametrize("mode", list(Mode))
def test_the_torque_limit_goes_down_any_time_and_up_only_when_not_running(mode):
    high, low = SafetyConfig(1.3), SafetyConfig(0.5)
    check_runtime_change(high, low, mode)
    if mode is Mode.RUNNING:
        with pytest.raises(ParameterError, match="clamp in force is 0.5 N m and the robot is running"):
            check_runtime_change(low, high, mode)
    else:
        check_runtime_change(low, high, mode)


def test_a_change_keeps_the_start_up_limits():
    settings = check_runtime_update(Settings(), {"torque_limit": 0.9}, RUNTIME_PARAMETERS, "policy_node")
    assert safety_config(settings).max_torque == 0.9
    assert safety_config(Settings()).max_torque == 1.3  # 0: the sim robot's maximum
    too_high = check_runtime_update(Settings(), {"torque_limit": 2.0}, RUNTIME_PARAMETERS, "policy_node")
    with pytest.raises(ParameterError, match=r"torque_limit 2.0 must be in \(0, 1.3\]"):
        safety_config(too_high)
    with pytest.raises(ParameterError, match="parameter robot is read at start-up only"):
        check_runtime_update(Settings(), {"robot": "real"}, RUNTIME_PARAMETERS, "policy_node")


def test_set_beta_changes_the_noise_of_the_next_commands():
    supervisor = SafetySupervisor(SafetyConfig(100.0))  # no clamp in the way
    controller = PolicyController(PdHopPolicy(), supervisor, beta=0.0, rng=np.random.default_rng(0))
    stamp = 0

    def noise(n: int) -> np.ndarray:
        nonlocal stamp
        out = []
        for _ in range(n):
            stamp += 10_000_000
            step = controller.step(X0_2, stamp, stamp * 1e-9)
            out.append(step.command - step.u_mean)
        return np.array(out)

    assert np.all(noise(20) == 0.0)
    controller.set_beta(0.05)
    assert np.var(noise(2000)) == pytest.approx(0.05, rel=0.1)
    with pytest.raises(ValueError, match="non-negative variance"):
        controller.set_beta(-1.0)
    assert controller.beta == 0.05
