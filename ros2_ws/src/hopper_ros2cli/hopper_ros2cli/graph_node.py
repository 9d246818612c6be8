"""The short-lived, hidden rclpy node every graph verb uses (no daemon: it discovers for itself)."""

from __future__ import annotations

import os
import signal
import time
from contextlib import contextmanager
from typing import Callable, Iterator

import rclpy
from rclpy.node import Node, NodeNameNonExistentError
from rclpy.signals import SignalHandlerOptions

from .settle import DISCOVERY_CAP_S, Settle

# What rmw reports for an endpoint whose participant's node names have not arrived.
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"


@contextmanager
def cli_node() -> Iterator[Node]:
    # Ctrl-C as a plain KeyboardInterrupt, which every verb answers with exit 0. rclpy's own handler
    # shuts the context down instead, and a SIGINT landing inside spin_once then surfaced as
    # ExternalShutdownException or "context is not valid" (exit 1 with a traceback). Set here, not
    # inherited: Python leaves SIGINT ignored when a shell started it in the background.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    # A leading underscore hides the node (and its services) from the listings, as ros2cli's is.
    node = rclpy.create_node(f"_ros2cli_{os.getpid()}")
    try:
        yield node
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


def graph_snapshot(node: Node) -> tuple[frozenset, frozenset, frozenset]:
    """What the graph shows this node now (its own entities included)."""
    def entries(pairs: list[tuple[str, list[str]]]) -> frozenset:
        return frozenset((name, tuple(types)) for name, types in pairs)

    return (frozenset(node.get_node_names_and_namespaces()), entries(node.get_topic_names_and_types()),
            entries(node.get_service_names_and_types()))


def graph_gaps(node: Node, snapshot: tuple[frozenset, frozenset, frozenset]) -> str | None:
    """What the graph visibly lacks (:mod:`hopper_ros2cli.settle`), or None: an endpoint whose node's
    name has not arrived, or a node without the parameter services every rclpy node offers."""
    own = (node.get_name(), node.get_namespace())
    for name, namespace in sorted(snapshot[0]):
        if (name, namespace) == own:
            continue
        try:
            if not node.get_service_names_and_types_by_node(name, namespace):
                return f"{fully_qualified(name, namespace)} offers no services yet"
        except NodeNameNonExistentError:
            return f"{fully_qualified(name, namespace)} left while being looked at"
    for topic, _ in sorted(snapshot[1]):
        for info in node.get_publishers_info_by_topic(topic) + node.get_subscriptions_info_by_topic(topic):
            if info.node_name == UNKNOWN_NODE_NAME:
                return f"an endpoint of {topic} belongs to a node whose name has not arrived"
    return None


def wait_for_discovery(node: Node, cap_s: float = DISCOVERY_CAP_S, done: Callable[[], bool] | None = None) -> bool:
    """Spin until discovery settles (:mod:`hopper_ros2cli.settle`) or ``done()`` holds: True; at
    ``cap_s``: False."""
    settle = Settle(time.monotonic(), cap_s)
    while True:
        if done is not None and done():
            return True
        snapshot = graph_snapshot(node)
        now = time.monotonic()
        settle.observe(snapshot, now, settle.gaps)
        # Looking for gaps costs a call per node and topic: only once the graph has been quiet.
        if settle.quiet_for(now) >= settle.settle_s:
            settle.observe(snapshot, now, graph_gaps(node, snapshot))
        if settle.settled(now):
            return True
        if settle.timed_out(now):
            return False
        rclpy.spin_once(node, timeout_sec=0.02)


def spin_until(node: Node, done: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() >= deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    return True


def is_hidden(name: str) -> bool:
    return any(token.startswith("_") for token in name.split("/") if token)


def fully_qualified(name: str, namespace: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def node_names(node: Node, include_hidden: bool = False) -> list[str]:
    names = (fully_qualified(n, ns) for n, ns in node.get_node_names_and_namespaces())
    return sorted({n for n in names if include_hidden or not is_hidden(n)})


def split_node_name(full_name: str) -> tuple[str, str]:
    """``/ns/name`` -> (``name``, ``/ns``); ``name`` alone is in ``/``."""
    full_name = full_name if full_name.startswith("/") else f"/{full_name}"
    namespace, _, name = full_name.rpartition("/")
    return name, namespace or "/"


def wait_for_node(node: Node, full_name: str, timeout_s: float) -> bool:
    """Whether ``full_name`` is in the graph once discovery settled (its endpoints too, not only its name)."""
    wait_for_discovery(node, timeout_s)
    return full_name in node_names(node, include_hidden=True)
