"""driver_node's parameters: driver.yaml equals the declared defaults, bad values stop the node with
one line and exit 2."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")
pytest.importorskip("hopper_msgs.msg")
from ament_index_python.packages import get_package_share_directory  # noqa: E402

from hopper_common.node_parameters import check_parameter_groups  # noqa: E402
from hopper_common.testing import run_node  # noqa: E402
from hopper_driver.driver_core import DriverConfig  # noqa: E402
from hopper_driver.driver_settings import NODE_NAME, DriverNodeSettings, declared_defaults  # noqa: E402

# The driver package's installed parameter files (what `--params-file` users load).
CONFIG = Path(get_package_share_directory("hopper_driver")) / "config"


def block(name: str) -> dict:
    return yaml.safe_load((CONFIG / name).read_text())[NODE_NAME]["ros__parameters"]


def test_driver_yaml_equals_the_declared_defaults():
    assert block("driver.yaml") == declared_defaults()


def test_emulated_yaml_is_valid():
    settings, config = check_parameter_groups((DriverNodeSettings, DriverConfig), block("emulated.yaml"), NODE_NAME)
    assert settings.emulate and settings.emulator_clock == "stepped" and config == DriverConfig()


def run_driver(*params: str) -> subprocess.CompletedProcess:
    return run_node("hopper_driver.driver_node", *params)


@pytest.mark.parametrize(
    ("param", "words"),
    [
        ("rate_hz:=abc", "unknown parameter(s) rate_hz; driver_node has config_file, interface"),  # ignored before
        ("bitrate:=abc", "parameter bitrate is 'abc' (str), expected int"),
        ("emulator_clock:=fast", "parameter emulator_clock is 'fast', expected str: one of stepped, threaded"),
        ("watchdog_periods:=0", "driver parameter watchdog_periods must be an integer >= 1, not 0"),
        ("hip_limits:=[1.0]", "driver parameter hip_limits must be [lower, upper]"),
        ("emulator_latency_ms:=2.5", "parameter emulator_latency_ms is 2.5 (float), expected int"),
        ("emulator_latency_ms:=10", "emulator_latency_ms"),
        ("config_file:=/nonexistent.yaml", "parameter config_file '/nonexistent.yaml': [Errno 2]"),
    ],
)
def test_a_bad_parameter_is_one_line_and_exit_2(param: str, words: str):
    try:
        result = run_driver("emulate:=true", param)
    except subprocess.TimeoutExpired:
        pytest.fail(f"driver_node ran with {param}")
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("driver_node: ") and words in lines[0], lines


def test_a_config_file_applies_under_the_command_line(tmp_path: Path):
    path = tmp_path / "driver.yaml"
    path.write_text(f"{NODE_NAME}:\n  ros__parameters:\n    emulate: true\n    rate_hz: 3.0\n")
    result = run_driver(f"config_file:={path}")
    assert result.returncode == 2 and "unknown parameter(s) rate_hz" in result.stderr, result.stderr[-2000:]


def test_the_moving_floor_defaults_are_hopper_sims():
    """driver_node cannot import hopper_sim on the robot, so it writes the moving floor's defaults itself."""
    from hopper_sim.moving_floor import MovingFloor

    default, settings = MovingFloor(), DriverNodeSettings()
    assert settings.emulator_moving_floor_slopes == default.slope_range
    assert settings.emulator_moving_floor_pivot_x == default.pivot_x
    assert settings.emulator_moving_floor_phase == default.phase
