"""``ros2 param list | get | set | describe | dump`` on rclpy's parameter client, with ros2cli's output."""

from __future__ import annotations

import sys
from typing import Any

import rclpy
import yaml
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rclpy.node import Node
from rclpy.parameter import get_parameter_value, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from .graph_node import cli_node, node_names, spin_until, wait_for_discovery

# ros2cli's words for each type in ``ros2 param get``.
TYPE_WORDS = {
    ParameterType.PARAMETER_BOOL: ("Boolean", "value is"),
    ParameterType.PARAMETER_INTEGER: ("Integer", "value is"),
    ParameterType.PARAMETER_DOUBLE: ("Double", "value is"),
    ParameterType.PARAMETER_STRING: ("String", "value is"),
    ParameterType.PARAMETER_BYTE_ARRAY: ("Byte", "values are"),
    ParameterType.PARAMETER_BOOL_ARRAY: ("Boolean", "values are"),
    ParameterType.PARAMETER_INTEGER_ARRAY: ("Integer", "values are"),
    ParameterType.PARAMETER_DOUBLE_ARRAY: ("Double", "values are"),
    ParameterType.PARAMETER_STRING_ARRAY: ("String", "values are"),
}


class NodeNotFound(LookupError):
    pass


def run(args: Any) -> int:
    with cli_node() as node:
        try:
            return {"list": _list, "get": _get, "set": _set, "describe": _describe, "dump": _dump}[args.param_verb](
                node, args)
        except NodeNotFound as error:
            print(error, file=sys.stderr)
            return 1


def _client(node: Node, node_name: str, timeout_s: float) -> AsyncParameterClient:
    full_name = node_name if node_name.startswith("/") else f"/{node_name}"
    client = AsyncParameterClient(node, full_name)
    if not client.wait_for_services(timeout_sec=timeout_s):
        raise NodeNotFound(f"Node not found: {full_name}")
    return client


def _result(node: Node, future: rclpy.task.Future) -> Any:
    spin_until(node, future.done, float("inf"))  # Ctrl-C interrupts it (cli_node)
    if future.exception() is not None:
        raise NodeNotFound(f"parameter service call failed: {future.exception()}")
    return future.result()


def _names(node: Node, client: AsyncParameterClient) -> list[str]:
    return sorted(_result(node, client.list_parameters()).result.names)


def _list(node: Node, args: Any) -> int:
    if args.node_name:
        targets = [args.node_name if args.node_name.startswith("/") else f"/{args.node_name}"]
    else:
        wait_for_discovery(node, args.spin_time)
        targets = node_names(node)
    for target in targets:
        try:
            names = _names(node, _client(node, target, args.timeout))
        except NodeNotFound:
            if args.node_name:
                raise
            continue  # a node without parameter services (ros2cli skips it too)
        print(f"{target}:")
        for name in names:
            print(f"  {name}")
    return 0


def format_value(value: ParameterValue, hide_type: bool = False) -> str:
    if value.type == ParameterType.PARAMETER_NOT_SET:
        return "Parameter not set."
    python = parameter_value_to_python(value)
    if isinstance(python, (list, tuple)) or type(python).__name__ == "array":
        python = list(python)
    if hide_type:
        return str(python)
    word, verb = TYPE_WORDS[value.type]
    return f"{word} {verb}: {python}"


def _get(node: Node, args: Any) -> int:
    client = _client(node, args.node_name, args.timeout)
    values = _result(node, client.get_parameters([args.parameter_name])).values
    if not values:
        print("Parameter not set.", file=sys.stderr)
        return 1
    print(format_value(values[0], args.hide_type))
    return 0


def _set(node: Node, args: Any) -> int:
    client = _client(node, args.node_name, args.timeout)
    parameter = ParameterMsg(name=args.parameter_name, value=get_parameter_value(args.value))
    results = _result(node, client.set_parameters([parameter])).results
    if results and results[0].successful:
        print("Set parameter successful" + (f": {results[0].reason}" if results[0].reason else ""))
        return 0
    print("Setting parameter failed" + (f": {results[0].reason}" if results and results[0].reason else ""),
          file=sys.stderr)
    return 1


# ros2cli's words for each type in ``ros2 param describe``.
DESCRIBE_TYPES = {
    ParameterType.PARAMETER_NOT_SET: "not set", ParameterType.PARAMETER_BOOL: "boolean",
    ParameterType.PARAMETER_INTEGER: "integer", ParameterType.PARAMETER_DOUBLE: "double",
    ParameterType.PARAMETER_STRING: "string", ParameterType.PARAMETER_BYTE_ARRAY: "byte array",
    ParameterType.PARAMETER_BOOL_ARRAY: "boolean array", ParameterType.PARAMETER_INTEGER_ARRAY: "integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "double array", ParameterType.PARAMETER_STRING_ARRAY: "string array",
}


def describe_lines(descriptor: Any) -> list[str]:
    """ros2cli's ``param describe`` text of one ParameterDescriptor."""
    lines = [f"Parameter name: {descriptor.name}", f"  Type: {DESCRIBE_TYPES.get(descriptor.type, descriptor.type)}"]
    if descriptor.description:
        lines.append(f"  Description: {descriptor.description}")
    constraints = []
    if descriptor.read_only:
        constraints.append("    Read only: true")
    for bounds in (*descriptor.floating_point_range, *descriptor.integer_range):
        constraints += [f"    Min value: {bounds.from_value}", f"    Max value: {bounds.to_value}"]
        if bounds.step:
            constraints.append(f"    Step: {bounds.step}")
    if descriptor.additional_constraints:
        constraints.append(f"    Additional constraints: {descriptor.additional_constraints}")
    return lines + (["  Constraints:", *constraints] if constraints else [])


def _describe(node: Node, args: Any) -> int:
    client = _client(node, args.node_name, args.timeout)
    names = args.parameter_names
    descriptors = _result(node, client.describe_parameters(names)).descriptors
    if len(descriptors) != len(names):  # rclpy answers an undeclared name with nothing at all
        print(f"Parameter not declared: {', '.join(names)}", file=sys.stderr)
        return 1
    print("\n".join(line for d in descriptors for line in describe_lines(d)))
    return 0


def _dump(node: Node, args: Any) -> int:
    full_name = args.node_name if args.node_name.startswith("/") else f"/{args.node_name}"
    client = _client(node, full_name, args.timeout)
    names = _names(node, client)
    values = _result(node, client.get_parameters(names)).values
    plain = {}
    for name, value in zip(names, values):
        python = parameter_value_to_python(value)
        plain[name] = list(python) if type(python).__name__ in ("array", "tuple") else python
    # ros2cli nests dotted names (qos_overrides./parameter_events...) as YAML maps
    nested: dict[str, Any] = {}
    for name, value in plain.items():
        target = nested
        *parents, leaf = name.split(".")
        for parent in parents:
            target = target.setdefault(parent, {})
        target[leaf] = value
    sys.stdout.write(yaml.safe_dump({full_name: {"ros__parameters": nested}}, default_flow_style=False,
                                    sort_keys=True, width=10**6))
    return 0
