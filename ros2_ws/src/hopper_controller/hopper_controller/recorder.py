"""Bag recording core: which topics, with which type and QoS, into a rosbag2 MCAP bag.

Pure Python (no rclpy): recorder_node hands over the raw CDR bytes of each message and the
receive time; :class:`BagRecorder` writes them through ``hopper_common.bag.write.BagWriter``
(rosbag2 metadata v9 + MCAP, readable by ``ros2 bag`` on a full ROS 2 install).

Kill safety: BagWriter closes and flushes a chunk every ``chunk_duration_s`` of message time;
:meth:`BagRecorder.flush_if_due` also flushes by wall time when messages stop coming, so a
SIGKILLed recorder loses at most the last ``chunk_duration_s`` of data. :meth:`close` (on SIGINT
or SIGTERM) writes the MCAP summary and metadata.yaml.
"""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

from hopper_common import topics
from hopper_common.bag.read import BagError
from hopper_common.bag.rollout import (
    HOPPER_STATE_TYPE,
    POLICY_OUTPUT_TYPE,
    TERRAIN_TYPE,
    TORQUE_COMMAND_TYPE,
    hopper_typestore,
)
from hopper_common.bag.write import BagWriter, make_qos
from hopper_common.run_lock import RunLock, live_holder


@dataclass(frozen=True)
class TopicSpec:
    """What to subscribe with: type and the QoS the stack's publisher offers."""

    type_name: str
    reliability: str = "reliable"  # reliable | best_effort
    durability: str = "volatile"  # volatile | transient_local
    depth: int = 100

    def qos(self) -> object:
        """The rosbags Qos stored in metadata.yaml (offered_qos_profiles)."""
        return make_qos(reliability=self.reliability, durability=self.durability, depth=self.depth)


# The stack's topics and how they are published (hopper_common.topics documents the same).
STACK_TOPICS: Mapping[str, TopicSpec] = {
    topics.STATE: TopicSpec(HOPPER_STATE_TYPE),
    topics.EMULATOR_TRUE_STATE: TopicSpec(HOPPER_STATE_TYPE),
    topics.COMMAND: TopicSpec(TORQUE_COMMAND_TYPE),
    topics.POLICY_OUTPUT: TopicSpec(POLICY_OUTPUT_TYPE),
    topics.JOINT_STATES: TopicSpec("sensor_msgs/msg/JointState"),
    topics.TERRAIN: TopicSpec(TERRAIN_TYPE, durability="transient_local", depth=1),
    # Clocks are often best effort; a best-effort subscription also takes a reliable publisher.
    topics.CLOCK: TopicSpec("rosgraph_msgs/msg/Clock", reliability="best_effort"),
    topics.DIAGNOSTICS: TopicSpec("diagnostic_msgs/msg/DiagnosticArray"),
    topics.ESTOP: TopicSpec("std_msgs/msg/Bool"),
    # The URDF (latched): a bag then carries the robot it was recorded on (hopper_viz bag_view draws it).
    topics.ROBOT_DESCRIPTION: TopicSpec("std_msgs/msg/String", durability="transient_local", depth=1),
}


def default_bag_name(now: _dt.datetime | None = None) -> str:
    """``rosbag2_YYYY_MM_DD-HH_MM_SS``, the name ``ros2 bag record`` picks."""
    now = now or _dt.datetime.now()
    return now.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def spec_for(topic: str, discovered_type: str | None = None) -> TopicSpec | None:
    """The spec for ``topic``: the stack's, else one from the type seen on the graph."""
    if topic in STACK_TOPICS:
        return STACK_TOPICS[topic]
    if discovered_type:
        return TopicSpec(discovered_type)
    return None


class BagRecorder:
    """Writes received messages to a bag, declaring each topic at its first message."""

    def __init__(self, path: str | os.PathLike[str], *, chunk_duration_s: float = 1.0,
                 msg_dir: str | os.PathLike[str] | None = None) -> None:
        if not chunk_duration_s > 0:
            raise BagError(f"chunk_duration_s must be positive, got {chunk_duration_s}")
        self.path = Path(path)
        self.chunk_duration_ns = int(chunk_duration_s * 1e9)
        try:
            self._writer = BagWriter(self.path, typestore=hopper_typestore(msg_dir), chunk_duration_s=chunk_duration_s)
        except BagError as exc:
            holder = live_holder(self.path)
            raise BagError(f"{exc} (it is being recorded by another live {holder})" if holder else str(exc)) from None
        # Claimed while recording, so a second recorder names this one; the kernel drops the claim
        # if this process is killed (the lock file then stays beside the bag, harmless to readers).
        self._lock = RunLock(self.path, "ros2 bag record").acquire()
        self.failure: str | None = None  # why recording stopped early (a full disk), once it has
        self._specs: dict[str, TopicSpec] = {}
        self.counts: dict[str, int] = {}
        self.rejected: dict[str, str] = {}  # topic -> why it cannot be recorded
        self._last_flush_ns: int | None = None
        self._seen_flushed = 0

    def declare(self, topic: str, spec: TopicSpec) -> None:
        """Say which type ``topic`` has (before its messages arrive)."""
        self._specs[topic] = spec

    @property
    def topics(self) -> dict[str, str]:
        """Topics with at least one message written, and their types."""
        return self._writer.topics

    def write(self, topic: str, data: bytes, receive_ns: int) -> bool:
        """Record one message; False (and the reason in ``rejected``) if the topic cannot be."""
        if topic in self.rejected:
            return False
        if topic not in self._writer.topics:
            spec = self._specs.get(topic)
            if spec is None:
                self.rejected[topic] = "no type declared for it"
                return False
            try:
                self._writer.add_topic(topic, spec.type_name, spec.qos())
            except BagError as exc:
                self.rejected[topic] = str(exc)
                return False
        if self.failure is not None:
            return False
        try:
            self._writer.write(topic, data, receive_ns)
        except OSError as exc:
            self._fail(exc)
            return False
        self.counts[topic] = self.counts.get(topic, 0) + 1
        return True

    def _fail(self, exc: OSError) -> None:
        """A write the disk refused (full, or gone read-only): stop recording, keep what is on disk."""
        self.failure = (f"{self.path}: cannot write ({exc.strerror or exc}) after {self.message_count} messages: "
                        f"recording stopped; the {self._writer.flushed_message_count} messages of the chunks written "
                        "before stay readable (read_bag recovers them; the bag has no summary)")

    @property
    def message_count(self) -> int:
        return self._writer.message_count

    @property
    def unflushed(self) -> int:
        """Messages a SIGKILL right now would lose."""
        return self._writer.message_count - self._writer.flushed_message_count

    def flush_if_due(self, now_ns: int) -> bool:
        """Flush the open chunk when it is older than the chunk duration (messages may have
        stopped, so the writer's own message-time rule would never fire)."""
        flushed = self._writer.flushed_message_count
        # The clock restarts when nothing is open or the writer has just flushed by itself.
        if self._last_flush_ns is None or self.unflushed == 0 or flushed != self._seen_flushed:
            self._seen_flushed = flushed
            self._last_flush_ns = now_ns
            return False
        if now_ns - self._last_flush_ns < self.chunk_duration_ns or self.failure is not None:
            return False
        try:
            self._writer.flush()
        except OSError as exc:
            self._fail(exc)
            return False
        self._seen_flushed = self._writer.flushed_message_count
        self._last_flush_ns = now_ns
        return True

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml (idempotent); after a failed write, only release
        the bag (no summary can be written; the flushed chunks are what is kept)."""
        try:
            if self.failure is None:
                self._writer.close()
            else:
                self._writer.abort()
        finally:
            self._lock.release()

    @property
    def closed(self) -> bool:
        return self._writer.closed

    def summary(self) -> str:
        lines = [f"{self.path}: {self.message_count} messages"]
        lines += [f"  {t}: {n}" for t, n in sorted(self.counts.items())]
        lines += [f"  {t}: NOT RECORDED ({why})" for t, why in sorted(self.rejected.items())]
        return "\n".join(lines)
