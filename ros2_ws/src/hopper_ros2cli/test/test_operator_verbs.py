"""An operator drives the running stack through the workspace's `ros2` only:
arming, starting and both e-stops of policy_node, its parameters, the graph, /robot_description.

The stack runs as processes started with `ros2 run`; a peer node in this process only listens
(states and the commands answering them) to check what the robot received.
"""

from __future__ import annotations

import shutil
import subprocess
import threading
import xml.etree.ElementTree as ElementTree

import pytest
import yaml

from hopper_common.testing import Process, ros2_run, wait_until

# The test process's own DDS domain, loopback-only, comes from the harness (hopper_common.testing).
pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]
ROS2 = shutil.which("ros2") or "ros2"
PERIOD_NS = 10_000_000
JOINTS = ("rail", "hip", "knee")


def ros2(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, *args], capture_output=True, text=True, timeout=timeout)


class Listener:
    """Records /hopper/state arrival order and the torque answering each state (by stamp)."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from hopper_msgs.msg import HopperState, TorqueCommand

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node("operator_test_listener")
        self.lock = threading.Lock()
        self.states: list[int] = []
        self.commands: dict[int, tuple[float, float]] = {}
        self.node.create_subscription(HopperState, "/hopper/state", self._on_state, 100)
        self.node.create_subscription(TorqueCommand, "/hopper/command", self._on_command, 100)
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    @staticmethod
    def _ns(msg) -> int:
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec

    def _on_state(self, msg) -> None:
        with self.lock:
            self.states.append(self._ns(msg))

    def _on_command(self, msg) -> None:
        with self.lock:
            self.commands[self._ns(msg)] = (msg.hip, msg.knee)

    def last_state(self) -> int:
        with self.lock:
            return self.states[-1] if self.states else -1

    def torques_after(self, stamp: int) -> list[tuple[int, tuple[float, float]]]:
        with self.lock:
            return sorted((s, c) for s, c in self.commands.items() if s > stamp)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.shutdown()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """sim_node in real time and policy_node as on the robot: autostart off, so nothing moves unarmed."""
    logs = tmp_path_factory.mktemp("stack")
    listener = Listener()
    sim = Process(ros2_run("hopper_sim", "sim_node"), logs / "sim.log")
    policy = Process(ros2_run("hopper_controller", "policy_node", "-p", "autostart:=false"), logs / "policy.log")
    try:
        wait_until(lambda: len(listener.commands) > 10, 60, what="the stack's first commands",
                   alive={"sim_node": sim, "policy_node": policy})
        yield listener
    finally:
        policy.stop()
        sim.stop()
        listener.close()


def call(service: str, values: str | None = None, type_name: str = "std_srvs/srv/Trigger") -> str:
    result = ros2("service", "call", service, type_name, *([values] if values else []))
    assert result.returncode == 0, result.stderr
    assert f"requester: making request: {type_name.replace('/', '.')}_Request(" in result.stdout, result.stdout
    assert "\nresponse:\n" in result.stdout, result.stdout
    return result.stdout


def moving(torques) -> bool:
    return any(abs(hip) + abs(knee) > 1e-6 for _, (hip, knee) in torques)


def run_the_robot(listener: Listener) -> None:
    # Back to the first apex of the paper's x0^1, so each part of the test starts from a hop.
    reply = call("/hopper/reset", "{h: 0.2, phi_h: 1.3, phi_k: 2.3}", "hopper_msgs/srv/ResetState")
    assert "success=True" in reply, reply
    assert "success=True" in call("/hopper/arm"), "arm refused"
    started = listener.last_state()
    assert "success=True" in call("/hopper/start"), "start refused"
    wait_until(lambda: moving(listener.torques_after(started)), 10, what="torque after start")


def assert_stopped_from(listener: Listener, answered_before: int) -> None:
    """Every state after the one in flight when the command returned is answered with zero torque."""
    in_flight = answered_before + PERIOD_NS
    wait_until(lambda: len(listener.torques_after(in_flight)) >= 30, 10, what="answers (the stack stopped answering)")
    after = listener.torques_after(in_flight)
    assert all(hip == 0.0 and knee == 0.0 for _, (hip, knee) in after), after[:5]


def test_service_call_arms_starts_and_estops_the_robot(stack):
    # Unarmed (autostart off): zero torque, as an operator expects on the real robot.
    assert not moving(stack.torques_after(stack.last_state() - 20 * PERIOD_NS))
    run_the_robot(stack)
    reply = call("/hopper/estop/trigger")
    answered_before = stack.last_state()
    assert "std_srvs.srv.Trigger_Response(success=True" in reply, reply
    assert_stopped_from(stack, answered_before)
    assert "success=True" in call("/hopper/estop/reset")


def test_topic_pub_once_estops_the_robot(stack):
    run_the_robot(stack)
    result = ros2("topic", "pub", "--once", "/hopper/estop", "std_msgs/msg/Bool", "{data: true}")
    answered_before = stack.last_state()
    assert result.returncode == 0, result.stderr
    assert result.stdout.splitlines()[:2] == ["publisher: beginning loop", "publishing #1: std_msgs.msg.Bool(data=True)"]
    assert_stopped_from(stack, answered_before)
    assert "success=True" in call("/hopper/estop/reset")


def test_params_of_policy_node(stack):
    result = ros2("param", "get", "/policy_node", "beta")
    assert (result.returncode, result.stdout) == (0, "Double value is: 0.0\n"), result.stderr
    assert ros2("param", "get", "/policy_node", "robot").stdout == "String value is: sim\n"
    listed = ros2("param", "list", "/policy_node").stdout.splitlines()
    assert listed[0] == "/policy_node:" and "  beta" in listed and "  autostart" in listed
    dumped = yaml.safe_load(ros2("param", "dump", "/policy_node").stdout)
    assert dumped["/policy_node"]["ros__parameters"]["autostart"] is False
    # A parameter read once at start-up is declared read-only: a set is refused with rclpy's reason
    # (as the real CLI prints it) instead of succeeding and doing nothing.
    refused = ros2("param", "set", "/hopper_sim", "warning_period_s", "2.5")
    assert refused.returncode == 1 and refused.stderr.startswith("Setting parameter failed") and "read-only" in refused.stderr
    assert ros2("param", "get", "/hopper_sim", "warning_period_s").stdout == "Double value is: 1.0\n"
    missing = ros2("param", "get", "/no_such_node", "beta", "--timeout", "1")
    assert missing.returncode == 1 and "Node not found: /no_such_node" in missing.stderr


def test_graph_listings(stack):
    # The listings wait until discovery settles (no daemon); test_graph_discovery tries them under load.
    nodes = ros2("node", "list").stdout.split()
    assert {"/policy_node", "/hopper_sim"} <= set(nodes)
    assert not any(n.startswith("/_ros2cli") for n in nodes), "the CLI's own node is hidden"
    services = ros2("service", "list", "-t").stdout.splitlines()
    assert "/hopper/estop/trigger [std_srvs/srv/Trigger]" in services
    assert "/hopper/reset [hopper_msgs/srv/ResetState]" in services
    assert ros2("service", "type", "/hopper/arm").stdout == "std_srvs/srv/Trigger\n"
    info = ros2("node", "info", "/policy_node").stdout.splitlines()
    assert info[0] == "/policy_node"
    subscribers = info[info.index("  Subscribers:") + 1:info.index("  Publishers:")]
    assert "    /hopper/state: hopper_msgs/msg/HopperState" in subscribers
    assert "    /hopper/estop: std_msgs/msg/Bool" in subscribers
    assert "    /hopper/start: std_srvs/srv/Trigger" in info


def test_bad_values_are_one_line_errors(stack):
    result = ros2("topic", "pub", "--once", "/hopper/estop", "std_msgs/msg/Bool", "{dta: true}")
    assert result.returncode == 1 and result.stderr.strip().splitlines() == [
        "Failed to populate field: 'Bool' has no field 'dta' (fields: data)"]
    result = ros2("service", "call", "/hopper/arm", "std_srvs/srv/Triger")
    assert result.returncode == 1 and "Traceback" not in result.stderr and "std_srvs/srv/Triger" in result.stderr


def echo_description() -> ElementTree.Element:
    result = ros2("topic", "echo", "/robot_description", "--once", timeout=60)
    assert result.returncode == 0, result.stderr
    urdf = yaml.safe_load(result.stdout.split("\n---\n")[0])["data"]
    return ElementTree.fromstring(urdf)


def test_robot_description_from_sim_node(stack):
    robot = echo_description()
    assert robot.get("name") == "hopper_sim"
    assert tuple(j.get("name") for j in robot.iter("joint")) == JOINTS
    assert robot.find("link[@name='shank']/visual") is not None


def test_robot_description_from_emulated_driver_node(tmp_path, other_domain):
    # other_domain: away from the stack's sim_node, which publishes a /robot_description too
    driver = Process(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true"), tmp_path / "driver.log")
    try:
        robot = echo_description()
    finally:
        driver.stop()
    assert robot.get("name") == "hopper_real"
    assert tuple(j.get("name") for j in robot.iter("joint")) == JOINTS
