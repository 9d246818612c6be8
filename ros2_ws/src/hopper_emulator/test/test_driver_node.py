"""driver_node on the emulated robot with policy_node and the recorder, as separate ROS processes.

What a user relies on: ``ros2 run hopper_driver driver_node`` (emulated robot on a virtual CAN
bus) and ``ros2 run hopper_controller policy_node`` hop for 5 s, and the recorded bag reads like a
simulator bag to the learning code. Needs the built workspace (colcon test); skipped without it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
hopper_msgs = pytest.importorskip("hopper_msgs.msg")
hopper_srvs = pytest.importorskip("hopper_msgs.srv")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_common.rollout_bag import ROLLOUT_TOPIC_TYPES  # noqa: E402
from hopper_common.rosbag2_read import read_bag  # noqa: E402
from hopper_common.state import CONTACT, JOINT_NAMES, H  # noqa: E402
from hopper_common.testing import Process, ros2_run, wait_until  # noqa: E402
from hopper_driver.command_matching import count_applied  # noqa: E402
from hopper_driver.driver_core import DriverConfig  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]


def spin_until(node, condition, timeout_s: float, processes: dict[str, Process], what: str) -> None:
    wait_until(condition, timeout_s, lambda t: rclpy.spin_once(node, timeout_sec=t), what, alive=processes)


@pytest.fixture
def ros_domain():
    """rclpy for one test, on the test process's claimed domain (the harness's plugin set it)."""
    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.mark.parametrize("policy_kind", ["pd_hop", "feedback_net"])  # feedback_net: the bundled policy
def test_policy_hops_the_emulated_robot_through_the_driver(tmp_path: Path, ros_domain: None, policy_kind: str) -> None:
    node = rclpy.create_node("driver_node_test")
    states, joints, diagnostics, commands = [], [], [], []
    node.create_subscription(hopper_msgs.HopperState, topics.STATE, states.append, 100)
    node.create_subscription(hopper_msgs.TorqueCommand, topics.COMMAND, commands.append, 100)
    node.create_subscription(JointState, topics.JOINT_STATES, joints.append, 100)
    node.create_subscription(
        DiagnosticArray, topics.DIAGNOSTICS,
        lambda m: diagnostics.extend(s for s in m.status if s.name.startswith("driver_node")), 10)
    estop = node.create_publisher(Bool, topics.ESTOP, 10)
    bag = tmp_path / "bag"
    processes: dict[str, Process] = {}
    try:
        processes["recorder"] = Process(ros2_run("hopper_controller", "recorder_node", "-p", f"output:={bag}",
                                       "-p", f"topics:=[{topics.STATE},{topics.COMMAND},{topics.JOINT_STATES}]"),
                                      tmp_path / "recorder.log")
        processes["policy_node"] = Process(ros2_run("hopper_controller", "policy_node", "-p", f"policy_kind:={policy_kind}",
                                          "-p", "robot:=real"), tmp_path / "policy_node.log")
        spin_until(node, lambda: node.count_subscribers(topics.STATE) >= 3 and node.count_publishers(topics.COMMAND) >= 1,
                   60.0, processes, "recorder and policy")
        processes["driver_node"] = Process(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true",
                                          "-p", "wait_for_subscribers:=3"), tmp_path / "driver_node.log")
        spin_until(node, lambda: len(commands) >= 1, 60.0, processes, "the policy's first command")
        first = commands[0].header.stamp
        t0 = first.sec + 1e-9 * first.nanosec
        spin_until(node, lambda: states[-1].header.stamp.sec + 1e-9 * states[-1].header.stamp.nanosec - t0 >= 5.0,
                   60.0, processes, "5 s of states")
        hopping = [m for m in states if m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec >= t0]
        levels_while_hopping = [s.level for s in diagnostics]
        stamp_ns = lambda m: m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec  # noqa: E731
        before_estop = stamp_ns(states[-1])
        estop.publish(Bool(data=True))
        spin_until(node, lambda: any("estop" in s.message for s in diagnostics), 10.0, processes, "the e-stop report")
        n = len(joints)
        spin_until(node, lambda: len(joints) >= n + 5, 10.0, processes, "states after the e-stop")
        after_estop = joints[-1]
    finally:
        for name in ("driver_node", "policy_node", "recorder"):
            if name in processes:
                processes[name].stop(timeout=15)
        node.destroy_node()
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-1500:]}" for p in tmp_path.glob("*.log"))

    # The driver kept running (no safe mode) and published what sim_node publishes.
    assert all(level != b"\x02" for level in levels_while_hopping), logs
    assert joints[0].name == list(JOINT_NAMES) and hopping[0].header.frame_id == "world"
    assert list(after_estop.effort[1:]) == [0.0, 0.0]
    x = np.array([[m.h, m.h_dot, m.phi_h, m.phi_h_dot, m.phi_k, m.phi_k_dot, float(m.contact)] for m in hopping])
    assert np.all(np.isfinite(x))
    liftoffs = np.flatnonzero((x[:-1, CONTACT] == 1) & (x[1:, CONTACT] == 0))
    assert len(liftoffs) >= 3, f"{len(liftoffs)} lift-offs in 5 s; h in [{x[:, H].min():.3f}, {x[:, H].max():.3f}]\n{logs}"

    # Every command the policy sent while hopping took effect in the period after its state: the
    # emulated driver once applied about a third of them as zero torque.
    sent = {stamp_ns(m): (m.hip, m.knee) for m in commands if stamp_ns(m) < before_estop}
    efforts = {stamp_ns(m): (m.effort[1], m.effort[2]) for m in joints if stamp_ns(m) <= before_estop}
    count = count_applied(sent, efforts, DriverConfig().torque_limit)
    assert count.sent >= 150 and count.zeroed <= 0.005 * count.sent and count.fraction >= 0.995, f"{count}\n{logs}"

    # The bag has what the learning code pairs up: states, each answered by the command stamped
    # with it. Checked on the raw messages because the first states may go unanswered (below),
    # which read_rollout_bag rejects; hopper_controller's episode_from_bag cuts such a bag.
    contents = read_bag(bag, ROLLOUT_TOPIC_TYPES.keys())
    stamp = lambda m: m.message.header.stamp.sec * 1_000_000_000 + m.message.header.stamp.nanosec  # noqa: E731
    state_stamps = [stamp(m) for m in contents.by_topic(topics.STATE)]
    command_stamps = [stamp(m) for m in contents.by_topic(topics.COMMAND)]
    # The driver publishes 100 states/s here (measured with policy_node and the recorder), but the
    # stepped emulated board slows with a loaded host and the count is no speed test: it is bounded
    # by what the driver published, and the bag holds every state this test saw while hopping.
    assert len(state_stamps) >= 150 and np.all(np.diff(state_stamps) > 0), logs
    seen = {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in hopping}
    assert len(seen - set(state_stamps)) <= 0.02 * len(seen), logs
    assert any(s in set(command_stamps) for s in state_stamps), logs
    assert set(command_stamps) <= set(state_stamps)
    answered = [s in set(command_stamps) for s in state_stamps]
    # wait_for_subscribers counts readers, not whose: states before the policy's reader matched
    # may go unanswered (seen only on a loaded host); after its first answer it answers them all.
    answered = answered[answered.index(True):]
    assert sum(answered) >= 0.98 * len(answered), f"{len(answered) - sum(answered)} states without a command"
    assert all(abs(m.message.hip) <= 0.675 and abs(m.message.knee) <= 0.675 for m in contents.by_topic(topics.COMMAND))


def test_without_answers_the_watchdog_still_zeroes_the_torque_and_a_stale_command_is_refused(
        tmp_path: Path, ros_domain: None) -> None:
    """The stepped emulation holds its clock for the answer to each state, but only for the
    watchdog window: a controller that stops answering (still matched, e.g. hung) gets zero torque
    from the watchdog while states keep coming, and a command answering an old state is refused."""
    node = rclpy.create_node("driver_node_watchdog_test")
    torque = 0.01  # N m: small enough to keep the falling leg inside its limits
    states, joints, diagnostics = [], [], []
    answering = [True]
    command_pub = node.create_publisher(hopper_msgs.TorqueCommand, topics.COMMAND, 10)

    def answer(msg) -> None:
        states.append(msg)
        if answering[0]:
            command_pub.publish(hopper_msgs.TorqueCommand(header=msg.header, hip=torque, knee=torque))

    node.create_subscription(hopper_msgs.HopperState, topics.STATE, answer, 100)
    node.create_subscription(JointState, topics.JOINT_STATES, joints.append, 100)
    node.create_subscription(
        DiagnosticArray, topics.DIAGNOSTICS,
        lambda m: diagnostics.extend({k.key: k.value for k in s.values} | {"message": s.message}
                                     for s in m.status if s.name.startswith("driver_node")), 10)
    processes: dict[str, Process] = {}
    applied = lambda m: abs(m.effort[1] - torque) < 1e-6 and abs(m.effort[2] - torque) < 1e-6  # noqa: E731
    try:
        processes["driver_node"] = Process(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true",
                                          "-p", "wait_for_subscribers:=1", "-p", "diagnostics_period_s:=0.2"),
                                         tmp_path / "driver_node.log")
        spin_until(node, lambda: sum(map(applied, joints)) >= 20, 60.0, processes, "20 states with the torque applied")
        answering[0] = False
        silent_from = len(joints)
        spin_until(node, lambda: len(joints) >= silent_from + 20, 20.0, processes, "20 states without answers")
        unanswered = joints[silent_from:]
        spin_until(node, lambda: any("watchdog" in d["message"] for d in diagnostics), 10.0, processes,
                   "the watchdog report")
        old = states[-10].header  # 10 periods old: beyond the 3-period watchdog window
        command_pub.publish(hopper_msgs.TorqueCommand(header=old, hip=torque, knee=torque))
        refused_from = len(joints)
        spin_until(node, lambda: any(int(d["stale_commands"]) >= 1 for d in diagnostics), 10.0, processes,
                   "the stale command's count")
        spin_until(node, lambda: len(joints) >= refused_from + 5, 10.0, processes, "states after the stale command")
        after_stale = joints[refused_from:]
        answering[0] = True
        answered_from = len(joints)
        spin_until(node, lambda: any(map(applied, joints[answered_from:])), 10.0, processes, "the torque again")
    finally:
        if "driver_node" in processes:
            processes["driver_node"].stop(timeout=15)
        node.destroy_node()
    # After the last applied command its torque holds for the watchdog window, then zero.
    assert all(list(m.effort[1:]) == [0.0, 0.0] for m in unanswered[4:]), [list(m.effort) for m in unanswered]
    assert all(list(m.effort[1:]) == [0.0, 0.0] for m in after_stale)


def test_the_emulated_robot_has_the_simulators_terrain_topic_and_service(tmp_path: Path, ros_domain: None) -> None:
    """emulate:=true with the moving floor: /hopper/terrain follows it (latched, before each state it
    shaped); /hopper/set_terrain refuses a floor that buries the robot and fixes an acceptable one."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    node = rclpy.create_node("driver_node_terrain_test")
    terrains, states = [], []
    latched = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(hopper_msgs.Terrain, topics.TERRAIN, terrains.append, latched)
    node.create_subscription(hopper_msgs.HopperState, topics.STATE, states.append, 100)
    client = node.create_client(hopper_srvs.SetTerrain, topics.SET_TERRAIN_SERVICE)
    processes: dict[str, Process] = {}

    def call(height: float, slope: float):
        request = hopper_srvs.SetTerrain.Request()
        request.terrain.floor_height, request.terrain.slope = height, slope
        future = client.call_async(request)
        spin_until(node, future.done, 10.0, processes, "the set_terrain answer")
        return future.result()

    try:
        processes["driver_node"] = Process(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true",
                                          "-p", "emulator_moving_floor_hz:=2.0", "-p", "wait_for_subscribers:=1"),
                                         tmp_path / "driver_node.log")
        spin_until(node, lambda: len(terrains) >= 30 and client.service_is_ready(), 60.0, processes, "the moving floor")
        assert len({t.slope for t in terrains}) >= 25  # a new floor nearly every period
        refused = call(0.19, 0.0)
        assert not refused.success and "bury" in refused.message
        accepted = call(-0.03, 0.2)
        assert accepted.success, accepted.message
        count, base = len(terrains), len(states)
        spin_until(node, lambda: len(states) >= base + 40, 20.0, processes, "states on the fixed floor")
        assert len(terrains) <= count + 1 and (terrains[-1].floor_height, terrains[-1].slope) == (-0.03, 0.2)
    finally:
        if "driver_node" in processes:
            processes["driver_node"].stop(timeout=15)
        node.destroy_node()


def test_the_hold_posture_service_holds_the_joints_and_releases_them(tmp_path: Path, ros_domain: None) -> None:
    """/hopper/driver/hold_posture (std_srvs/SetBool) from another process: true holds the joints at
    hold_angles (the diagnostics say so, the motors carry the hold's torque), false releases them to
    the watchdog's zero torque (no policy runs here)."""
    from std_srvs.srv import SetBool

    node = rclpy.create_node("driver_node_hold_test")
    joints, diagnostics = [], []
    node.create_subscription(JointState, topics.JOINT_STATES, joints.append, 100)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, lambda m: diagnostics.extend(m.status), 10)
    client = node.create_client(SetBool, topics.DRIVER_HOLD_SERVICE)
    processes: dict[str, Process] = {}

    def call(hold: bool):
        future = client.call_async(SetBool.Request(data=hold))
        spin_until(node, future.done, 10.0, processes, "the hold_posture answer")
        return future.result()

    try:
        processes["driver_node"] = Process(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true",
                                          "-p", "hold_angles:=[1.0, 1.8]", "-p", "diagnostics_period_s:=0.1"),
                                         tmp_path / "driver_node.log")
        spin_until(node, lambda: client.service_is_ready() and len(joints) >= 20, 60.0, processes, "the driver")
        answer = call(True)
        assert answer.success and answer.message == "holding hip 1.000 rad, knee 1.800 rad"
        count = len(joints)
        spin_until(node, lambda: len(joints) >= count + 30 and "holding" in diagnostics[-1].message, 20.0, processes,
                   "states while holding")
        efforts = np.array([m.effort[1:] for m in joints[count + 5:]])
        assert np.all(np.abs(efforts) <= 0.3 + 1e-6) and np.abs(efforts).max() > 0.01
        answer = call(False)
        assert answer.success and answer.message == "released: zero torque until a command"
        count = len(joints)
        spin_until(node, lambda: len(joints) >= count + 10 and "watchdog" in diagnostics[-1].message, 20.0, processes,
                   "states after the release")
        assert all(list(m.effort[1:]) == [0.0, 0.0] for m in joints[count + 2:])
    finally:
        if "driver_node" in processes:
            processes["driver_node"].stop(timeout=15)
        node.destroy_node()
