"""train_policies on damaged bags, run as a user runs it: one line naming the bag and the problem, exit 2."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

ROS2 = shutil.which("ros2") or "ros2"
pytestmark = pytest.mark.ros


def _bag(path: Path) -> Path:
    from hopper_common.rollout_bag import write_rollout_bag

    rng = np.random.default_rng(0)
    steps = 60
    states = rng.normal(size=(steps + 1, 7))
    states[:, 6] = 0.0
    terms = dict(k=rng.normal(size=(steps, 2)), K=rng.normal(size=(steps, 2, 7)), x_desired=rng.normal(size=(steps, 7)))
    return write_rollout_bag(path, states, rng.normal(size=(steps, 2)), np.arange(steps + 1, dtype=np.int64) * 10_000_000,
                             policy_terms=terms)


def _invert_64_bytes(bag: Path) -> None:
    mcap = bag / f"{bag.name}.mcap"
    data = bytearray(mcap.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 64] = bytes(255 - b for b in data[middle:middle + 64])
    mcap.write_bytes(bytes(data))


def _garbage_metadata(bag: Path) -> None:
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {storage_identifier: mcap, relative_file_paths: 7}")


def _empty_mcap(bag: Path) -> None:
    (bag / f"{bag.name}.mcap").write_bytes(b"")


def _bad_magic(bag: Path) -> None:
    mcap = bag / f"{bag.name}.mcap"
    mcap.write_bytes(b"NOTMCAP!" + mcap.read_bytes()[8:])


@pytest.mark.parametrize("damage, problem", [
    (_invert_64_bytes, "fails its CRC"),
    (_garbage_metadata, "metadata.yaml lists no relative_file_paths"),
    (_empty_mcap, "not an MCAP file"),
    (_bad_magic, "not an MCAP file"),
])
def test_a_damaged_bag_is_one_line_and_exit_2(tmp_path: Path, damage, problem: str) -> None:
    bag = _bag(tmp_path / "bag")
    damage(bag)
    out = tmp_path / "out"
    result = subprocess.run([ROS2, "run", "hopper_learning", "train_policies", "--bags", str(bag), "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith(f"train_policies: {bag}") and problem in line, line
    assert not out.exists()
