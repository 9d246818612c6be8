"""What sim_node tells viewers and run summaries, seen from another process: the published URDF with
the enforced limits, /tf and /tf_static from the joint states, and /diagnostics counters that
count every bad command the (throttled) log only samples."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import sys
from pathlib import Path

import pytest

pytest.importorskip("hopper_msgs")
pytest.importorskip("tf2_msgs")
from hopper_common.dds import loopback_only  # noqa: E402

loopback_only(os.environ)  # on the id the test harness claimed

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_common.robot import SIM  # noqa: E402
from hopper_common.run_health import summarize  # noqa: E402
from hopper_common.testing import Launcher, Process, python_module, wait_until  # noqa: E402
from hopper_msgs.msg import HopperState, TorqueCommand  # noqa: E402

RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SIM_STATUS = "hopper_sim: hopper_sim"


@pytest.fixture()
def sim_node(processes: Launcher):
    rclpy.init()
    process = processes(python_module("hopper_sim.sim_node", "--ros-args", "-p", "clock_mode:=realtime",
                                      "-p", "warning_period_s:=1.0"),
                        "sim_node", env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    node = rclpy.create_node(f"probe_{os.getpid()}")
    try:
        yield node, process
    finally:
        node.destroy_node()
        process.stop(timeout=10)
        rclpy.shutdown()


def spin_until(node, condition, timeout_s: float, what: str, process: Process) -> None:
    wait_until(condition, timeout_s, lambda t: rclpy.spin_once(node, timeout_sec=t), what, alive={"sim_node": process})


def stamp_ns(header) -> int:
    return header.stamp.sec * 10**9 + header.stamp.nanosec


def test_tf_carries_the_joint_frames_of_every_state_and_the_urdf_the_real_limits(sim_node, tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    node, process = sim_node
    tf: list[TFMessage] = []
    static: list[TFMessage] = []
    joints: list[JointState] = []
    description: list[String] = []
    node.create_subscription(TFMessage, topics.TF, tf.append, RELIABLE)
    node.create_subscription(TFMessage, topics.TF_STATIC, static.append, LATCHED)
    node.create_subscription(JointState, topics.JOINT_STATES, joints.append, RELIABLE)
    node.create_subscription(String, topics.ROBOT_DESCRIPTION, description.append, LATCHED)
    spin_until(node, lambda: len(joints) > 20 and len(tf) > 20 and static and description, 60.0, "/tf and /joint_states", process)
    tf.clear()
    joints.clear()
    spin_until(node, lambda: len(joints) >= 200, 30.0, "200 joint states", process)
    rclpy.spin_once(node, timeout_sec=0.1)  # the /tf of the last joint state

    by_stamp = {stamp_ns(m.transforms[0].header): m for m in tf}
    matched = [j for j in joints if stamp_ns(j.header) in by_stamp]
    assert len(matched) >= len(joints) - 2  # one /tf per state, at the state rate
    for j in matched:
        frames = {(t.header.frame_id, t.child_frame_id): t.transform for t in by_stamp[stamp_ns(j.header)].transforms}
        assert set(frames) == {("rail_anchor", "base"), ("base", "thigh"), ("thigh", "shank")}
        assert frames[("rail_anchor", "base")].translation.z == j.position[0]  # the rail: h
        assert frames[("thigh", "shank")].translation.z == -SIM.thigh_length
        hip = frames[("base", "thigh")].rotation  # about -y by phi_h
        assert hip.y == pytest.approx(-math.sin(0.5 * j.position[1]), abs=1e-12)
    assert [(t.header.frame_id, t.child_frame_id) for t in static[-1].transforms] == [("world", "rail_anchor")]

    path = tmp_path / "published.urdf"
    path.write_text(description[-1].data)
    model = yourdfpy.URDF.load(str(path), load_meshes=False)
    limits = {j.name: j.limit for j in model.robot.joints}
    assert limits["hip"].effort == limits["knee"].effort == 1.3  # the sim set's max_torque, not 1000
    assert limits["rail"].lower < limits["rail"].upper
    assert process.running()


def test_diagnostics_count_every_stale_command_the_log_only_samples(sim_node):
    node, process = sim_node
    commands = node.create_publisher(TorqueCommand, topics.COMMAND, RELIABLE)
    reports: list[dict[str, str]] = []
    answered = [0]

    def answer_late(msg: HopperState) -> None:  # the previous period's stamp: stale at the simulator
        command = TorqueCommand()
        command.header.stamp.sec, command.header.stamp.nanosec = divmod(stamp_ns(msg.header) - 10_000_000, 10**9)
        commands.publish(command)
        answered[0] += 1

    def on_diagnostics(msg: DiagnosticArray) -> None:
        reports.extend({kv.key: kv.value for kv in s.values} for s in msg.status if s.name == SIM_STATUS)

    node.create_subscription(HopperState, topics.STATE, answer_late, RELIABLE)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, RELIABLE)
    spin_until(node, lambda: answered[0] >= 300, 60.0, "300 states answered", process)
    count = len(reports)
    spin_until(node, lambda: len(reports) > count + 1, 10.0, "two more diagnostics reports", process)
    stale = int(reports[-1].get("commands_stale", "0"))
    assert process.stop(signal.SIGINT, timeout=10) == 0  # SIGKILLed when still running after 10 s
    warned = len(re.findall(r"stale command at", process.output()))
    assert stale >= 250  # nearly every step of the run
    assert 1 <= warned < stale / 10  # the log sampled them, once a second
    health = summarize({SIM_STATUS: reports[-1]})
    assert health.counts["stale commands"] == stale
    assert f"{SIM_STATUS}: {stale} stale commands" in health.warnings
    assert float(reports[-1]["real_time_factor"]) > 0.0


def test_tf2_msgs_is_the_distributions_type_on_the_wire():
    """The workspace's tf2_msgs has the type hash of ROS 2 Jazzy's tf2_msgs/msg/TFMessage (RIHS01, as
    Jazzy's tools report it for /tf), so RViz, tf2 and Foxglove accept its /tf as the standard one."""
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory("tf2_msgs"))
    description = json.loads((share / "msg" / "TFMessage.json").read_text())
    hashes = {h["type_name"]: h["hash_string"] for h in description["type_hashes"]}
    assert hashes["tf2_msgs/msg/TFMessage"] == "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
