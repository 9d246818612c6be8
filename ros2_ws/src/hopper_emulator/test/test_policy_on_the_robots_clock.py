"""policy_node guarding the emulated robot over CAN counts the robot's time, as separate ROS processes.

The stepped emulation's time waits for each command; on a loaded host it runs slower than the
wall's. driver_node publishes that time on /clock and policy_node's watchdog counts it, so busy
cores slow the robot without faulting it; a wall-clock backstop still faults when the robot's
clock itself stops (the driver process paused).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
hopper_msgs = pytest.importorskip("hopper_msgs.msg")

from ament_index_python.packages import get_package_share_directory  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_driver.command_matching import count_applied  # noqa: E402
from hopper_driver.driver_core import DriverConfig  # noqa: E402

BUSY_LOOPS = 3
LOADED_S = 20.0


pytestmark = [pytest.mark.ros, pytest.mark.multiprocess]


def start(argv: list[str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(["ros2", "run", *argv], stdout=open(log, "w"), stderr=subprocess.STDOUT, env=os.environ.copy())


def stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGCONT)
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def spin_until(node, condition, timeout_s: float, processes: dict[str, subprocess.Popen], what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        for name, process in processes.items():
            assert process.poll() is None, f"{name} exited with {process.returncode} while waiting for {what}"
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        rclpy.spin_once(node, timeout_sec=0.02)


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec




class RobotRun:
    """driver_node (emulate:=true) and policy_node with the real robot's parameter file, armed and started."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.node = rclpy.create_node("policy_clock_test")
        self.commands: list = []
        self.joints: list = []
        self.policy_status: list[dict[str, str]] = []
        self.node.create_subscription(hopper_msgs.TorqueCommand, topics.COMMAND, self.commands.append, 100)
        self.node.create_subscription(JointState, topics.JOINT_STATES, self.joints.append, 100)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)
        self.processes: dict[str, subprocess.Popen] = {}

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.policy_status.extend({k.key: k.value for k in s.values} | {"message": s.message}
                                  for s in msg.status if s.name.endswith("policy_node"))

    def call(self, service: str) -> Trigger.Response:
        client = self.node.create_client(Trigger, service)
        assert client.wait_for_service(timeout_sec=30.0), f"{service} not offered"
        future = client.call_async(Trigger.Request())
        spin_until(self.node, future.done, 30.0, self.processes, f"the answer of {service}")
        return future.result()

    def start(self) -> None:
        real = Path(get_package_share_directory("hopper_controller")) / "config" / "policy_node_real.yaml"
        self.processes["policy_node"] = start(["hopper_controller", "policy_node", "--ros-args", "--params-file", str(real),
                                               "-p", "diagnostics_period_s:=0.2"], self.tmp_path / "policy_node.log")
        spin_until(self.node, lambda: self.node.count_subscribers(topics.STATE) >= 1, 60.0, self.processes, "policy_node")
        self.processes["driver_node"] = start(["hopper_driver", "driver_node", "--ros-args", "-p", "emulate:=true",
                                               "-p", "wait_for_subscribers:=1"], self.tmp_path / "driver_node.log")
        spin_until(self.node, lambda: self.policy_status and self.policy_status[-1].get("safety_clock") == "/clock",
                   60.0, self.processes, "policy_node on the emulated robot's /clock")
        arm = self.call(topics.ARM_SERVICE)
        assert arm.success, arm.message
        started = self.call(topics.START_SERVICE)
        assert started.success, started.message

    def close(self) -> str:
        for name in ("driver_node", "policy_node"):
            if name in self.processes:
                stop(self.processes[name])
        self.node.destroy_node()
        return "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in self.tmp_path.glob("*.log"))


def test_busy_cores_slow_the_emulated_robot_without_a_fault(tmp_path: Path, rclpy_context: None) -> None:
    run = RobotRun(tmp_path)
    busy: list[subprocess.Popen] = []
    try:
        run.start()
        first = len(run.commands)
        busy = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(BUSY_LOOPS)]
        t_end = time.monotonic() + LOADED_S
        spin_until(run.node, lambda: time.monotonic() > t_end, LOADED_S + 10.0, run.processes, "the loaded run")
        for p in busy:
            p.kill()
        n = len(run.joints)
        spin_until(run.node, lambda: len(run.joints) >= n + 5 and len(run.policy_status) >= 2, 30.0, run.processes,
                   "states and a report after the load")
        sent = {stamp_ns(m): (m.hip, m.knee) for m in run.commands[first:]}
        efforts = {stamp_ns(m): (m.effort[1], m.effort[2]) for m in run.joints}
        status = run.policy_status[-1]
    finally:
        for p in busy:
            p.kill()
        logs = run.close()
    count = count_applied(sent, efforts, DriverConfig().torque_limit)
    # The robot's time runs slower under the load; what it was commanded, it got.
    assert count.sent >= 100 and count.fraction >= 0.995, f"{count}\n{logs}"
    assert status.get("latched_faults", "0") == "0" and status["mode"] == "running", f"{status}\n{logs}"
    policy_log = (tmp_path / "policy_node.log").read_text().splitlines()
    assert len(policy_log) <= 12, "\n".join(policy_log)  # start-up, clock choice, arm, start: no flood


def test_a_paused_robot_clock_still_trips_the_wall_clock_backstop_once(tmp_path: Path, rclpy_context: None) -> None:
    """SIGSTOP of driver_node stops the emulated robot's clock with it: only the backstop can see it.
    The real robot's parameter file latches the fault: one line naming the cause, torque zero after
    the robot is back, until the operator re-arms."""
    run = RobotRun(tmp_path)
    try:
        run.start()
        spin_until(run.node, lambda: len(run.joints) >= 50, 30.0, run.processes, "50 states")
        run.processes["driver_node"].send_signal(signal.SIGSTOP)
        spin_until(run.node, lambda: run.policy_status and run.policy_status[-1]["mode"] == "fault", 10.0, run.processes,
                   "the backstop's fault")
        status = run.policy_status[-1]
        run.processes["driver_node"].send_signal(signal.SIGCONT)
        resumed = len(run.joints)
        spin_until(run.node, lambda: len(run.joints) >= resumed + 30, 30.0, run.processes, "states after the pause")
        after = run.joints[resumed + 5:]
        latched = run.policy_status[-1]
        rearmed = run.call(topics.ARM_SERVICE)
        restarted = run.call(topics.START_SERVICE)
        policy_log = (tmp_path / "policy_node.log").read_text()  # before the shutdown's own watchdog fault
    finally:
        logs = run.close()
    assert "backstop" in status["message"] and "robot's clock stopped" in status["message"], f"{status}\n{logs}"
    assert latched["mode"] == "fault" and latched["latched_faults"] == "1", f"{latched}\n{logs}"
    assert all(list(m.effort[1:]) == [0.0, 0.0] for m in after), logs
    assert rearmed.success and restarted.success, (rearmed.message, restarted.message)
    faults = [line for line in policy_log.splitlines() if "-> fault" in line]
    assert len(faults) == 1 and "backstop" in faults[0], policy_log  # reported once with its cause
