"""``ros2 bag info`` on whole and damaged bags: counts from the MCAP itself, one-line errors, exit codes."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

ROS2 = shutil.which("ros2") or "ros2"
pytestmark = pytest.mark.ros


def ros2(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, *args], capture_output=True, text=True, timeout=60)


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    from hopper_common.bag.rollout import write_rollout_bag

    states = np.zeros((101, 7))
    return write_rollout_bag(tmp_path / "bag", states, np.zeros((100, 2)), np.arange(101, dtype=np.int64) * 10_000_000)


def counts(stdout: str) -> dict[str, int]:
    lines = [line for line in stdout.splitlines() if "Topic: " in line]
    return {line.split("Topic: ")[1].split(" |")[0]: int(line.split("Count: ")[1].split(" |")[0]) for line in lines}


def one_line_error(result: subprocess.CompletedProcess, code: int, text: str) -> None:
    assert result.returncode == code, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert text in line, line


def test_info_of_a_whole_bag(bag: Path) -> None:
    info = ros2("bag", "info", str(bag))
    assert info.returncode == 0 and info.stderr == ""
    assert counts(info.stdout) == {"/hopper/state": 101, "/hopper/command": 100}
    assert "Messages:          201" in info.stdout and "Duration:          1.000000000s" in info.stdout


def test_info_counts_what_a_cut_mcap_holds_not_what_metadata_says(bag: Path) -> None:
    from hopper_common.bag.rollout import HOPPER_STATE_TYPE, hopper_typestore
    from hopper_common.bag.write import BagWriter

    store = hopper_typestore()
    long_bag = bag.parent / "long"
    with BagWriter(long_bag, typestore=store, chunk_duration_s=0.1) as writer:
        writer.add_topic("/hopper/state", HOPPER_STATE_TYPE)
        State, Header, Time = (store.types[t] for t in (HOPPER_STATE_TYPE, "std_msgs/msg/Header",
                                                        "builtin_interfaces/msg/Time"))
        for i in range(100):
            writer.write("/hopper/state", State(header=Header(stamp=Time(0, i * 10_000_000), frame_id=""), h=0.0,
                                                h_dot=0.0, phi_h=0.0, phi_h_dot=0.0, phi_k=0.0, phi_k_dot=0.0,
                                                contact=False, foot_force=0.0, robot_id="hopper"), i * 10_000_000)
    mcap = long_bag / "long.mcap"
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    info = ros2("bag", "info", str(long_bag))
    assert info.returncode == 1
    held = counts(info.stdout)["/hopper/state"]
    assert 0 < held < 100  # metadata.yaml says 100
    assert "damaged: long.mcap is truncated or corrupt" in info.stderr and "Traceback" not in info.stderr


def test_info_of_damaged_files_is_one_line(bag: Path) -> None:
    metadata = bag / "metadata.yaml"
    text = metadata.read_text()
    info = yaml.safe_load(text)
    del info["rosbag2_bagfile_information"]["starting_time"]
    metadata.write_text(yaml.safe_dump(info))
    result = ros2("bag", "info", str(bag))  # the MCAP says when it starts
    assert result.returncode == 0 and "Start:             Jan 01 1970 00:00:00.000000000" in result.stdout

    metadata.write_bytes(bytes(range(256)))
    one_line_error(ros2("bag", "info", str(bag)), 2, "bag: metadata.yaml is unreadable")
    metadata.write_text(text)

    mcap = bag / "bag.mcap"
    content = mcap.read_bytes()
    mcap.write_bytes(b"")
    one_line_error(ros2("bag", "info", str(bag)), 2, "bag.mcap: not an MCAP file")
    mcap.write_bytes(b"\x89MCAX0\r\n" + content[8:])
    one_line_error(ros2("bag", "info", str(bag)), 2, "bag.mcap: not an MCAP file")
    flipped = bytearray(content)
    flipped[len(flipped) // 3] ^= 0x01
    mcap.write_bytes(bytes(flipped))
    damaged = ros2("bag", "info", str(bag))
    assert damaged.returncode == 1 and "fails its CRC" in damaged.stderr
    assert sum(counts(damaged.stdout).values()) < 201
