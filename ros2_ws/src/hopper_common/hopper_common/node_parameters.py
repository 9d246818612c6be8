"""Node parameters, declared and checked one way for every node of the stack (pure Python, no rclpy).

A node's parameters are the fields of one frozen dataclass; each field's default is its declared
default and :func:`param` attaches the checks (range, choices, list length) and a one-line meaning.
:func:`check_parameters` turns the values a node was given (``-p``, ``--params-file``) into an
instance of that dataclass, or raises :class:`ParameterError` with one line naming the parameter:

- a name the node does not declare is refused (a misspelt parameter would silently keep its default);
- the value must have the default's type: an integer is a fine float (``beta:=1``), nothing else
  converts (``rate_hz:=abc`` is not a float, ``true`` is not an integer);
- floats must be finite; ranges, choices and list lengths as declared.

Fields without :func:`param` (e.g. :class:`hopper_driver.driver_config.DriverConfig`, which checks its
ranges itself) get the type checks only. :mod:`hopper_common.node_parameters_ros` is the rclpy glue.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Collection, Mapping, Sequence, TypeVar

# Declared by rclpy itself on every node (or by its QoS-override mechanism), never by us.
ROS_BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
ROS_BUILTIN_PREFIXES = ("qos_overrides.",)

SCALAR_TYPES: tuple[type, ...] = (bool, int, float, str)
_SPEC_KEY = "hopper_parameter_spec"

T = TypeVar("T")


class ParameterError(ValueError):
    """A parameter a node cannot run with; the message is one line naming it."""


@dataclass(frozen=True)
class ParameterSpec:
    """What a parameter may be. ``kind`` is bool/int/float/str; ``is_list`` makes it a list of them."""

    name: str
    default: Any
    kind: type
    is_list: bool = False
    description: str = ""
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False  # minimum itself refused (a period, a timeout)
    choices: tuple[Any, ...] | None = None
    lengths: tuple[int, ...] | None = None  # allowed list lengths

    def __post_init__(self) -> None:
        if self.kind not in SCALAR_TYPES:
            raise TypeError(f"parameter {self.name}: kind must be one of bool, int, float, str, not {self.kind!r}")

    def summary(self) -> str:
        """The declared constraints in words, for error messages and ``ros2 param describe``."""
        parts = []
        if self.choices is not None:
            parts.append("one of " + ", ".join(map(str, self.choices)))
        if self.minimum is not None or self.maximum is not None:
            low = "(" if self.exclusive_minimum else "["
            low += "-inf" if self.minimum is None else _number(self.minimum)
            high = "inf" if self.maximum is None else _number(self.maximum)
            parts.append(f"in {low}, {high}]")
        if self.lengths is not None:
            parts.append("length " + " or ".join(map(str, self.lengths)))
        kind = f"list of {self.kind.__name__}" if self.is_list else self.kind.__name__
        return kind + (": " + "; ".join(parts) if parts else "")


def _number(value: float) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


def param(
    default: Any,
    description: str = "",
    *,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive_minimum: bool = False,
    choices: Sequence[Any] | None = None,
    lengths: Sequence[int] | None = None,
    item_kind: type | None = None,
) -> Any:
    """A dataclass field declaring one node parameter (the default must be immutable: tuples for lists).

    ``item_kind`` is needed only for an empty tuple default, whose element type cannot be seen.
    """
    checks = {
        "description": description, "minimum": minimum, "maximum": maximum,
        "exclusive_minimum": exclusive_minimum, "choices": None if choices is None else tuple(choices),
        "lengths": None if lengths is None else tuple(lengths), "item_kind": item_kind,
    }
    return dataclasses.field(default=default, metadata={_SPEC_KEY: checks})


def _kind_of(name: str, default: Any, item_kind: type | None) -> tuple[type, bool]:
    if isinstance(default, (tuple, list)):
        kinds = {type(v) for v in default}
        if item_kind is None:
            if not kinds:
                raise TypeError(f"parameter {name}: an empty list default needs item_kind")
            item_kind = float if kinds <= {int, float} and float in kinds else kinds.pop() if len(kinds) == 1 else None
        if item_kind not in SCALAR_TYPES:
            raise TypeError(f"parameter {name}: list default {default!r} mixes types")
        return item_kind, True
    if type(default) not in SCALAR_TYPES:
        raise TypeError(f"parameter {name}: default {default!r} is not a bool, int, float, str or tuple of them")
    return type(default), False


def parameter_specs(settings_type: type) -> tuple[ParameterSpec, ...]:
    """The parameters a settings dataclass declares, in field order."""
    if not dataclasses.is_dataclass(settings_type):
        raise TypeError(f"{settings_type!r} is not a dataclass")
    specs = []
    defaults = settings_type()
    for f in dataclasses.fields(settings_type):
        checks = dict(f.metadata.get(_SPEC_KEY, {}))
        default = getattr(defaults, f.name)
        kind, is_list = _kind_of(f.name, default, checks.pop("item_kind", None))
        specs.append(ParameterSpec(f.name, default, kind, is_list, **checks))
    return tuple(specs)


def _scalar(spec: ParameterSpec, value: Any) -> Any:
    kind = spec.kind
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"parameter {spec.name} is {value!r}: expected a finite number")
        return value
    if kind is int and isinstance(value, float) and not isinstance(value, bool):
        pass  # no silent truncation: 2.5 is not an integer
    elif isinstance(value, kind) and not (kind is not bool and isinstance(value, bool)):
        return value
    shown = "a list" if _is_sequence(value) else f"{value!r} ({type(value).__name__})"
    raise ParameterError(f"parameter {spec.name} is {shown}, expected {spec.summary()}")


def _is_sequence(value: Any) -> bool:
    return not isinstance(value, (str, bytes)) and hasattr(value, "__len__") and hasattr(value, "__iter__")


def check_value(spec: ParameterSpec, value: Any) -> Any:
    """``value`` as the declared type (lists as tuples), or :class:`ParameterError` naming the parameter.

    None is how rclpy hands over an empty list (``-p topics:=[]``): an empty list, or refused.
    """
    if value is None and spec.is_list:
        value = ()
    if spec.is_list:
        if not _is_sequence(value):
            raise ParameterError(f"parameter {spec.name} is {value!r}, expected {spec.summary()}")
        items = tuple(_scalar(dataclasses.replace(spec, is_list=False), v) for v in value)
        if spec.lengths is not None and len(items) not in spec.lengths:
            raise ParameterError(f"parameter {spec.name} has {len(items)} values, expected {spec.summary()}")
    else:
        items = (_scalar(spec, value),)
    for item in items:
        _check_range(spec, item)
    return items if spec.is_list else items[0]


def _check_range(spec: ParameterSpec, item: Any) -> None:
    if spec.choices is not None and item not in spec.choices:
        raise ParameterError(f"parameter {spec.name} is {item!r}, expected {spec.summary()}")
    if spec.kind in (int, float):
        too_low = spec.minimum is not None and (
            item <= spec.minimum if spec.exclusive_minimum else item < spec.minimum)
        too_high = spec.maximum is not None and item > spec.maximum
        if too_low or too_high:
            raise ParameterError(f"parameter {spec.name} is {item!r}, expected {spec.summary()}")


def is_ros_builtin(name: str) -> bool:
    return name in ROS_BUILTIN_PARAMETERS or name.startswith(ROS_BUILTIN_PREFIXES)


def check_parameters(settings_type: type[T], given: Mapping[str, Any], node_name: str) -> T:
    """The node's settings from the values it was given (missing ones keep their defaults).

    Raises :class:`ParameterError` for an unknown name, a wrong type or a value out of range, and
    for whatever the dataclass's own ``__post_init__`` refuses (its ValueError, as one line).
    """
    return check_parameter_groups((settings_type,), given, node_name)[0]


def check_parameter_groups(settings_types: Sequence[type], given: Mapping[str, Any], node_name: str) -> list[Any]:
    """:func:`check_parameters` for a node whose parameters are the fields of several dataclasses
    (e.g. the driver's own settings and the driver core's config); names must not repeat."""
    groups = [{spec.name: spec for spec in parameter_specs(t)} for t in settings_types]
    names = [name for group in groups for name in group]
    if len(set(names)) != len(names):
        raise TypeError(f"{node_name}: a parameter is declared twice: {sorted({n for n in names if names.count(n) > 1})}")
    unknown = sorted(name for name in given if name not in names and not is_ros_builtin(name))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {', '.join(unknown)}; {node_name} has {', '.join(names)}")
    result = []
    for settings_type, specs in zip(settings_types, groups):
        values = {name: check_value(specs[name], value) for name, value in given.items() if name in specs}
        try:
            result.append(settings_type(**values))
        except ParameterError:
            raise
        except (TypeError, ValueError) as error:
            raise ParameterError(f"{node_name} parameters: {error}") from None
    return result


def as_plain(value: Any) -> Any:
    """A checked value as ROS and YAML write it (tuples as lists)."""
    return list(value) if isinstance(value, tuple) else value


def declared_defaults(settings_type: type) -> dict[str, Any]:
    """name -> default as a ``ros__parameters`` block writes it: the test that YAML files match."""
    return {spec.name: as_plain(spec.default) for spec in parameter_specs(settings_type)}


def check_runtime_update(settings: T, updates: Mapping[str, Any], runtime: Collection[str], node_name: str) -> T:
    """``settings`` with ``updates`` applied (a ``ros2 param set`` of a running node), by the start-up
    rules of :func:`check_value` and the dataclass's own checks; only names in ``runtime`` may change.

    Raises :class:`ParameterError` with one line naming the parameter and why it was refused.
    """
    specs = {spec.name: spec for spec in parameter_specs(type(settings))}
    values = {}
    for name, value in updates.items():
        if name not in specs:
            raise ParameterError(f"unknown parameter {name}; {node_name} has {', '.join(specs)}")
        if name not in runtime:
            changeable = ", ".join(sorted(runtime)) or "none"
            raise ParameterError(f"parameter {name} is read at start-up only (restart {node_name} with "
                                 f"-p {name}:=...); changeable while running: {changeable}")
        values[name] = check_value(specs[name], value)
    try:
        return dataclasses.replace(settings, **values)  # type: ignore[type-var]
    except ParameterError:
        raise
    except (TypeError, ValueError) as error:
        raise ParameterError(f"{node_name} parameters: {error}") from None
