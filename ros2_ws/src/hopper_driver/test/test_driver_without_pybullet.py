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

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("hopper_msgs.msg")

BLOCKER = textwrap.dedent(
    """
    import importlib.abc, sys

    class Blocker(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("pybullet", "pybullet_data", "hopper_sim"):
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
    loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("pybullet", "hopper_sim"))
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
    assert "emulate:=true needs the emulated robot's physics (hopper_sim with PyBullet)" in result.stderr
    assert "Traceback" not in result.stderr
