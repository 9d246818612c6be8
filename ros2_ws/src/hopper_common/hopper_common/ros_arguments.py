"""The ROS arguments of a node's command line, checked before rclpy parses them (pure Python, no rclpy).

rclpy.init hands ``--ros-args ... [--]`` to rcl, whose answer to a mistake is an ``RCLError`` with a
traceback: ``-p noequals``, a ``--params-file`` that is missing, unreadable or not YAML.
:func:`check_ros_arguments` finds these first and raises :class:`RosArgumentError` with one line
naming the argument, the file or the key. It also returns warnings for what rcl accepts silently
but the user did not mean: a parameter file none of whose node keys match a node of this process
(``sim_node:`` while the node is ``/hopper_sim``) is applied to nothing.

Node keys follow rcl's rules: ``/**`` and ``**`` match every node, ``*`` one name, ``**`` any run of
namespaces; a key without a leading ``/`` is taken from the root; nested namespaces may also be
written as nested mappings. :mod:`hopper_common.ros_init` is the rclpy glue.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import yaml

from .node_parameters import ParameterError

PARAMETERS_KEY = "ros__parameters"
# rcl's ROS options that take a value, and the flags (rcl/arguments.h, Jazzy).
_VALUE_OPTIONS = frozenset({"-p", "--param", "-r", "--remap", "--params-file", "-e", "--enclave",
                            "--log-level", "--log-file-name", "--log-config-file"})
_FLAGS = frozenset({f"--{state}-{what}-logs" for state in ("enable", "disable") for what in ("rosout", "stdout", "external-lib")})


class RosArgumentError(ParameterError):
    """A ROS argument rcl would refuse with a traceback; the message is one line naming it."""


@dataclass
class RosArguments:
    """What the command line's ROS arguments say (only what is checked here)."""

    params: list[str] = field(default_factory=list)
    params_files: list[str] = field(default_factory=list)
    remaps: list[str] = field(default_factory=list)


def split_ros_arguments(argv: Sequence[str]) -> RosArguments:
    """The ROS options of ``argv`` (every ``--ros-args`` block up to ``--``); raises on a malformed one."""
    found = RosArguments()
    inside = False
    tokens = list(argv)
    i = 0
    while i < len(tokens):
        token = tokens[i]
        i += 1
        if token == "--ros-args":
            inside = True
        elif not inside:
            continue
        elif token == "--":
            inside = False
        elif token in _FLAGS:
            continue
        elif token in _VALUE_OPTIONS:
            if i >= len(tokens) or tokens[i] in ("--", "--ros-args"):
                raise RosArgumentError(f"ROS argument {token} needs a value")
            value = tokens[i]
            i += 1
            _collect(found, token, value)
        else:
            raise RosArgumentError(f"unknown ROS argument {token!r} (after --ros-args; end them with -- before "
                                   "the node's own arguments)")
    return found


def _collect(found: RosArguments, option: str, value: str) -> None:
    if option in ("-p", "--param"):
        found.params.append(_checked_param(value))
    elif option == "--params-file":
        found.params_files.append(value)
    elif option in ("-r", "--remap"):
        if ":=" not in value:
            raise RosArgumentError(f"ROS argument {option} {value!r}: expected FROM:=TO")
        found.remaps.append(value)


def _checked_param(value: str) -> str:
    name, sep, raw = value.partition(":=")
    if not sep or not name:
        raise RosArgumentError(f"ROS argument -p {value!r}: expected NAME:=VALUE (e.g. -p rate_hz:=100.0)")
    try:
        yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise RosArgumentError(f"ROS argument -p {value!r}: the value is not YAML ({_first_line(error)})") from None
    return value


def _first_line(error: Exception) -> str:
    return " ".join(str(error).split())


def node_keys(path: str) -> list[str]:
    """The node keys of a ROS parameter file (``ns/name`` paths of the ``ros__parameters`` blocks);
    raises :class:`RosArgumentError` naming the file for anything rcl cannot load."""
    file = Path(path)
    if not file.is_file():
        raise RosArgumentError(f"--params-file {path}: no such file" if not file.exists() else f"--params-file {path}: not a file")
    try:
        document = yaml.safe_load(file.read_text(encoding="utf-8"))
    except OSError as error:
        raise RosArgumentError(f"--params-file {path}: cannot read it ({error.strerror})") from None
    except UnicodeDecodeError:
        raise RosArgumentError(f"--params-file {path}: not a text (UTF-8) file") from None
    except yaml.YAMLError as error:
        raise RosArgumentError(f"--params-file {path}: not YAML ({_first_line(error)})") from None
    if not isinstance(document, dict) or not document:
        raise RosArgumentError(f"--params-file {path}: expected a mapping NODE: {{{PARAMETERS_KEY}: {{NAME: VALUE}}}}, "
                               f"got {type(document).__name__}")
    keys: list[str] = []
    _walk(path, document, [], keys)
    return keys


def _walk(path: str, mapping: dict[Any, Any], prefix: list[str], keys: list[str]) -> None:
    for key, value in mapping.items():
        where = "/".join(prefix + [str(key)])
        if not isinstance(value, dict):
            raise RosArgumentError(f"--params-file {path}: {where} must map to {{{PARAMETERS_KEY}: ...}}, got {value!r}")
        if PARAMETERS_KEY in value:
            if not isinstance(value[PARAMETERS_KEY], dict):
                raise RosArgumentError(f"--params-file {path}: {where}/{PARAMETERS_KEY} must be a mapping NAME: VALUE")
            keys.append(where)
        else:
            _walk(path, value, prefix + [str(key)], keys)


def key_matches(key: str, fully_qualified_name: str) -> bool:
    """Does the parameter-file node key ``key`` apply to the node ``/ns/name`` (rcl's wildcards)?"""
    parts = [part for part in key.strip("/").split("/") if part]
    pattern = ""
    for part in parts:
        if part == "**":
            pattern += "(/[^/]+)*"
        else:
            pattern += "/" + re.escape(part).replace(r"\*", "[^/]*")
    return re.fullmatch(pattern, fully_qualified_name) is not None


def node_name_after_remaps(node_name: str, namespace: str, remaps: Sequence[str]) -> str:
    """``/ns/name`` of the node once ``-r __node:=`` / ``-r __ns:=`` (also ``NODE:__node:=``) applied."""
    name, ns = node_name, namespace
    for remap in remaps:
        source, _, target = remap.partition(":=")
        owner, sep, what = source.rpartition(":")
        if sep and owner != node_name:
            continue
        if what == "__node":
            name = target
        elif what == "__ns":
            ns = target
    ns = "/" + ns.strip("/")
    return (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name


def check_ros_arguments(argv: Sequence[str], node_names: Sequence[str], namespace: str = "/") -> list[str]:
    """Check the ROS arguments of ``argv`` for a process whose nodes are ``node_names``; returns
    warnings (one line each) and raises :class:`RosArgumentError` for what rcl would refuse."""
    found = split_ros_arguments(argv)
    names = [node_name_after_remaps(name, namespace, found.remaps) for name in node_names]
    warnings = []
    for path in found.params_files:
        keys = node_keys(path)
        if not any(key_matches(key, name) for key in keys for name in names):
            warnings.append(f"--params-file {path}: its node keys ({', '.join(keys)}) match no node of this process "
                            f"({', '.join(names)}): its parameters are ignored")
    return warnings


__all__: Sequence[str] = ("RosArgumentError", "check_ros_arguments", "key_matches", "node_keys", "split_ros_arguments")
