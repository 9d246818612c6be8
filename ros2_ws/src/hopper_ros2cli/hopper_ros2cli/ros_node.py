"""``ros2 node list | info`` on rclpy, with ros2cli's output."""

from __future__ import annotations

import sys
from typing import Any

from rclpy.action import get_action_client_names_and_types_by_node, get_action_server_names_and_types_by_node
from rclpy.node import Node

from .graph_node import cli_node, is_hidden, node_names, split_node_name, wait_for_discovery, wait_for_node


def run(args: Any) -> int:
    with cli_node() as node:
        return {"list": _list, "info": _info}[args.node_verb](node, args)


def _list(node: Node, args: Any) -> int:
    wait_for_discovery(node, args.spin_time)
    names = node_names(node, include_hidden=args.all)
    print("\n".join(names) if not args.count_nodes else len(names))
    return 0


def _info(node: Node, args: Any) -> int:
    full_name = args.node_name if args.node_name.startswith("/") else f"/{args.node_name}"
    if not wait_for_node(node, full_name, args.spin_time):
        print(f"Unable to find node '{args.node_name}'", file=sys.stderr)
        return 1
    name, namespace = split_node_name(full_name)
    sections = (
        ("Subscribers", node.get_subscriber_names_and_types_by_node(name, namespace)),
        ("Publishers", node.get_publisher_names_and_types_by_node(name, namespace)),
        ("Service Servers", node.get_service_names_and_types_by_node(name, namespace)),
        ("Service Clients", node.get_client_names_and_types_by_node(name, namespace)),
        ("Action Servers", get_action_server_names_and_types_by_node(node, name, namespace)),
        ("Action Clients", get_action_client_names_and_types_by_node(node, name, namespace)),
    )
    print(full_name)
    for title, entries in sections:
        print(f"  {title}:")
        for topic, types in sorted(entries):
            if args.include_hidden or not is_hidden(topic):
                print(f"    {topic}: {', '.join(types)}")
    return 0
