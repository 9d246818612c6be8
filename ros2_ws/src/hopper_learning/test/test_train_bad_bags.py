"""train_policies on damaged bags, run as a user runs it: one line naming the bag and the problem, exit 2."""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

ROS2 = shutil.which("ros2") or "ros2"
pytestmark = pytest.mark.ros


def _bag(path: Path) -> Path:
    from hopper_common.bag.rollout import write_rollout_bag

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


def _train(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, "run", "hopper_learning", "train_policies", *args], capture_output=True, text=True,
                          timeout=timeout)


def _one_line(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 2, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    return line


def test_a_missing_bag_or_an_empty_folder_is_one_line_and_exit_2(tmp_path: Path) -> None:
    out = tmp_path / "out"
    line = _one_line(_train("--bags", str(tmp_path / "nope"), "--out", str(out)))
    assert line == f"train_policies: {tmp_path / 'nope'}: no such bag or directory"
    (tmp_path / "empty").mkdir()
    line = _one_line(_train("--bags", str(tmp_path / "empty"), "--out", str(out)))
    assert line == f"train_policies: {tmp_path / 'empty'}: neither a bag nor a directory of bags"
    assert not out.exists()


def test_an_unwritable_out_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "bag")
    line = _one_line(_train("--bags", str(bag), "--out", "/proc/nope"))
    assert line.startswith("train_policies: cannot write into /proc/nope: "), line




def test_a_full_disk_is_one_line_and_exit_2_and_keeps_what_was_written(tmp_path: Path, small_disk: Path) -> None:
    bags = tmp_path / "bags"
    for i in range(3):
        _bag(bags / f"b{i}")
    (small_disk / "filler").write_bytes(b"\0" * (1024 * 1024 - 96 * 1024))  # ~96 KiB left: a net, not the rest
    out = small_disk / "out"
    result = _train("--bags", str(bags), "--out", str(out), "--batches", "2", "--max-noise-level", "all")
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
    line = result.stderr.strip().splitlines()[-1]  # after the training's progress bars
    assert line.startswith(f"train_policies: cannot write into {out}: No space left on device"), line
    if any(out.iterdir()):
        assert line.endswith("; the files written so far stay there"), line


def test_a_second_live_run_into_the_same_out_exits_2_naming_the_first(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    for i in range(3):
        _bag(bags / f"b{i}")
    out = tmp_path / "out"
    common = ("--bags", str(bags), "--out", str(out), "--max-noise-level", "all", "--only", "torque_net")
    first = subprocess.Popen([ROS2, "run", "hopper_learning", "train_policies", *common, "--batches", "3000"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lock = out / ".run.lock"
        deadline = time.monotonic() + 120
        while not (lock.exists() and lock.read_text().strip()):
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()
            time.sleep(0.05)
        second = _train(*common, "--batches", "10")
        first_out, first_err = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            first.kill()
    line = _one_line(second)
    assert line.startswith(f"train_policies: {out} is in use by another live run (pid {first.pid}, started "), line
    assert "train_policies --bags" in line, line
    assert first.returncode == 0, first_err
    files = {p.name for p in out.iterdir()}
    assert "torque_net.policy.safetensors" in files and ".run.lock" not in files, files
    # Once the first has finished, the folder is its run: a later run is refused as before.
    assert "exists and is not empty" in _one_line(_train(*common, "--batches", "10"))
