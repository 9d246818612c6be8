"""driver_node for the real robot runs where PyBullet and hopper_sim cannot be imported.

A subprocess blocks both on ``sys.meta_path`` before anything is imported, then starts the driver
node on a python-can ``virtual`` bus (no board answers: the driver starts and falls into safe mode,
as on a robot whose board is off) and runs its 100 Hz loop.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("hopper_msgs.msg")

BLOCKER = textwrap.dedent(
    """
    import importlib.abc, sys

    class Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("pybullet", "pybullet_data", "hopper_sim", "hopper_emulator"):
                raise ImportError(f"{name} is blocked: the robot has no PyBullet")
            return None

    sys.meta_path.insert(0, Blocker())
    """
)

START_DRIVER = BLOCKER + textwrap.dedent(
    """
    import time
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from hopper_driver.driver_node import DriverNode

    rclpy.init(args=["driver_node", "--ros-args", "-p", "interface:=virtual", "-p", "channel:=no_pybullet",
                     "-p", "startup_timeout_s:=0.2"])
    node = DriverNode()
    node.start()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    mode = node.core.mode.value
    node.stop()
    node.destroy_node()
    rclpy.shutdown()
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("pybullet", "hopper_sim", "hopper_emulator"))
    print("MODE", mode, "LOADED", loaded)
    """
)


def run(code: str, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)  # loopback-only on the test process's claimed domain (hopper_common.testing)
    return subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True, text=True, timeout=120)


def test_the_blocker_blocks() -> None:
    result = run(BLOCKER + "import hopper_sim.simulator")
    assert result.returncode != 0 and "hopper_sim is blocked" in result.stderr


def test_driver_node_starts_and_runs_without_pybullet_or_hopper_sim() -> None:
    result = run(START_DRIVER)
    assert result.returncode == 0, result.stderr[-3000:]
    # No board on the bus: the driver stops in safe mode (zero torque) instead of running blind.
    assert "MODE safe LOADED []" in result.stdout, result.stdout + result.stderr[-2000:]


def test_emulation_without_pybullet_is_one_clear_line_and_exit_2() -> None:
    code = BLOCKER + textwrap.dedent(
        """
        import sys
        from hopper_driver.driver_node import main
        sys.argv = ["driver_node", "--ros-args", "-p", "emulate:=true"]
        main()
        """
    )
    result = run(code)
    assert result.returncode == 2, result.stderr[-3000:]
    assert "emulate:=true needs the emulated robot (hopper_emulator, with hopper_sim and PyBullet)" in result.stderr
    assert "Traceback" not in result.stderr


def test_every_driver_module_imports_without_the_emulator() -> None:
    """The robot's install: hopper_driver alone, no hopper_emulator, hopper_sim or PyBullet."""
    code = BLOCKER + textwrap.dedent(
        """
        import importlib
        from pathlib import Path
        modules = sorted(p.stem for p in Path(sys.argv[1]).glob("*.py") if p.stem != "__init__")
        for module in modules:
            importlib.import_module("hopper_driver." + module)
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("pybullet", "hopper_sim", "hopper_emulator"))
        print("IMPORTED", " ".join(modules), "LOADED", loaded)
        """
    )
    # The modules of the source tree (an install may still hold modules that moved out).
    result = run(code, str(Path(__file__).resolve().parents[1] / "hopper_driver"))
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.rstrip().endswith("LOADED []"), result.stdout
    for module in ("driver_node", "driver_core", "driver_settings", "protocol", "can_link", "calibrate"):
        assert f" {module} " in result.stdout, result.stdout


def test_package_declares_no_emulator_dependency() -> None:
    import xml.etree.ElementTree as ET

    root = ET.parse(Path(__file__).resolve().parents[1] / "package.xml").getroot()
    depends = {e.text for e in root if e.tag.endswith("depend")}
    assert not depends & {"hopper_emulator", "hopper_sim", "hopper_learning", "python3-pybullet"}, sorted(depends)
