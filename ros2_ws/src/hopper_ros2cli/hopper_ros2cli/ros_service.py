"""``ros2 service list [-t] | type | call`` on rclpy, with ros2cli's output."""

from __future__ import annotations

import sys
import time
from typing import Any

from rclpy.node import Node

from .graph_node import cli_node, is_hidden, spin_until, wait_for_discovery
from .message_values import ValuesError, interface_class, message_from_values


def run(args: Any) -> int:
    with cli_node() as node:
        try:
            return {"list": _list, "type": _type, "call": _call}[args.service_verb](node, args)
        except KeyboardInterrupt:
            return 0


def _services(node: Node, args: Any) -> list[tuple[str, list[str]]]:
    wait_for_discovery(node, args.spin_time)
    return sorted((name, types) for name, types in node.get_service_names_and_types()
                  if getattr(args, "include_hidden_services", False) or not is_hidden(name))


def _list(node: Node, args: Any) -> int:
    for name, types in _services(node, args):
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _type(node: Node, args: Any) -> int:
    def types() -> list[str]:
        return next((t for name, t in node.get_service_names_and_types() if name == args.service_name and t), [])

    if wait_for_discovery(node, args.spin_time, done=lambda: bool(types())) and types():
        print("\n".join(types()))
        return 0
    print(f"Unknown service '{args.service_name}'", file=sys.stderr)
    return 1


def _call(node: Node, args: Any) -> int:
    try:
        service_class = interface_class(args.service_type, "srv")
        request = message_from_values(service_class.Request, args.values)
    except ValuesError as error:
        print(error, file=sys.stderr)
        return 1
    client = node.create_client(service_class, args.service_name)
    if not client.wait_for_service(timeout_sec=1.0):
        print("waiting for service to become available...", flush=True)
        while not client.wait_for_service(timeout_sec=1.0):
            pass
    calls = 0
    while calls == 0 or args.rate is not None:
        if calls:
            time.sleep(1.0 / args.rate)
        calls += 1
        print(f"requester: making request: {request!r}\n", flush=True)
        future = client.call_async(request)
        spin_until(node, future.done, float("inf"))  # Ctrl-C interrupts it (cli_node)
        if future.exception() is not None:
            print(f"service call failed: {future.exception()}", file=sys.stderr)
            return 1
        print(f"response:\n{future.result()!r}\n", flush=True)
    return 0
