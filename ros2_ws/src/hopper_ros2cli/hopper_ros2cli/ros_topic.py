"""``ros2 topic list | info | echo | hz | pub`` on rclpy, for workspaces without ros2cli."""

from __future__ import annotations

import importlib
import math
import statistics
import sys
import time
from collections import deque
from typing import Any

import rclpy
import yaml
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from .graph_node import cli_node, spin_until, wait_for_discovery
from .message_values import ValuesError, interface_class, message_from_values


def _message_class(type_name: str) -> type:
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _to_plain(value: Any) -> Any:
    if hasattr(value, "get_fields_and_field_types"):
        return {field: _to_plain(getattr(value, field)) for field in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)) or type(value).__name__ in ("ndarray", "array"):
        return [_to_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if hasattr(value, "item"):
        return value.item()
    return value


def message_to_yaml(message: Any) -> str:
    return yaml.safe_dump(_to_plain(message), default_flow_style=False, sort_keys=False, width=10**6)


def _topic_type(node: Node, topic: str) -> str | None:
    return next((types[0] for name, types in node.get_topic_names_and_types() if name == topic and types), None)


def _wait_for_type(node: Node, topic: str, timeout_s: float) -> str | None:
    """The topic's type as soon as it is discovered; None once discovery settled without it."""
    wait_for_discovery(node, timeout_s, done=lambda: _topic_type(node, topic) is not None)
    return _topic_type(node, topic)


def _qos_for(node: Node, topic: str) -> QoSProfile:
    """Match the publishers: transient-local when they all latch, best effort if any is."""
    infos = node.get_publishers_info_by_topic(topic)
    qos = QoSProfile(depth=10)
    if infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
        qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
    if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
        qos.reliability = ReliabilityPolicy.BEST_EFFORT
    return qos


def _discover(node: Node, spin_time: float) -> list[tuple[str, list[str]]]:
    wait_for_discovery(node, spin_time)
    return sorted(node.get_topic_names_and_types())


def run(args: Any) -> int:
    with cli_node() as node:
        try:
            return {"list": _list, "info": _info, "echo": _echo, "hz": _hz, "pub": _pub}[args.topic_verb](node, args)
        except KeyboardInterrupt:
            return 0


def _list(node: Node, args: Any) -> int:
    for name, types in _discover(node, args.spin_time):
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _info(node: Node, args: Any) -> int:
    wait_for_discovery(node, args.spin_time)  # every publisher and subscriber, not only the first
    type_name = _topic_type(node, args.topic_name)
    if type_name is None:
        print(f"Unknown topic '{args.topic_name}'", file=sys.stderr)
        return 1
    print(f"Type: {type_name}")
    print(f"Publisher count: {node.count_publishers(args.topic_name)}")
    print(f"Subscription count: {node.count_subscribers(args.topic_name)}")
    return 0


def _resolve_type(node: Node, args: Any) -> str:
    """The given type, else the discovered one; like ros2cli it waits for a topic that is not there
    yet, and warns once, after discovery settled without it (not while its publisher is still
    being discovered)."""
    if args.message_type:
        return args.message_type if args.message_type.count("/") == 2 else args.message_type.replace("/", "/msg/", 1)
    type_name = _wait_for_type(node, args.topic_name, args.spin_time)
    if type_name is None:
        print(f"WARNING: topic [{args.topic_name}] does not appear to be published yet", file=sys.stderr)
    while type_name is None:
        rclpy.spin_once(node, timeout_sec=0.1)
        type_name = _topic_type(node, args.topic_name)
    return type_name


def _echo(node: Node, args: Any) -> int:
    type_name = _resolve_type(node, args)
    done = []

    def on_message(message: Any) -> None:
        sys.stdout.write(message_to_yaml(message) + "---\n")
        sys.stdout.flush()
        done.append(True)

    node.create_subscription(_message_class(type_name), args.topic_name, on_message, _qos_for(node, args.topic_name))
    while rclpy.ok() and not (args.once and done):
        rclpy.spin_once(node, timeout_sec=0.1)
    return 0


def _hz(node: Node, args: Any) -> int:
    type_name = _resolve_type(node, args)
    arrivals: deque[float] = deque(maxlen=args.window + 1)
    node.create_subscription(
        _message_class(type_name), args.topic_name, lambda _msg: arrivals.append(time.monotonic()),
        _qos_for(node, args.topic_name), raw=True,
    )
    next_report = time.monotonic() + 1.0
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() < next_report:
            continue
        next_report += 1.0
        if len(arrivals) < 2:
            print("no new messages")
            continue
        periods = [b - a for a, b in zip(list(arrivals)[:-1], list(arrivals)[1:])]
        mean = statistics.fmean(periods)
        print(f"average rate: {1.0 / mean:.3f}\n\tmin: {min(periods):.3f}s max: {max(periods):.3f}s "
              f"std dev: {statistics.pstdev(periods):.5f}s window: {len(periods)}", flush=True)
    return 0


def _pub(node: Node, args: Any) -> int:
    try:
        message = message_from_values(interface_class(args.message_type), args.values)
    except ValuesError as error:
        print(error, file=sys.stderr)
        return 1
    qos = QoSProfile(depth=args.qos_depth)
    qos.reliability = ReliabilityPolicy.BEST_EFFORT if args.qos_reliability == "best_effort" else ReliabilityPolicy.RELIABLE
    qos.durability = DurabilityPolicy.TRANSIENT_LOCAL if args.qos_durability == "transient_local" else DurabilityPolicy.VOLATILE
    publisher = node.create_publisher(type(message), args.topic_name, qos)
    times = 1 if args.once else args.times
    # As ros2cli: a bounded publish waits for one subscriber by default, or --once would publish to nobody.
    wait_for = args.wait_matching_subscriptions if args.wait_matching_subscriptions is not None else int(times > 0)
    if wait_for and not spin_until(node, lambda: publisher.get_subscription_count() >= wait_for, float("inf")):
        return 1
    print("publisher: beginning loop", flush=True)
    count = 0
    next_time = time.monotonic()
    while rclpy.ok() and (times == 0 or count < times):
        count += 1
        publisher.publish(message)
        if args.print and count % args.print == 0:
            print(f"publishing #{count}: {message!r}\n", flush=True)
        if times and count >= times:
            break
        next_time += 1.0 / args.rate
        rclpy.spin_once(node, timeout_sec=max(0.0, next_time - time.monotonic()))
        while time.monotonic() < next_time:
            rclpy.spin_once(node, timeout_sec=max(0.0, next_time - time.monotonic()))
    # A reliable sample is only delivered once every matched subscriber acknowledged it; leaving
    # earlier (the remote end may still be matching our writer) can lose an e-stop.
    if qos.reliability == ReliabilityPolicy.RELIABLE:
        publisher.wait_for_all_acked(Duration(seconds=max(args.keep_alive, 2.0)))
    spin_until(node, lambda: False, args.keep_alive)
    return 0
