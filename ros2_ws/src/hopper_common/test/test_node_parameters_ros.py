"""The rclpy glue: what a node declares after checking, as ``ros2 param`` would see it."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

rclpy = pytest.importorskip("rclpy")
pytestmark = pytest.mark.ros
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from hopper_common.node_parameters import ParameterError, param  # noqa: E402
from hopper_common.node_parameters_ros import declare_node_parameters  # noqa: E402


@dataclass(frozen=True)
class Settings:
    rate_hz: float = param(100.0, "loop rate", minimum=0.0, exclusive_minimum=True)
    mode: str = param("a", choices=("a", "b"))
    topics: tuple[str, ...] = param(("/x",), item_kind=str)
    start: tuple[float, ...] = (0.2, 1.3)


@pytest.fixture(scope="module")
def context():
    rclpy.init()
    yield
    rclpy.shutdown()


def make_node(**overrides) -> Node:
    return Node("params_probe", parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_checked_values_are_declared_typed_described_and_read_only(context):
    node = make_node(rate_hz=50, topics=["/a", "/b"])  # an integer for a float parameter
    try:
        (settings,) = declare_node_parameters(node, Settings)
        assert settings == Settings(rate_hz=50.0, topics=("/a", "/b"))
        rate = node.get_parameter("rate_hz")
        assert rate.type_ == Parameter.Type.DOUBLE and rate.value == 50.0
        assert node.get_parameter("topics").value == ["/a", "/b"]
        assert list(node.get_parameter("start").value) == [0.2, 1.3]
        descriptor = node.describe_parameter("rate_hz")
        assert descriptor.type == ParameterType.PARAMETER_DOUBLE and descriptor.read_only
        assert descriptor.description == "loop rate" and descriptor.additional_constraints == "float: in (0, inf]"
        assert not node.set_parameters([Parameter("rate_hz", value=10.0)])[0].successful
    finally:
        node.destroy_node()


def test_bad_values_never_reach_rclpy(context):
    for overrides, words in (({"rate_hz": "abc"}, "parameter rate_hz is 'abc'"),
                             ({"modes": "a"}, "unknown parameter(s) modes; params_probe has rate_hz, mode")):
        node = make_node(**overrides)
        try:
            with pytest.raises(ParameterError, match=words.replace("(", r"\(").replace(")", r"\)")):
                declare_node_parameters(node, Settings)
            assert not node.has_parameter("rate_hz")
        finally:
            node.destroy_node()


def test_extra_values_apply_under_the_given_ones(context):
    node = make_node(mode="b")
    try:
        (settings,) = declare_node_parameters(node, Settings, extra={"mode": "a", "rate_hz": 5.0})
        assert settings.mode == "b" and settings.rate_hz == 5.0
    finally:
        node.destroy_node()
