"""recorder_node: records topics into a rosbag2 MCAP bag (raw CDR, as DDS delivers it).

Default: every topic of the stack (``hopper_common.topics``), subscribed before their publishers
appear so nothing at the start is missed. ``all_topics`` records whatever appears on the graph.
SIGINT and SIGTERM close the bag (MCAP summary + metadata.yaml); after a SIGKILL everything but
the last unfinished chunk (``chunk_duration_s``) reads back with ``hopper_common.bag.read.read_bag``,
which reports the recovery.

Parameters: ``output`` (bag directory; default ``rosbag2_<date-time>``), ``topics`` (string
array; empty: the stack's topics), ``all_topics`` (bool), ``chunk_duration_s`` (1.0),
``discovery_period_s`` (0.5). ``record_cli`` offers the same as ``ros2 bag record``.
"""

from __future__ import annotations

import importlib
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from hopper_common.bag.read import BagError
from hopper_common.node_parameters import param
from hopper_common.node_parameters_ros import EXIT_CONFIG_ERROR, declare_node_parameters
from hopper_common.ros_init import init_or_exit

from .recorder import STACK_TOPICS, BagRecorder, TopicSpec, default_bag_name, spec_for

NODE_NAME = "recorder_node"


@dataclass(frozen=True)
class RecorderSettings:
    """The node's parameters (``config/recorder.yaml`` writes out these defaults)."""

    output: str = param("", "bag directory to create; empty: rosbag2_<date-time> in the working directory")
    topics: Sequence[str] = param(tuple(STACK_TOPICS), "topics to record; empty: the stack's topics", item_kind=str)
    all_topics: bool = param(False, "record every topic that appears on the graph (ros2 bag record -a)")
    chunk_duration_s: float = param(1.0, "data per MCAP chunk: the most a SIGKILL can lose",
                                    minimum=0.0, exclusive_minimum=True, maximum=3600.0)
    discovery_period_s: float = param(0.5, "how often new topics / publisher QoS are looked at",
                                      minimum=0.0, exclusive_minimum=True, maximum=3600.0)


def _message_class(type_name: str) -> Any:
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _qos(spec: TopicSpec) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if spec.reliability == "best_effort" else ReliabilityPolicy.RELIABLE,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if spec.durability == "transient_local"
                    else DurabilityPolicy.VOLATILE),
    )


def _adapted(spec: TopicSpec, publishers: Sequence[Any]) -> TopicSpec:
    """``spec`` relaxed until every publisher matches it: best effort if a publisher offers only
    that, volatile if a publisher does not latch. Never tightened: re-subscribing while messages
    flow could lose some, and a compatible subscription loses none."""
    reliability, durability = spec.reliability, spec.durability
    if any(p.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for p in publishers):
        reliability = "best_effort"
    if any(p.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL for p in publishers):
        durability = "volatile"
    return TopicSpec(spec.type_name, reliability, durability, spec.depth)


class RecorderNode(Node):
    def __init__(self, settings: RecorderSettings | None = None) -> None:
        super().__init__(NODE_NAME)
        self.settings = settings if settings is not None else self._declare()
        if not self.settings.chunk_duration_s > 0 or not self.settings.discovery_period_s > 0:
            raise ValueError("chunk_duration_s and discovery_period_s must be positive")
        output = self.settings.output or default_bag_name()
        self.recorder = BagRecorder(output, chunk_duration_s=self.settings.chunk_duration_s)
        if self.settings.all_topics:
            self.wanted: list[str] | None = None
        else:
            self.wanted = list(self.settings.topics) or list(STACK_TOPICS)
        self._recorded: dict[str, tuple[Any, TopicSpec]] = {}
        self._warned: set[str] = set()
        self.lost: dict[str, int] = {}  # topic -> messages DDS lost before they reached us
        for topic in self.wanted or []:
            spec = spec_for(topic)
            if spec is not None:
                self._subscribe(topic, spec)
        self.create_timer(self.settings.discovery_period_s, self._discover)
        self.create_timer(0.1, lambda: self.recorder.flush_if_due(time.time_ns()))
        self._discover()
        what = "all topics" if self.wanted is None else ", ".join(self.wanted)
        self.get_logger().info(f"recording {what} into {self.recorder.path}")

    def _declare(self) -> RecorderSettings:
        (settings,) = declare_node_parameters(self, RecorderSettings)
        return settings

    def _subscribe(self, topic: str, spec: TopicSpec) -> None:
        try:
            msg_class = _message_class(spec.type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self._warn_once(topic, f"not recording {topic}: type {spec.type_name} is not importable ({exc})")
            return
        self.recorder.declare(topic, spec)

        def on_message(data: bytes, _topic: str = topic) -> None:
            # After a failed write the run loop stops and says why; no per-topic warning then.
            if not self.recorder.write(_topic, data, time.time_ns()) and self.recorder.failure is None:
                self._warn_once(_topic, f"not recording {_topic}: {self.recorder.rejected[_topic]}")

        events = SubscriptionEventCallbacks(
            matched=lambda status, _topic=topic: self._on_matched(_topic, status),
            message_lost=lambda status, _topic=topic: self._on_lost(_topic, status),
            incompatible_qos=lambda status, _topic=topic: self.get_logger().warn(
                f"{_topic}: a publisher's QoS is incompatible with {spec.reliability}/{spec.durability}; "
                "adapting at the next discovery"),
        )
        sub = self.create_subscription(msg_class, topic, on_message, _qos(spec), raw=True, event_callbacks=events)
        self._recorded[topic] = (sub, spec)

    def _on_matched(self, topic: str, status: Any) -> None:
        # Logged so that whoever starts publishers can wait until the recorder listens to them.
        self.get_logger().info(f"matched {topic}: {status.current_count} publisher(s)")

    def _on_lost(self, topic: str, status: Any) -> None:
        self.lost[topic] = int(status.total_count)
        self.get_logger().warn(f"{topic}: DDS reports {status.total_count} message(s) lost before recording")

    def _warn_once(self, topic: str, message: str) -> None:
        if topic not in self._warned:
            self._warned.add(topic)
            self.get_logger().warn(message)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if self.wanted is not None and topic not in self.wanted:
                continue
            if not types or topic in self.recorder.rejected:
                continue
            current = self._recorded.get(topic)
            base = current[1] if current else spec_for(topic, types[0])
            if base is None:
                continue
            if base.type_name != types[0]:
                self._warn_once(topic, f"not recording {topic}: it carries {types[0]}, expected {base.type_name}")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if current is None and topic not in STACK_TOPICS:
                if not publishers:  # only subscribers so far: wait to see what is offered
                    continue
                # A topic first seen now: take what its publishers offer, latched data included.
                if all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers):
                    base = TopicSpec(base.type_name, base.reliability, "transient_local", base.depth)
            spec = _adapted(base, publishers)
            if current is not None and (current[1].reliability, current[1].durability) == (spec.reliability, spec.durability):
                continue
            if current is not None:
                self.get_logger().info(f"{topic}: publishers offer {spec.reliability}/{spec.durability}; resubscribing")
                self.destroy_subscription(current[0])
            self._subscribe(topic, spec)


def _drain(executor: SingleThreadedExecutor, recorder: BagRecorder, quiet_s: float = 0.2, limit_s: float = 2.0) -> None:
    """Take what DDS has already delivered before closing: the messages sent before the stop."""
    deadline = time.monotonic() + limit_s
    last_count, last_change = recorder.message_count, time.monotonic()
    while time.monotonic() < deadline and time.monotonic() - last_change < quiet_s:
        executor.spin_once(timeout_sec=0.02)
        if recorder.message_count != last_count:
            last_count, last_change = recorder.message_count, time.monotonic()


def run(settings: RecorderSettings | None = None, argv: Sequence[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM, then close the bag. Returns the exit status."""
    stop: list[int] = []

    def request_stop(signum: int, _frame: Any) -> None:
        stop.append(signum)

    # Our handlers, not rclpy's: the bag must be closed before the context goes away.
    init_or_exit(list(sys.argv if argv is None else argv), [NODE_NAME], signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        try:
            node = RecorderNode(settings)
        except (BagError, ValueError) as exc:
            print(f"{NODE_NAME}: cannot start: {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG_ERROR
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop and node.recorder.failure is None:
            executor.spin_once(timeout_sec=0.1)
        if node.recorder.failure is None:
            _drain(executor, node.recorder)
        node.recorder.close()
        print(node.recorder.summary(), flush=True)
        if node.recorder.failure is not None:
            print(f"{NODE_NAME}: {node.recorder.failure}", file=sys.stderr, flush=True)
            return EXIT_CONFIG_ERROR
        for topic, count in sorted(node.lost.items()):
            print(f"  {topic}: {count} message(s) LOST in transport", flush=True)
        return 0
    finally:
        if node is not None:
            node.recorder.close()
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)


def main(argv: Sequence[str] | None = None) -> int:
    return run(None, argv)


if __name__ == "__main__":
    sys.exit(main())
