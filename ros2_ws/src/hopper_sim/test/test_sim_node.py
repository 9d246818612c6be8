"""sim_node over DDS (another process): rate, lockstep round trip, services, bad commands."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("hopper_msgs")
pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]
import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_common.robot import SIM  # noqa: E402
from hopper_common.state import X0_2  # noqa: E402
from hopper_common.testing import Launcher, Process  # noqa: E402
from hopper_msgs.msg import HopperState, Terrain, TorqueCommand  # noqa: E402
from hopper_msgs.srv import ResetState, SetTerrain  # noqa: E402


def start_node(processes: Launcher, *params: str) -> Process:
    args = [sys.executable, "-m", "hopper_sim.sim_node", "--ros-args"]
    for p in params:
        args += ["-p", p]
    return processes(args, "sim_node", env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))


def stop_node(process: Process) -> str:
    process.stop()
    return process.output()


class Probe:
    def __init__(self) -> None:
        self.node = Node(f"probe_{os.getpid()}")
        self.states: list[tuple[float, HopperState]] = []
        self.joints: list[JointState] = []
        self.clock: list[Clock] = []
        self.answer = None  # callable(state) -> (hip, knee, stamp) or None
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.command_pub = self.node.create_publisher(TorqueCommand, topics.COMMAND, qos)
        self.node.create_subscription(HopperState, topics.STATE, self._on_state, qos)
        self.node.create_subscription(JointState, topics.JOINT_STATES, self.joints.append, qos)
        self.node.create_subscription(Clock, topics.CLOCK, self.clock.append, qos)

    def _on_state(self, msg: HopperState) -> None:
        self.states.append((time.monotonic(), msg))
        if self.answer is not None:
            reply = self.answer(msg)
            if reply is not None:
                self.send(*reply)

    def send(self, hip: float, knee: float, stamp) -> None:
        cmd = TorqueCommand()
        cmd.header.stamp = stamp
        cmd.hip, cmd.knee = hip, knee
        self.command_pub.publish(cmd)

    def spin_until(self, condition, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if condition():
                return True
            rclpy.spin_once(self.node, timeout_sec=0.01)
        return condition()

    def wait_for_node(self) -> None:
        assert self.spin_until(
            lambda: self.node.count_publishers(topics.STATE) > 0 and self.node.count_subscribers(topics.COMMAND) > 0, 20.0
        ), "sim_node not discovered"


@pytest.fixture(scope="module")
def ros():
    rclpy.init()
    yield
    rclpy.shutdown()


def test_realtime_publishes_at_100_hz_and_the_hopper_lands_under_zero_torque(ros, processes):
    process = start_node(processes, "clock_mode:=realtime")
    probe = Probe()
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: len(probe.states) >= 10, 5.0)
        probe.states.clear()
        assert probe.spin_until(lambda: len(probe.states) >= 301, 6.0)
        times = np.array([t for t, _ in probe.states])
        rate = (len(times) - 1) / (times[-1] - times[0])
        assert rate == pytest.approx(100.0, rel=0.01)
        stamps = np.array([m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in probe.states])
        assert np.all(np.diff(stamps) == 10_000_000)
        assert any(m.contact for _, m in probe.states) or probe.states[0][1].h < 0.1
        assert probe.joints and list(probe.joints[-1].name) == ["rail", "hip", "knee"]
        assert probe.clock and probe.clock[-1].clock.sec >= 3
    finally:
        probe.node.destroy_node()
        log = stop_node(process)
    assert "missing command" in log  # the throttled warning names why the torque is zero


def test_lockstep_round_trip_bad_commands_and_services(ros, processes):
    process = start_node(processes, "clock_mode:=lockstep", "lockstep_timeout_s:=0.3", "warning_period_s:=0.0")
    probe = Probe()
    try:
        probe.wait_for_node()
        # Answer every state with a torque: the simulator advances exactly once per answer.
        probe.answer = lambda m: (0.1, -0.2, m.header.stamp)
        assert probe.spin_until(lambda: len(probe.states) >= 60, 10.0)
        probe.answer = None
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in probe.states]
        assert np.all(np.diff(stamps[-50:]) == 10_000_000)
        assert probe.spin_until(lambda: probe.joints and list(probe.joints[-1].effort[1:]) == [0.1, -0.2], 2.0)

        def ns(stamp) -> int:
            return stamp.sec * 10**9 + stamp.nanosec

        def effort_after(hip: float, knee: float, stamp_offset_ns: int = 0) -> tuple[list[float], float]:
            """Answer the newest (unanswered) state; the effort published with the next state."""
            probe.spin_until(lambda: False, 0.05)  # anything answered before is in by now
            current = ns(probe.states[-1][1].header.stamp)
            stamp = probe.states[-1][1].header.stamp
            target = current + stamp_offset_ns
            stamp.sec, stamp.nanosec = divmod(target, 10**9)
            t0 = probe.states[-1][0]  # when the state arrived: the node waits from about then
            probe.send(hip, knee, stamp)
            following = current + 10_000_000
            assert probe.spin_until(lambda: any(ns(j.header.stamp) == following for j in probe.joints), 3.0)
            joint = next(j for j in probe.joints if ns(j.header.stamp) == following)
            return list(joint.effort[1:]), time.monotonic() - t0

        assert effort_after(5.0, -5.0)[0] == [SIM.max_torque, -SIM.max_torque]
        assert effort_after(math.nan, 0.3)[0] == [0.0, 0.0]
        assert effort_after(0.3, math.inf)[0] == [0.0, 0.0]
        effort, waited = effort_after(0.4, 0.4, stamp_offset_ns=-10_000_000)  # stale
        assert effort == [0.0, 0.0] and waited > 0.25  # waited for the timeout

        reset = probe.node.create_client(ResetState, topics.RESET_SERVICE)
        terrain = probe.node.create_client(SetTerrain, topics.SET_TERRAIN_SERVICE)
        assert reset.wait_for_service(timeout_sec=10.0) and terrain.wait_for_service(timeout_sec=10.0)
        request = ResetState.Request()
        request.h, request.h_dot, request.phi_h, request.phi_h_dot, request.phi_k, request.phi_k_dot = X0_2[:6]
        future = reset.call_async(request)
        assert probe.spin_until(future.done, 5.0)
        answer = future.result()
        assert answer.success and answer.state.h == X0_2[0] and answer.state.phi_k == X0_2[4]
        assert probe.spin_until(lambda: probe.states[-1][1].h == X0_2[0], 2.0)
        bad = ResetState.Request()
        bad.h = math.nan
        future = reset.call_async(bad)
        assert probe.spin_until(future.done, 5.0) and not future.result().success
        assert "non-finite" in future.result().message

        t_req = SetTerrain.Request()
        t_req.terrain.floor_height, t_req.terrain.slope = -0.03, 0.2
        future = terrain.call_async(t_req)
        assert probe.spin_until(future.done, 5.0) and future.result().success
        latched: list[Terrain] = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        probe.node.create_subscription(Terrain, topics.TERRAIN, latched.append, qos)  # subscribes late
        assert probe.spin_until(lambda: latched and latched[-1].floor_height == -0.03, 5.0)
        assert latched[-1].slope == pytest.approx(0.2)
    finally:
        probe.node.destroy_node()
        log = stop_node(process)
    for reason in ("clamped", "non-finite", "timeout"):
        assert reason in log, log[-2000:]


def test_wait_for_subscribers_holds_the_clock_until_listeners_are_matched(ros, processes):
    process = start_node(processes, "clock_mode:=realtime", "wait_for_subscribers:=1")
    try:
        time.sleep(0.5)  # the clock must not run while nobody listens (it would be at 50 steps here)
        probe = Probe()
        try:
            probe.wait_for_node()
            assert probe.spin_until(lambda: len(probe.states) >= 5, 10.0)
            first = probe.states[0][1]
            assert first.header.stamp.sec == 0 and first.header.stamp.nanosec == 0
            np.testing.assert_allclose([first.h, first.phi_h, first.phi_k], [0.2, 1.3, 2.3])
        finally:
            probe.node.destroy_node()
    finally:
        log = stop_node(process)
    assert "peers matched: starting the clock" in log


def test_unphysical_resets_and_floors_are_refused_and_the_simulation_goes_on(ros, processes):
    """Once a reset to 1e300 streamed NaN and broke PyBullet for good (a later reset to x0
    fell through the floor), a reset below the floor launched the robot at 800 m/s, a floor at
    1e9 m was accepted."""
    process = start_node(processes, "clock_mode:=realtime")
    probe = Probe()
    try:
        probe.wait_for_node()
        reset = probe.node.create_client(ResetState, topics.RESET_SERVICE)
        terrain = probe.node.create_client(SetTerrain, topics.SET_TERRAIN_SERVICE)
        assert reset.wait_for_service(timeout_sec=10.0) and terrain.wait_for_service(timeout_sec=10.0)

        def call(client, request):
            future = client.call_async(request)
            assert probe.spin_until(future.done, 5.0)
            return future.result()

        def reset_request(x) -> ResetState.Request:
            request = ResetState.Request()
            request.h, request.h_dot, request.phi_h, request.phi_h_dot, request.phi_k, request.phi_k_dot = map(float, x)
            return request

        answer = call(reset, reset_request([1e300, 0.0, 1.3, 0.0, 2.3, 0.0]))
        assert not answer.success and "h = 1e+300 outside [-1, 3]" in answer.message
        answer = call(reset, reset_request([0.1, 0.0, 0.0, 0.0, 0.0, 0.0]))  # straight leg, foot 10 cm deep
        assert not answer.success and "foot 105.0 mm into the floor" in answer.message
        high = SetTerrain.Request()
        high.terrain.floor_height = 1e9
        answer = call(terrain, high)
        assert not answer.success and "off the rail" in answer.message

        assert call(reset, reset_request(X0_2[:6])).success
        probe.states.clear()
        assert probe.spin_until(lambda: len(probe.states) >= 100, 5.0)  # still stepping, 1 s of it
        h = np.array([m.h for _, m in probe.states])
        speeds = np.array([abs(m.h_dot) for _, m in probe.states])
        assert np.all(np.isfinite(h)) and h.min() > 0.0, "the robot fell through the floor"
        assert speeds.max() < 3.0  # a drop from 0.3 m, not a launch
    finally:
        probe.node.destroy_node()
        stop_node(process)


def test_the_moving_floor_sweeps_its_slope_range_on_hopper_terrain_and_a_set_terrain_stops_it(ros, processes):
    """The paper's moving slope: /hopper/terrain follows the floor every step; SetTerrain fixes it again."""
    from hopper_sim.moving_floor import MovingFloor

    floor = MovingFloor(frequency_hz=2.0)  # a sweep per 0.5 s keeps the test short
    process = start_node(processes, "clock_mode:=realtime", "moving_floor_hz:=2.0")
    probe = Probe()
    terrains: list[Terrain] = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.node.create_subscription(Terrain, topics.TERRAIN, terrains.append, qos)
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: len(terrains) >= 80, 10.0), f"{len(terrains)} terrain messages"
        slopes = np.array([t.slope for t in terrains])
        assert slopes.min() == pytest.approx(floor.slope_range[0], abs=0.01)
        assert slopes.max() == pytest.approx(floor.slope_range[1], abs=0.01)
        # Each is the one floor of that slope through the hinge (one definition of a slope).
        for t in terrains[-20:]:
            assert t.floor_height == pytest.approx(floor.pivot_height - floor.pivot_x * math.tan(t.slope), abs=1e-12)
        terrain = probe.node.create_client(SetTerrain, topics.SET_TERRAIN_SERVICE)
        assert terrain.wait_for_service(timeout_sec=10.0)
        request = SetTerrain.Request()
        request.terrain.floor_height, request.terrain.slope = -0.05, 0.1
        future = terrain.call_async(request)
        assert probe.spin_until(future.done, 10.0) and future.result().success
        probe.states.clear()
        assert probe.spin_until(lambda: len(probe.states) >= 30, 5.0)
        fixed = [i for i, t in enumerate(terrains) if (t.floor_height, t.slope) == (-0.05, 0.1)]
        assert fixed and fixed == list(range(fixed[0], len(terrains)))  # the floor stays: nothing moves it again
        assert len(fixed) == 1
    finally:
        probe.node.destroy_node()
        stop_node(process)


def test_floor_height_and_slope_change_at_run_time_by_the_set_terrain_rules(ros, processes):
    """`ros2 param set /hopper_sim floor_height|slope`, as an operator types it: the floor moves at
    once (/hopper/terrain), a floor off the rail or into the robot is refused with the reason, and the
    start-up-only parameters stay read-only."""
    import shutil

    ros2 = shutil.which("ros2")
    if ros2 is None:
        pytest.skip("no ros2 on PATH: source scripts/env.sh")

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([ros2, "param", *args], capture_output=True, text=True, timeout=120)

    process = start_node(processes, "clock_mode:=realtime")
    probe = Probe()
    terrains: list[Terrain] = []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.node.create_subscription(Terrain, topics.TERRAIN, terrains.append, qos)
    try:
        probe.wait_for_node()
        assert probe.spin_until(lambda: bool(terrains), 10.0)
        assert cli("set", "/hopper_sim", "floor_height", "-0.05").returncode == 0
        assert cli("set", "/hopper_sim", "slope", "0.1").returncode == 0
        assert probe.spin_until(lambda: (terrains[-1].floor_height, terrains[-1].slope) == (-0.05, 0.1), 10.0)
        assert cli("get", "/hopper_sim", "floor_height").stdout == "Double value is: -0.05\n"

        off_rail = cli("set", "/hopper_sim", "floor_height", "5.0")
        assert off_rail.returncode == 1 and "floor_height 5 m is off the rail" in off_rail.stderr, off_rail.stderr
        assert "the robot" not in off_rail.stderr
        read_only = cli("set", "/hopper_sim", "friction", "0.3")
        assert read_only.returncode == 1 and "read-only parameter: friction" in read_only.stderr
        probe.states.clear()
        assert probe.spin_until(lambda: len(probe.states) >= 30, 5.0)  # still stepping
        assert (terrains[-1].floor_height, terrains[-1].slope) == (-0.05, 0.1)
        assert cli("get", "/hopper_sim", "floor_height").stdout == "Double value is: -0.05\n"
    finally:
        probe.node.destroy_node()
        stop_node(process)
