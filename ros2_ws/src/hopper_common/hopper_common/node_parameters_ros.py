"""The rclpy side of :mod:`hopper_common.node_parameters`: declare a node's parameters and check them.

Every node calls :func:`declare_node_parameters` once in its constructor and catches
:class:`~hopper_common.node_parameters.ParameterError` in ``main`` to print the one line and exit
with :data:`EXIT_CONFIG_ERROR`. The values are checked *before* anything is declared, from what
rclpy was given for this node (``-p``, ``--params-file``, ``parameter_overrides``), so a bad value
never reaches rclpy's own type check (whose answer is a traceback). The parameters are declared
read-only with the checked value: the nodes read them once at start-up, and a later
``ros2 param set`` that the node would ignore is refused instead.

The few a node can change safely while it runs are named in ``runtime`` (name -> what a change
does, for ``ros2 param describe``) and declared writable; :func:`watch_runtime_parameters` then
checks every ``ros2 param set`` of them by the start-up rules
(:func:`~hopper_common.node_parameters.check_runtime_update`) before the node's own ``apply``
decides (and may refuse with a reason, e.g. a torque limit raised while running).
"""

from __future__ import annotations

import sys
from typing import Any, Callable, Mapping, Sequence, TypeVar

from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from .node_parameters import (
    ParameterError,
    ParameterSpec,
    as_plain,
    check_parameter_groups,
    check_runtime_update,
    is_ros_builtin,
    parameter_specs,
)

T = TypeVar("T")

EXIT_CONFIG_ERROR = 2

_ROS_TYPES = {
    (bool, False): (ParameterType.PARAMETER_BOOL, Parameter.Type.BOOL),
    (int, False): (ParameterType.PARAMETER_INTEGER, Parameter.Type.INTEGER),
    (float, False): (ParameterType.PARAMETER_DOUBLE, Parameter.Type.DOUBLE),
    (str, False): (ParameterType.PARAMETER_STRING, Parameter.Type.STRING),
    (bool, True): (ParameterType.PARAMETER_BOOL_ARRAY, Parameter.Type.BOOL_ARRAY),
    (int, True): (ParameterType.PARAMETER_INTEGER_ARRAY, Parameter.Type.INTEGER_ARRAY),
    (float, True): (ParameterType.PARAMETER_DOUBLE_ARRAY, Parameter.Type.DOUBLE_ARRAY),
    (str, True): (ParameterType.PARAMETER_STRING_ARRAY, Parameter.Type.STRING_ARRAY),
}


def given_parameters(node: Node) -> dict[str, Any]:
    """What this node was given: ``-p``, ``--params-file`` blocks that match it, constructor overrides."""
    # rclpy keeps these in Node._parameter_overrides and has no public accessor (rclpy 7, Jazzy).
    return {name: parameter.value for name, parameter in getattr(node, "_parameter_overrides", {}).items()}


def _declare(node: Node, spec: ParameterSpec, value: Any, runtime_note: str | None = None) -> None:
    type_id, type_enum = _ROS_TYPES[(spec.kind, spec.is_list)]
    description = spec.description
    if runtime_note is not None:
        description = "; ".join(part for part in (description, "changeable while running", runtime_note) if part)
    descriptor = ParameterDescriptor(
        name=spec.name, type=type_id, description=description,
        additional_constraints=spec.summary(), read_only=runtime_note is None,
    )
    plain = as_plain(value)
    # An empty list has no type rclpy can infer (it becomes a byte array): declare the type only.
    node.declare_parameter(spec.name, type_enum if plain == [] else plain, descriptor, ignore_override=True)


def declare_node_parameters(node: Node, *settings_types: type, extra: dict[str, Any] | None = None,
                            runtime: Mapping[str, str] | None = None) -> list[Any]:
    """Check what ``node`` was given against the settings dataclasses, declare each parameter with
    its checked value, and return one settings instance per dataclass.

    ``extra`` are values under the command line's (a node's own parameter file); the command line
    wins. ``runtime``: the parameters declared writable (see :func:`watch_runtime_parameters`).
    Raises :class:`~hopper_common.node_parameters.ParameterError`.
    """
    runtime = runtime or {}
    given = {**(extra or {}), **given_parameters(node)}
    groups = check_parameter_groups(settings_types, given, node.get_name())
    for settings_type, settings in zip(settings_types, groups):
        for spec in parameter_specs(settings_type):
            _declare(node, spec, getattr(settings, spec.name), runtime.get(spec.name))
    return groups


def watch_runtime_parameters(node: Node, runtime: Mapping[str, str], current: Callable[[], T],
                             apply: Callable[[T], None]) -> None:
    """Answer ``ros2 param set`` of the ``runtime`` parameters (declared by
    :func:`declare_node_parameters` with the same mapping): the new settings are checked as at
    start-up, then ``apply(new_settings)`` takes them or raises ParameterError with the reason,
    which is the set's answer. ``current()`` returns the settings in force."""
    specs = {spec.name: spec for spec in parameter_specs(type(current()))}

    def as_declared(parameters: list[Parameter]) -> list[Parameter]:
        # Start-up takes an integer for a float (beta:=1); rclpy's type check, which runs before
        # the callback below, would refuse it.
        return [Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
                if p.name in specs and specs[p.name].kind is float and not specs[p.name].is_list
                and p.type_ is Parameter.Type.INTEGER else p for p in parameters]

    def on_set(parameters: list[Parameter]) -> SetParametersResult:
        updates = {p.name: p.value for p in parameters if not is_ros_builtin(p.name)}
        if not updates:
            return SetParametersResult(successful=True)
        try:
            settings = check_runtime_update(current(), updates, runtime, node.get_name())
            apply(settings)
        except ParameterError as error:
            node.get_logger().warn(f"parameter change refused: {error}")
            return SetParametersResult(successful=False, reason=str(error))
        changed = ", ".join(f"{name} = {value!r}" for name, value in updates.items())
        node.get_logger().info(f"parameter changed: {changed}")
        return SetParametersResult(successful=True)

    node.add_pre_set_parameters_callback(as_declared)
    node.add_on_set_parameters_callback(on_set)


def exit_on_parameter_error(node_name: str, error: Exception) -> None:
    """The node's one-line answer to a bad parameter, then exit status 2."""
    print(f"{node_name}: cannot start: {error}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_CONFIG_ERROR)


__all__: Sequence[str] = ("EXIT_CONFIG_ERROR", "declare_node_parameters", "exit_on_parameter_error", "given_parameters",
                          "watch_runtime_parameters")
