"""policy_node guarding the emulated robot over CAN counts the robot's time, as separate ROS processes.

The stepped emulation's time waits for each command; on a loaded host it runs slower than the
wall's. driver_node publishes that time on /clock and policy_node's watchdog counts it, so busy
cores slow the robot without faulting it; a wall-clock backstop still faults when the robot's
clock itself stops (the driver process paused).
"""

from __future__ import annotations

import signal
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
from hopper_common.testing import Launcher, Process, ros2_run, wait_until  # noqa: E402
from hopper_driver.command_matching import count_applied  # noqa: E402
from hopper_driver.driver_core import DriverConfig  # noqa: E402

BUSY_LOOPS = 3
LOADED_S = 20.0


pytestmark = [pytest.mark.ros, pytest.mark.multiprocess]


def spin_until(node, condition, timeout_s: float, processes: dict[str, Process], what: str) -> None:
    wait_until(condition, timeout_s, lambda t: rclpy.spin_once(node, timeout_sec=t), what, alive=processes)


def stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec




class RobotRun:
    """driver_node (emulate:=true) and policy_node with the real robot's parameter file, armed and started."""

    def __init__(self, launcher: Launcher) -> None:
        self.launcher = launcher
        self.node = rclpy.create_node("policy_clock_test")
        self.commands: list = []
        self.joints: list = []
        self.policy_status: list[dict[str, str]] = []
        self.node.create_subscription(hopper_msgs.TorqueCommand, topics.COMMAND, self.commands.append, 100)
        self.node.create_subscription(JointState, topics.JOINT_STATES, self.joints.append, 100)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)
        self.processes: dict[str, Process] = {}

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
        self.processes["policy_node"] = self.launcher(ros2_run("hopper_controller", "policy_node", "--params-file", str(real),
                                                               "-p", "diagnostics_period_s:=0.2"), "policy_node")
        spin_until(self.node, lambda: self.node.count_subscribers(topics.STATE) >= 1, 60.0, self.processes, "policy_node")
        self.processes["driver_node"] = self.launcher(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true",
                                                               "-p", "wait_for_subscribers:=1"), "driver_node")
        spin_until(self.node, lambda: self.policy_status and self.policy_status[-1].get("safety_clock") == "/clock",
                   60.0, self.processes, "policy_node on the emulated robot's /clock")
        arm = self.call(topics.ARM_SERVICE)
        assert arm.success, arm.message
        started = self.call(topics.START_SERVICE)
        assert started.success, started.message

    def close(self) -> str:
        """Stop both nodes (a paused one is continued first) before the logs are read: they end with the shutdown."""
        for name in ("driver_node", "policy_node"):
            if name in self.processes:
                self.processes[name].stop(timeout=15)
        self.node.destroy_node()
        return "\n".join(f"--- {name}\n{p.output()[-3000:]}" for name, p in self.processes.items())


def test_busy_cores_slow_the_emulated_robot_without_a_fault(processes: Launcher, rclpy_context: None) -> None:
    run = RobotRun(processes)
    busy: list[Process] = []
    try:
        run.start()
        first = len(run.commands)
        busy = [processes([sys.executable, "-c", "while 1: pass"], "busy") for _ in range(BUSY_LOOPS)]
        t_end = time.monotonic() + LOADED_S
        spin_until(run.node, lambda: time.monotonic() > t_end, LOADED_S + 10.0, run.processes, "the loaded run")
        for p in busy:
            p.stop(signal.SIGKILL)
        n = len(run.joints)
        spin_until(run.node, lambda: len(run.joints) >= n + 5 and len(run.policy_status) >= 2, 30.0, run.processes,
                   "states and a report after the load")
        sent = {stamp_ns(m): (m.hip, m.knee) for m in run.commands[first:]}
        efforts = {stamp_ns(m): (m.effort[1], m.effort[2]) for m in run.joints}
        status = run.policy_status[-1]
    finally:
        for p in busy:
            p.stop(signal.SIGKILL)
        logs = run.close()
    count = count_applied(sent, efforts, DriverConfig().torque_limit)
    # The robot's time runs slower under the load; what it was commanded, it got.
    assert count.sent >= 100 and count.fraction >= 0.995, f"{count}\n{logs}"
    assert status.get("latched_faults", "0") == "0" and status["mode"] == "running", f"{status}\n{logs}"
    policy_log = run.processes["policy_node"].output().splitlines()
    assert len(policy_log) <= 12, "\n".join(policy_log)  # start-up, clock choice, arm, start: no flood


def test_a_paused_robot_clock_still_trips_the_wall_clock_backstop_once(processes: Launcher, rclpy_context: None) -> None:
    """SIGSTOP of driver_node stops the emulated robot's clock with it: only the backstop can see it.
    The real robot's parameter file latches the fault: one line naming the cause, torque zero after
    the robot is back, until the operator re-arms."""
    run = RobotRun(processes)
    try:
        run.start()
        spin_until(run.node, lambda: len(run.joints) >= 50, 30.0, run.processes, "50 states")
        run.processes["driver_node"].proc.send_signal(signal.SIGSTOP)
        spin_until(run.node, lambda: run.policy_status and run.policy_status[-1]["mode"] == "fault", 10.0, run.processes,
                   "the backstop's fault")
        status = run.policy_status[-1]
        run.processes["driver_node"].proc.send_signal(signal.SIGCONT)
        resumed = len(run.joints)
        spin_until(run.node, lambda: len(run.joints) >= resumed + 30, 30.0, run.processes, "states after the pause")
        after = run.joints[resumed + 5:]
        latched = run.policy_status[-1]
        rearmed = run.call(topics.ARM_SERVICE)
        restarted = run.call(topics.START_SERVICE)
        policy_log = run.processes["policy_node"].output()  # before the shutdown's own watchdog fault
    finally:
        logs = run.close()
    assert "backstop" in status["message"] and "robot's clock stopped" in status["message"], f"{status}\n{logs}"
    assert latched["mode"] == "fault" and latched["latched_faults"] == "1", f"{latched}\n{logs}"
    assert all(list(m.effort[1:]) == [0.0, 0.0] for m in after), logs
    assert rearmed.success and restarted.success, (rearmed.message, restarted.message)
    faults = [line for line in policy_log.splitlines() if "-> fault" in line]
    assert len(faults) == 1 and "backstop" in faults[0], policy_log  # reported once with its cause
