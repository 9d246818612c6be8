"""sim_node's parameters: declared once, the packaged YAML equals the declared defaults, bad values
stop the node with one line and exit 2."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

pytest.importorskip("hopper_msgs")
from hopper_common.node_parameters import check_parameters, declared_defaults  # noqa: E402
from hopper_common.testing import run_node  # noqa: E402
from hopper_sim.sim_node import NODE_NAME, SimNodeSettings  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "config" / "sim_node.yaml"


def test_packaged_yaml_equals_the_declared_defaults():
    block = yaml.safe_load(CONFIG.read_text())[NODE_NAME]["ros__parameters"]
    assert block == declared_defaults(SimNodeSettings)
    assert check_parameters(SimNodeSettings, block, NODE_NAME) == SimNodeSettings()


def run_sim_node(*params: str) -> subprocess.CompletedProcess:
    return run_node("hopper_sim.sim_node_entry", *params)


@pytest.mark.parametrize(
    ("param", "words"),
    [
        ("rate_hz:=abc", "unknown parameter(s) rate_hz; hopper_sim has robot, substep_s"),  # ignored before
        ("clock_mode:=fast", "parameter clock_mode is 'fast', expected str: one of realtime, lockstep"),
        ("substep_s:=abc", "parameter substep_s is 'abc' (str), expected float"),  # a traceback before
        # Accepted before: the lockstep clock never waited for the controller and free-ran at 5x.
        ("lockstep_timeout_s:=-1.0", "parameter lockstep_timeout_s is -1.0, expected float: in (0, 3600]"),
        ("substep_s:=0.0003", "does not divide the control period"),
        ("floor_height:=1000000000.0", "floor_height 1e+09 m is off the rail"),
        ("initial_state:=[1e300,0.0,1.3,0.0,2.3,0.0]", "h = 1e+300 outside [-1, 3]"),
    ],
)
def test_a_bad_parameter_is_one_line_and_exit_2(param: str, words: str):
    try:
        result = run_sim_node(param)
    except subprocess.TimeoutExpired:
        pytest.fail(f"sim_node ran with {param}")
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    # PyBullet's C code prints its build time to stderr at import; everything else is ours.
    lines = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("pybullet build time")]
    assert len(lines) == 1 and lines[0].startswith("hopper_sim: cannot start: ") and words in lines[0], lines
