"""bag_view: a bag the recorder wrote becomes an MCAP with the live viewer's channels."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

ROS2 = shutil.which("ros2") or "ros2"
pytestmark = pytest.mark.ros


def test_bag_becomes_the_live_channels(tmp_path):
    from mcap.reader import make_reader

    from hopper_common.rollout_bag import write_rollout_bag
    from hopper_common.state import X0_1

    steps = 50
    states = np.tile(np.asarray(X0_1, dtype=float), (steps + 1, 1))
    states[:, 0] += np.linspace(0.0, 0.05, steps + 1)
    bag = tmp_path / "bag"
    write_rollout_bag(bag, states, np.zeros((steps, 2)), np.arange(steps + 1) * 10_000_000)
    out = tmp_path / "view.mcap"
    result = subprocess.run([ROS2, "run", "hopper_viz", "bag_view", str(bag), "-o", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    with out.open("rb") as stream:
        reader = make_reader(stream)
        channels = {c.topic: c for c in reader.get_summary().channels.values()}
        schemas = reader.get_summary().schemas
        counts: dict[str, int] = {}
        for _schema, channel, _message in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert schemas[channels["/hopper/state"].schema_id].name == "hopper_msgs/msg/HopperState"
    assert schemas[channels["/hopper/state"].schema_id].encoding == "ros2msg"
    assert schemas[channels["/hopper/transforms"].schema_id].name == "foxglove.FrameTransforms"
    assert counts["/hopper/state"] == steps + 1
    # no /joint_states in a rollout bag: the leg is posed from the states
    assert "/joint_states" not in counts and counts["/hopper/transforms"] == steps + 1, counts
    assert counts["/hopper/scene"] >= 1


def test_not_a_bag_is_a_one_line_error(tmp_path):
    result = subprocess.run([ROS2, "run", "hopper_viz", "bag_view", str(tmp_path)], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip() == f"bag_view: {tmp_path}: no .mcap file (expected a rosbag2 directory or an .mcap file)"
