"""policy_node's and recorder_node's parameters: the packaged YAML files equal the declared
defaults, and bad values stop the node with one line and exit 2."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

from hopper_common.testing import run_node

pytestmark = [pytest.mark.ros]

CONFIG = Path(__file__).resolve().parents[1] / "config"


def block(name: str, node: str) -> dict:
    return yaml.safe_load((CONFIG / name).read_text())[node]["ros__parameters"]


def test_policy_node_yaml_equals_the_declared_defaults_and_the_real_robot_file_is_valid():
    from hopper_common.node_parameters import check_parameters, declared_defaults
    from hopper_controller.policy_node import NODE_NAME, Settings

    assert block("policy_node.yaml", NODE_NAME) == declared_defaults(Settings)
    real = block("policy_node_real.yaml", NODE_NAME)
    assert set(real) == set(declared_defaults(Settings))  # written out in full, like the default file
    settings = check_parameters(Settings, real, NODE_NAME)
    assert settings.robot == "real" and not settings.autostart and not settings.auto_recover


def test_recorder_yaml_equals_the_declared_defaults():
    from hopper_common.node_parameters import declared_defaults
    from hopper_controller.recorder_node import NODE_NAME, RecorderSettings

    assert block("recorder.yaml", NODE_NAME) == declared_defaults(RecorderSettings)


def run_controller_node(module: str, *params: str) -> subprocess.CompletedProcess:
    return run_node(f"hopper_controller.{module}", *params)


@pytest.mark.parametrize(
    ("module", "param", "words"),
    [
        # Accepted before: a watchdog of 1e9 periods never fires.
        ("policy_node", "watchdog_periods:=1e9", "parameter watchdog_periods is 1000000000.0, expected float: in [1, 200]"),
        ("policy_node", "seed:=-1", "parameter seed is -1, expected int: in [0, inf]"),  # a traceback before
        ("policy_node", "beta:=abc", "parameter beta is 'abc' (str), expected float"),
        ("policy_node", "rate_hz:=1.0", "unknown parameter(s) rate_hz; policy_node has policy_kind"),
        ("policy_node", "executor:=fast", "parameter executor is 'fast', expected str: one of events, single_threaded"),
        ("recorder_node", "chunk_duration_s:=-1.0", "parameter chunk_duration_s is -1.0, expected float: in (0, 3600]"),
        ("recorder_node", "topics:=5", "parameter topics is 5, expected list of str"),
    ],
)
def test_a_bad_parameter_is_one_line_and_exit_2(module: str, param: str, words: str):
    try:
        result = run_controller_node(module, param)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{module} ran with {param}")
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"{module}: cannot start: ") and words in lines[0], lines
