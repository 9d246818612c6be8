"""hopper_learning's YAML configs: where the packaged files live, and the one rule for reading any of them.

The rule: every config is a frozen dataclass whose defaults are the paper's; the packaged
``config/<name>.yaml`` holds exactly those values (a test checks it for every config) and documents
them. A user's YAML and command-line overrides are merged over it key by key (mappings recursively,
:func:`merge`), then :func:`from_mapping` builds the dataclass: unknown keys are refused, and every
value must have its field's type (``iterations: true`` is not 1, ``x0: "1"`` is not an int; a float
may be written ``1e-4``, which YAML reads as a string), each problem one line naming the file and the key.

The packaged files are in the ament share of the installed package, else the source tree
(running from a checkout without a build).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import types
import typing
from pathlib import Path
from typing import Any, Iterable, Mapping

SOURCE_CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"


def package_config_path(name: str) -> Path:
    """``config/<name>`` of hopper_learning; raises FileNotFoundError naming both places looked in."""
    places = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

        try:
            places.append(Path(get_package_share_directory("hopper_learning")) / "config" / name)
        except PackageNotFoundError:
            pass
    except ImportError:  # no ament index at all: only the source tree
        pass
    places.append(SOURCE_CONFIG_DIR / name)
    for path in places:
        if path.is_file():
            return path
    raise FileNotFoundError(f"hopper_learning config {name} not found in {', '.join(map(str, places))}")


def read_yaml_mapping(path: str | Path, what: str) -> dict:
    """The top-level mapping of the YAML file ``path``; ValueError naming the file and ``what`` it is."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as err:
        raise ValueError(f"{path}: cannot read the {what}: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: the {what} must be a mapping at the top level")
    return data


def reject_unknown_keys(values: Mapping[str, Any], known: Iterable[str], where: str) -> None:
    """ValueError naming the keys of ``values`` outside ``known`` (a typo must not pass silently)."""
    known = set(known)
    unknown = set(values) - known
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")


def merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` merged in, mappings recursively (``override`` wins)."""
    out = copy.deepcopy(dict(base))
    for key, value in override.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def merged_yaml(name: str, path: str | Path | None = None, overrides: Mapping[str, Any] | None = None,
                what: str = "config") -> tuple[dict[str, Any], str]:
    """The packaged ``config/<name>``, ``path``'s keys merged over it, then ``overrides``; and the
    file to name in errors (``path`` when given)."""
    default = package_config_path(name)
    data = read_yaml_mapping(default, what)
    source = str(default)
    if path is not None:
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such config file")
        data = merge(data, read_yaml_mapping(path, what))
        source = str(path)
    return merge(data, overrides or {}), source


def load_yaml_config(cls: type, name: str, path: str | Path | None = None,
                     overrides: Mapping[str, Any] | None = None, what: str = "config") -> Any:
    """``cls`` from :func:`merged_yaml` by :func:`from_mapping`."""
    return from_mapping(cls, *merged_yaml(name, path, overrides, what))


def from_mapping(cls: type, values: Mapping[str, Any], source: str = "config", section: str = "") -> Any:
    """The dataclass ``cls`` from ``values``; ValueError naming ``source`` and the key on any problem."""
    if not isinstance(values, Mapping):
        raise ValueError(f"{source}: {'section ' + repr(section) if section else 'the config'} must be a mapping, "
                         f"got {type(values).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(values) - set(known)
    if unknown:
        where = f" in section {section!r}" if section else ""
        raise ValueError(f"{source}: unknown key(s) {sorted(unknown)}{where}; known: {sorted(known)}")
    hints = typing.get_type_hints(cls)
    kwargs = {key: _typed(hints[key], value, source, f"{section}.{key}" if section else key)
              for key, value in values.items()}
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{source}: {'section ' + repr(section) + ': ' if section else ''}{err}") from None


def _typed(hint: Any, value: Any, source: str, key: str) -> Any:
    """``value`` as the field type ``hint``: numbers from YAML's ints, floats and numeric strings."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        return _typed(hint, value, source, key)
    if dataclasses.is_dataclass(hint):
        return from_mapping(hint, value, source, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ValueError(f"{source}: {key} must be a list, got {value!r}")
        return tuple(_typed(args[0], v, source, f"{key}[{i}]") for i, v in enumerate(value))
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{source}: {key} must be true or false, got {value!r}")
        return value
    if hint in (int, float):
        return _number(hint, value, source, key)
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{source}: {key} must be a string, got {value!r}")
        return value
    if origin is dict or hint is dict:
        if not isinstance(value, Mapping):
            raise ValueError(f"{source}: {key} must be a mapping, got {value!r}")
        return dict(value)
    return value


def _number(hint: type, value: Any, source: str, key: str) -> int | float:
    """``value`` as an int or a float: YAML's ints, floats and numeric strings (it reads 1e-4, no dot, as a string)."""
    number = math.nan
    if not isinstance(value, bool):  # YAML's true is no number
        try:
            number = float(value)
        except (TypeError, ValueError):
            pass
    if hint is float:
        if math.isnan(number):
            raise ValueError(f"{source}: {key} must be a number, got {value!r}")
        return number
    if isinstance(value, str) or not math.isfinite(number) or number != int(number):
        raise ValueError(f"{source}: {key} must be an integer, got {value!r}")
    return int(number)
