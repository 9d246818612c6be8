"""The workspace's `ros2` command, driven as a user drives it: as a subprocess on PATH."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

ROS2 = shutil.which("ros2") or "ros2"
pytestmark = pytest.mark.ros

PUBLISHER = textwrap.dedent(
    """
    import rclpy, time
    from hopper_msgs.msg import HopperState
    rclpy.init()
    node = rclpy.create_node("state_publisher")
    pub = node.create_publisher(HopperState, "/hopper/state", 10)
    msg = HopperState(h=0.25, phi_h=1.3, phi_k=2.3, contact=True, foot_force=2.5)
    end = time.monotonic() + 60
    next_t = time.monotonic()
    while rclpy.ok() and time.monotonic() < end:  # SIGTERM shuts rclpy down: leave quietly
        next_t += 0.02  # 50 Hz
        try:
            pub.publish(msg)
        except Exception:  # the context went away between ok() and publish
            break
        time.sleep(max(0.0, next_t - time.monotonic()))
    """
)


@pytest.fixture()
def ros_env():
    """The test process's environment (loopback-only on its claimed domain: hopper_common.testing)."""
    return os.environ.copy()


@pytest.fixture()
def demo_prefix(tmp_path: Path, ros_env):
    """A tiny installed package whose executable reports its parameters and remappings."""
    (tmp_path / "share/ament_index/resource_index/packages").mkdir(parents=True)
    (tmp_path / "share/ament_index/resource_index/packages/demo_pkg").touch()
    lib = tmp_path / "lib/demo_pkg"
    lib.mkdir(parents=True)
    exe = lib / "param_echo"
    exe.write_text(f"#!{sys.executable}\n" + textwrap.dedent(
        """
        import sys, rclpy
        from std_msgs.msg import String
        rclpy.init(args=sys.argv)
        node = rclpy.create_node("param_echo")
        node.declare_parameter("greeting", "default")
        node.declare_parameter("rate", 1.0)
        pub = node.create_publisher(String, "chatter", 1)
        print(node.get_parameter("greeting").value, node.get_parameter("rate").value, pub.topic_name,
              [a for a in rclpy.utilities.remove_ros_args(sys.argv)[1:]])
        rclpy.shutdown()
        """
    ))
    exe.chmod(0o755)
    (lib / "not_executable.txt").write_text("data")
    ros_env["AMENT_PREFIX_PATH"] = f"{tmp_path}{os.pathsep}{ros_env['AMENT_PREFIX_PATH']}"
    return tmp_path, ros_env


def ros2(*args: str, env, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, *args], env=env, capture_output=True, text=True, timeout=timeout)


def test_pkg_list_and_executables(demo_prefix):
    prefix, env = demo_prefix
    assert "demo_pkg" in ros2("pkg", "list", env=env).stdout.split()
    assert ros2("pkg", "executables", "demo_pkg", env=env).stdout == "demo_pkg param_echo\n"
    everything = ros2("pkg", "executables", env=env).stdout.splitlines()
    assert "demo_pkg param_echo" in everything and "hopper_ros2cli ros2" in everything
    assert ros2("pkg", "prefix", "demo_pkg", env=env).stdout.strip() == str(prefix)


def test_run_applies_ros_args_parameters_params_file_and_remaps(demo_prefix, tmp_path):
    _, env = demo_prefix
    result = ros2("run", "demo_pkg", "param_echo", "extra", "--ros-args", "-p", "greeting:=hello",
                  "-r", "chatter:=/renamed", env=env)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[:3] == ["hello", "1.0", "/renamed"] and "'extra'" in result.stdout
    params = tmp_path / "params.yaml"
    params.write_text("param_echo:\n  ros__parameters:\n    greeting: from_file\n    rate: 100.0\n")
    result = ros2("run", "demo_pkg", "param_echo", "--ros-args", "--params-file", str(params), env=env)
    assert result.stdout.split()[:3] == ["from_file", "100.0", "/chatter"], result.stderr


def test_run_reports_unknown_package_and_executable(demo_prefix):
    _, env = demo_prefix
    result = ros2("run", "no_such_pkg", "x", env=env)
    assert result.returncode == 1 and "Package 'no_such_pkg' not found" in result.stderr
    result = ros2("run", "demo_pkg", "not_executable.txt", env=env)
    assert result.returncode == 1 and "No executable found" in result.stderr


def test_interface_show_expands_nested_types(ros_env):
    result = ros2("interface", "show", "hopper_msgs/msg/PolicyOutput", env=ros_env)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert "std_msgs/Header header" in lines
    assert "\tbuiltin_interfaces/Time stamp" in lines and "\t\tuint32 nanosec" in lines
    assert any(line.startswith("float64[14] gains") for line in lines)
    service = ros2("interface", "show", "hopper_msgs/srv/ResetState", env=ros_env).stdout.splitlines()
    assert "---" in service and any(line.startswith("\tfloat64 foot_force") for line in service)
    assert "hopper_msgs/msg/HopperState" in ros2("interface", "list", env=ros_env).stdout.split()
    missing = ros2("interface", "show", "hopper_msgs/msg/Nope", env=ros_env)
    assert missing.returncode == 1 and "Nope" in missing.stderr


def test_unknown_verb_says_what_exists(ros_env):
    result = ros2("launch", "x", env=ros_env)
    assert result.returncode == 2
    assert "minimal ros2" in result.stderr and "run, pkg, interface, topic" in result.stderr


@pytest.mark.multiprocess
def test_topic_list_echo_once_and_hz_see_another_process(ros_env, processes):
    publisher = processes([sys.executable, "-c", PUBLISHER], "publisher", env=ros_env)
    try:
        echo = ros2("topic", "echo", "/hopper/state", "--once", env=ros_env)
        assert echo.returncode == 0, echo.stderr
        document = yaml.safe_load(echo.stdout.split("---")[0])
        assert document["h"] == 0.25 and document["contact"] is True and document["foot_force"] == 2.5
        assert set(document["header"]) == {"stamp", "frame_id"}

        listing = ros2("topic", "list", "-t", "--spin-time", "5", env=ros_env).stdout.splitlines()
        assert "/hopper/state [hopper_msgs/msg/HopperState]" in listing

        hz = subprocess.Popen([ROS2, "topic", "hz", "/hopper/state"], env=ros_env, stdout=subprocess.PIPE, text=True)
        rates = []
        deadline = time.monotonic() + 30
        while len(rates) < 3 and time.monotonic() < deadline:
            line = hz.stdout.readline()
            if line.startswith("average rate:"):
                rates.append(float(line.split(":")[1]))
        hz.send_signal(signal.SIGINT)
        assert hz.wait(timeout=10) == 0
        assert rates and 40.0 < rates[-1] < 60.0, rates
    finally:
        publisher.stop(signal.SIGTERM)


SILENT_SERVICE = textwrap.dedent(
    """
    import rclpy, time
    from std_srvs.srv import Trigger
    rclpy.init()
    node = rclpy.create_node("silent_server")
    node.create_service(Trigger, "/silent", lambda request, response: time.sleep(600) or response)
    rclpy.spin(node)
    """
)


@pytest.mark.multiprocess
def test_ctrl_c_ends_a_verb_with_exit_0_wherever_it_lands(ros_env, processes):
    """Ctrl-C at any moment of a spinning verb: `topic hz` interrupted right after its reports, and
    a `service call` whose server never answers (before, rclpy's own handler shut the context down
    under spin_once and the verb died with a traceback and exit 1)."""
    publisher = processes([sys.executable, "-c", PUBLISHER], "publisher", env=ros_env)
    server = processes([sys.executable, "-c", SILENT_SERVICE], "silent_server", env=ros_env)
    try:
        for delay in (0.0, 0.013, 0.027, 0.041):  # into different phases of the 50 ms spin
            hz = subprocess.Popen([ROS2, "topic", "hz", "/hopper/state"], env=ros_env, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
            line = ""
            deadline = time.monotonic() + 30
            while not line.startswith(("average rate:", "no new messages")) and time.monotonic() < deadline:
                line = hz.stdout.readline()
            time.sleep(delay)
            hz.send_signal(signal.SIGINT)
            assert hz.wait(timeout=10) == 0, hz.stderr.read()
            assert "Traceback" not in hz.stderr.read()
        call = subprocess.Popen([ROS2, "service", "call", "/silent", "std_srvs/srv/Trigger"], env=ros_env,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 30
        line = ""
        while not line.startswith("requester: making request") and time.monotonic() < deadline:
            line = call.stdout.readline()
        assert line.startswith("requester: making request")
        time.sleep(0.5)  # the request is out; the answer never comes
        call.send_signal(signal.SIGINT)
        assert call.wait(timeout=10) == 0, call.stderr.read()
    finally:
        server.stop(signal.SIGKILL)  # its callback sleeps: no signal handler runs before it returns
        publisher.stop(signal.SIGTERM)


def test_defers_to_a_real_ros2cli_on_path(tmp_path, ros_env):
    real = tmp_path / "bin" / "ros2"
    real.parent.mkdir()
    real.write_text("#!/bin/sh\necho real-ros2cli \"$@\"\n")
    real.chmod(0o755)
    ros_env["PATH"] = f"{os.path.dirname(ROS2)}{os.pathsep}{real.parent}{os.pathsep}{ros_env['PATH']}"
    assert ros2("topic", "list", env=ros_env).stdout == "real-ros2cli topic list\n"


@pytest.mark.multiprocess
def test_bag_record_then_info(ros_env, tmp_path, processes):
    publisher = processes([sys.executable, "-c", PUBLISHER], "publisher", env=ros_env)
    bag = tmp_path / "bag"
    try:
        recorder = subprocess.Popen([ROS2, "bag", "record", "-o", str(bag), "/hopper/state"], env=ros_env,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:  # the recorder says when it sees the publisher
            line = recorder.stdout.readline()
            if "matched /hopper/state" in line:
                break
        time.sleep(1.0)  # record about 50 messages at 50 Hz
        recorder.send_signal(signal.SIGINT)
        assert recorder.wait(timeout=20) == 0
    finally:
        publisher.stop(signal.SIGTERM)
    info = ros2("bag", "info", str(bag), env=ros_env)
    assert info.returncode == 0, info.stderr
    topic_line = next(line for line in info.stdout.splitlines() if "Topic: /hopper/state" in line)
    assert "Type: hopper_msgs/msg/HopperState" in topic_line
    assert int(topic_line.split("Count:")[1].split("|")[0]) >= 25
    missing = ros2("bag", "info", str(tmp_path / "nothing"), env=ros_env)
    assert missing.returncode == 2 and missing.stderr.strip().endswith("nothing: no such bag")
