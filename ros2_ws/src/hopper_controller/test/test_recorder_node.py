"""The recorder as a process: every message at 100 Hz on all stack topics lands in the bag; SIGINT
and SIGTERM leave a complete bag, SIGKILL one that reads back up to its last chunk."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import cli_command, node_command

from hopper_common import topics
from hopper_common.bag.read import read_bag
from hopper_common.testing import wait_until

pytestmark = [pytest.mark.ros, pytest.mark.multiprocess]

RATE_HZ = 100.0


class StackPublisher:
    """Publishes numbered messages on every stack topic, like sim_node + policy_node do."""

    def __init__(self) -> None:
        from builtin_interfaces.msg import Time
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.node import Node
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Bool, String

        from hopper_msgs.msg import HopperState, PolicyOutput, Terrain, TorqueCommand

        self.node = Node(f"stack_publisher_{time.monotonic_ns()}")
        self.Time, self.String = Time, String
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        n = self.node
        self.pubs = {
            topics.STATE: n.create_publisher(HopperState, topics.STATE, 10),
            topics.COMMAND: n.create_publisher(TorqueCommand, topics.COMMAND, 10),
            topics.POLICY_OUTPUT: n.create_publisher(PolicyOutput, topics.POLICY_OUTPUT, 10),
            topics.JOINT_STATES: n.create_publisher(JointState, topics.JOINT_STATES, 10),
            topics.CLOCK: n.create_publisher(Clock, topics.CLOCK, best_effort),
            topics.DIAGNOSTICS: n.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10),
            topics.ESTOP: n.create_publisher(Bool, topics.ESTOP, 10),
        }
        self.terrain_pub = n.create_publisher(Terrain, topics.TERRAIN, latched)
        self.terrain_pub.publish(Terrain(floor_height=-0.05, slope=0.0))  # before the recorder exists
        self.factories = {
            topics.STATE: lambda i, t: HopperState(header=self._header(t), h=float(i)),
            topics.COMMAND: lambda i, t: TorqueCommand(header=self._header(t), hip=float(i)),
            topics.POLICY_OUTPUT: lambda i, t: PolicyOutput(header=self._header(t), k=np.array([float(i), 0.0]),
                                                            policy="test"),
            topics.JOINT_STATES: lambda i, t: JointState(header=self._header(t), name=["rail", "hip", "knee"],
                                                         position=[float(i), 0.0, 0.0]),
            topics.CLOCK: lambda i, t: Clock(clock=self._time(t)),
            topics.DIAGNOSTICS: lambda i, t: DiagnosticArray(header=self._header(t),
                                                             status=[DiagnosticStatus(name=str(i))]),
            topics.ESTOP: lambda i, t: Bool(data=bool(i % 2)),
        }
        self.sent = 0

    def _time(self, t_ns: int):
        sec, nsec = divmod(t_ns, 1_000_000_000)
        return self.Time(sec=sec, nanosec=nsec)

    def _header(self, t_ns: int):
        from std_msgs.msg import Header

        return Header(stamp=self._time(t_ns))

    def wait_for_recorder(self, recorder, timeout: float = 30.0) -> None:
        """Until both sides matched: our publishers see the recorder, the recorder logged ours."""
        everything = [*self.pubs.values(), self.terrain_pub]
        wait_until(lambda: all(p.get_subscription_count() > 0 for p in everything)
                   and all(f"matched {t}: 1 publisher" in recorder.output() for t in [*self.pubs, topics.TERRAIN]),
                   timeout, what="the recorder's subscriptions")

    def publish(self, seconds: float, stop_at: float | None = None) -> int:
        """Publish at 100 Hz on every topic; returns how many rounds were sent."""
        period = 1.0 / RATE_HZ
        next_t = time.monotonic()
        end = next_t + seconds
        while time.monotonic() < end:
            i = self.sent
            for topic, pub in self.pubs.items():
                pub.publish(self.factories[topic](i, 1_000_000_000 + i * 10_000_000))
            self.sent += 1
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        return self.sent

    def wait_acked(self, timeout: float = 5.0) -> None:
        """Until every subscriber has acknowledged every message (best effort: returns at once)."""
        from rclpy.duration import Duration

        for topic, pub in self.pubs.items():
            assert pub.wait_for_all_acked(Duration(seconds=timeout)), topic

    def close(self) -> None:
        self.node.destroy_node()


@pytest.fixture
def stack(rclpy_context):
    p = StackPublisher()
    yield p
    p.close()


def sequence(bag, topic: str) -> list[float]:
    extract = {
        topics.STATE: lambda m: m.h,
        topics.COMMAND: lambda m: m.hip,
        topics.POLICY_OUTPUT: lambda m: m.k[0],
        topics.JOINT_STATES: lambda m: m.position[0],
        topics.CLOCK: lambda m: (m.clock.sec * 1_000_000_000 + m.clock.nanosec - 1_000_000_000) // 10_000_000,
        topics.DIAGNOSTICS: lambda m: float(m.status[0].name),
        topics.ESTOP: lambda m: None,
    }[topic]
    return [extract(m.message) for m in bag.by_topic(topic)]


@pytest.mark.parametrize("stop_signal", [signal.SIGINT, signal.SIGTERM])
def test_nothing_dropped_at_100_hz_and_a_clean_stop_closes_the_bag(stack, processes, tmp_path: Path, stop_signal):
    out = tmp_path / "bag"
    seconds = 3.0 if stop_signal == signal.SIGINT else 1.0
    rec = processes(node_command("recorder_node", "-p", f"output:={out}"), "recorder")
    stack.wait_for_recorder(rec)
    rounds = stack.publish(seconds)
    stack.wait_acked()
    assert rec.stop(stop_signal) == 0, rec.output()
    assert (out / "metadata.yaml").is_file()
    bag = read_bag(out)
    assert not bag.recovered, bag.warnings
    assert rounds >= 0.9 * seconds * RATE_HZ
    for topic in stack.pubs:
        got = sequence(bag, topic)
        assert len(got) == rounds, (topic, len(got), rounds)
        if topic != topics.ESTOP:
            assert got == list(range(rounds)), topic
    assert [m.message.floor_height for m in bag.by_topic(topics.TERRAIN)] == [-0.05]  # latched, sent before
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in bag.metadata["topics_with_message_count"]}
    assert counts[topics.STATE] == rounds
    assert f"{topics.STATE}: {rounds}" in rec.output()


def test_after_sigkill_all_but_the_last_chunk_reads_back(stack, processes, tmp_path: Path):
    out = tmp_path / "bag"
    rec = processes(cli_command("record_cli", "-o", str(out)), "recorder")
    stack.wait_for_recorder(rec)
    rounds = stack.publish(2.5)
    rec.proc.send_signal(signal.SIGKILL)  # while the stream is still on
    rec.proc.wait(10)
    assert not (out / "metadata.yaml").exists()
    bag = read_bag(out)
    assert bag.recovered and any("metadata.yaml is missing" in w for w in bag.warnings)
    for topic in (topics.STATE, topics.COMMAND, topics.POLICY_OUTPUT, topics.JOINT_STATES):
        got = sequence(bag, topic)
        assert got == list(range(len(got))), topic  # a gap-free prefix
        # At most the open chunk is lost: 1 s of data plus what was in flight.
        assert len(got) >= rounds - 1.3 * RATE_HZ, (topic, len(got), rounds)


def test_record_cli_topic_selection_and_all(stack, processes, tmp_path: Path):
    from rclpy.qos import DurabilityPolicy, QoSProfile

    custom = stack.node.create_publisher(stack.String, "/custom/latched",
                                         QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    custom.publish(stack.String(data="hello"))
    chosen = processes(cli_command("record_cli", "-o", str(tmp_path / "chosen"), topics.STATE, "/custom/latched"),
                       "chosen")
    everything = processes(cli_command("record_cli", "-o", str(tmp_path / "all"), "-a"), "all")
    wait_until(lambda: stack.pubs[topics.STATE].get_subscription_count() >= 2
               and custom.get_subscription_count() >= 2
               and stack.pubs[topics.COMMAND].get_subscription_count() >= 1, 30.0, what="both recorders")
    rounds = stack.publish(0.5)
    stack.wait_acked()
    assert chosen.stop(signal.SIGTERM) == 0 and everything.stop(signal.SIGINT) == 0
    bag = read_bag(tmp_path / "chosen")
    assert set(bag.topics) == {topics.STATE, "/custom/latched"}
    assert len(bag.by_topic(topics.STATE)) == rounds
    assert [m.message.data for m in bag.by_topic("/custom/latched")] == ["hello"]
    bag = read_bag(tmp_path / "all")
    assert {topics.COMMAND, "/custom/latched", topics.TERRAIN} <= set(bag.topics)
    assert [m.message.data for m in bag.by_topic("/custom/latched")] == ["hello"]


def test_record_cli_refuses_an_existing_bag(tmp_path: Path):
    import subprocess

    (tmp_path / "bag").mkdir()
    proc = subprocess.run(cli_command("record_cli", "-o", str(tmp_path / "bag")), capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "exists already" in proc.stderr




def test_record_cli_onto_a_full_disk_is_one_line_and_exit_2_and_keeps_the_chunks(stack, processes, small_disk: Path):
    (small_disk / "filler").write_bytes(b"\0" * (1024 * 1024 - 160 * 1024))  # ~160 KiB left: about 2 s of the stack
    out = small_disk / "bag"
    rec = processes(cli_command("record_cli", "-o", str(out), "--chunk-duration", "0.2"), "recorder")
    stack.wait_for_recorder(rec)
    deadline = time.monotonic() + 60
    while rec.proc.poll() is None and time.monotonic() < deadline:
        stack.publish(0.2)
    assert rec.proc.wait(10) == 2, rec.output()[-3000:]
    output = rec.output()
    assert "Traceback" not in output, output[-3000:]
    (line,) = [x for x in output.splitlines() if x.startswith("recorder_node: ")]
    assert f"{out}: cannot write (No space left on device) after " in line and "stay readable" in line, line
    kept = int(line.split("; the ")[1].split(" messages")[0])
    bag = read_bag(out)
    assert bag.recovered and kept > 0 and len(bag.messages) >= kept
    got = sequence(bag, topics.STATE)
    assert got == list(range(len(got)))  # a gap-free prefix of what was sent


def test_record_cli_with_a_bad_ros_argument_is_one_line_and_exit_2(tmp_path: Path):
    import subprocess

    proc = subprocess.run(cli_command("record_cli", "-o", str(tmp_path / "bag"), "--ros-args", "-p", "noequals"),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "recorder_node: cannot start: ROS argument -p 'noequals': expected NAME:=VALUE (e.g. -p rate_hz:=100.0)"]
    assert not (tmp_path / "bag").exists()
