"""The one way nodes check their parameters (pure core; the nodes' own tests start them)."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from hopper_common.node_parameters import (
    ParameterError,
    check_parameter_groups,
    check_parameters,
    declared_defaults,
    param,
    parameter_specs,
)


@dataclass(frozen=True)
class Example:
    rate_hz: float = param(100.0, "loop rate", minimum=0.0, exclusive_minimum=True, maximum=1000.0)
    seed: int = param(0, minimum=0)
    mode: str = param("realtime", choices=("realtime", "lockstep"))
    verbose: bool = False
    start: tuple[float, ...] = param((0.2, 0.0, 1.3), lengths=(3,))
    topics: tuple[str, ...] = param((), item_kind=str)


@dataclass(frozen=True)
class Other:
    limit: float = 1.0

    def __post_init__(self) -> None:
        if self.limit > 2.0:
            raise ValueError("limit must be <= 2")


def test_defaults_when_nothing_is_given() -> None:
    assert check_parameters(Example, {}, "n") == Example()
    assert declared_defaults(Example) == {"rate_hz": 100.0, "seed": 0, "mode": "realtime", "verbose": False,
                                          "start": [0.2, 0.0, 1.3], "topics": []}


def test_values_are_typed_an_integer_is_a_float_lists_become_tuples() -> None:
    s = check_parameters(Example, {"rate_hz": 50, "start": [1, 2.5, 3], "topics": ["/a"], "verbose": True}, "n")
    assert s.rate_hz == 50.0 and isinstance(s.rate_hz, float)
    assert s.start == (1.0, 2.5, 3.0) and s.topics == ("/a",) and s.verbose is True


def test_empty_list_as_rclpy_hands_it_over() -> None:
    assert check_parameters(Example, {"topics": None}, "n").topics == ()


@pytest.mark.parametrize(
    ("given", "words"),
    [
        ({"rate_hzz": 1.0}, "unknown parameter(s) rate_hzz; n has rate_hz, seed"),
        ({"rate_hz": "abc"}, "parameter rate_hz is 'abc' (str), expected float"),
        ({"rate_hz": -1.0}, "parameter rate_hz is -1.0, expected float: in (0, 1000]"),
        ({"rate_hz": 0.0}, "parameter rate_hz is 0.0"),
        ({"rate_hz": 1e9}, "parameter rate_hz is 1000000000.0"),
        ({"rate_hz": float("nan")}, "parameter rate_hz is nan: expected a finite number"),
        ({"rate_hz": True}, "parameter rate_hz is True (bool)"),
        ({"seed": -1}, "parameter seed is -1, expected int: in [0, inf]"),
        ({"seed": 2.5}, "parameter seed is 2.5 (float), expected int"),
        ({"seed": True}, "parameter seed is True (bool), expected int"),
        ({"mode": "fast"}, "parameter mode is 'fast', expected str: one of realtime, lockstep"),
        ({"verbose": 1}, "parameter verbose is 1 (int), expected bool"),
        ({"start": [1.0, 2.0]}, "parameter start has 2 values, expected list of float: length 3"),
        ({"start": 3.0}, "parameter start is 3.0, expected list of float"),
        ({"start": [1.0, "x", 2.0]}, "parameter start is 'x' (str)"),
        ({"mode": ["a"]}, "parameter mode is a list, expected str"),
    ],
)
def test_bad_values_are_refused_in_one_line_naming_the_parameter(given: dict, words: str) -> None:
    with pytest.raises(ParameterError) as info:
        check_parameters(Example, given, "n")
    message = str(info.value)
    assert words in message and "\n" not in message


def test_ros_builtin_parameters_are_not_unknown() -> None:
    assert check_parameters(Example, {"use_sim_time": True, "qos_overrides./x.publisher.depth": 5}, "n") == Example()


def test_groups_share_one_unknown_check_and_the_dataclass_checks_its_own_ranges() -> None:
    example, other = check_parameter_groups((Example, Other), {"seed": 3, "limit": 1.5}, "n")
    assert example.seed == 3 and other.limit == 1.5
    with pytest.raises(ParameterError, match="unknown parameter.s. nope; n has rate_hz.*limit"):
        check_parameter_groups((Example, Other), {"nope": 1}, "n")
    with pytest.raises(ParameterError, match="^n parameters: limit must be <= 2$"):
        check_parameter_groups((Example, Other), {"limit": 3.0}, "n")


def test_specs_read_from_the_dataclass() -> None:
    specs = {s.name: s for s in parameter_specs(Example)}
    assert specs["start"].is_list and specs["start"].kind is float
    assert specs["topics"].kind is str and specs["verbose"].kind is bool
    assert specs["rate_hz"].summary() == "float: in (0, 1000]"


def test_runtime_update_by_the_start_up_rules() -> None:
    from hopper_common.node_parameters import check_runtime_update

    running = check_parameters(Example, {"rate_hz": 50.0}, "n")
    changed = check_runtime_update(running, {"rate_hz": 200}, ("rate_hz", "seed"), "n")  # an int is a fine float
    assert changed == Example(rate_hz=200.0) and isinstance(changed.rate_hz, float)
    with pytest.raises(ParameterError, match=r"parameter rate_hz is 2000.0, expected float: in \(0, 1000\]"):
        check_runtime_update(running, {"rate_hz": 2000.0}, ("rate_hz",), "n")
    with pytest.raises(ParameterError, match="parameter mode is read at start-up only .*changeable while running: rate_hz"):
        check_runtime_update(running, {"mode": "lockstep"}, ("rate_hz",), "n")
    with pytest.raises(ParameterError, match="unknown parameter rate; n has rate_hz"):
        check_runtime_update(running, {"rate": 1.0}, ("rate_hz",), "n")
    with pytest.raises(ParameterError, match="n parameters: limit must be <= 2"):  # the dataclass's own check
        check_runtime_update(Other(), {"limit": 3.0}, ("limit",), "n")
