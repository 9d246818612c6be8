"""learn_on_robot over ROS, short: two iterations of two runs on driver_node + the CAN-level emulator.

What a user of the command relies on: every sample is a bag of a run that policy_node answered with
the served TVLG policy (its /hopper/policy_output recorded), the fit saw exactly those runs, the
policy moved, and the robot time and run count are written down. Needs the built workspace.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("hopper_msgs.msg")
pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]

from hopper_common import topics  # noqa: E402
from hopper_common.bag.read import read_bag  # noqa: E402
from hopper_common.policy.file import load_policy  # noqa: E402
from hopper_common.testing import Launcher, Process, ros2_run  # noqa: E402
from hopper_learning.cli.learn_on_robot import main  # noqa: E402
from hopper_learning.tvlg import load_npz  # noqa: E402


def test_two_iterations_on_the_emulated_robot_learn_from_their_bags(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["--out", str(out), "--iterations", "2", "--samples", "2", "--eval-every", "1", "--quiet"]) == 0

    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == [1, 2] and all(r["n_rollouts"] == "2" for r in rows)
    for it in (1, 2):
        folder = out / "bags" / f"iter_{it:03d}"
        served = load_policy(folder / "policy.policy.safetensors")
        assert served.kind == "tvlg" and served.robot == "real"
        bags = sorted(folder.glob("rollout_*/bag"))
        assert len(bags) == 2
        for bag in bags:
            contents = read_bag(bag, [topics.STATE, topics.COMMAND, topics.POLICY_OUTPUT, topics.EMULATOR_TRUE_STATE])
            outputs = contents.by_topic(topics.POLICY_OUTPUT)
            assert len(contents.by_topic(topics.STATE)) >= 20 and len(outputs) >= 20
            assert all(m.message.policy.startswith("tvlg") for m in outputs)
            assert contents.by_topic(topics.EMULATOR_TRUE_STATE)  # the CAN-level emulator ran it
    first, second = load_npz(out / "policies" / "iter_000.npz"), load_npz(out / "policies" / "iter_002.npz")
    assert not np.allclose(first.k[:20], second.k[:20])
    record = json.loads((out / "robot_learning.json").read_text())
    # 2 x 2 samples over each iteration's horizon, a noise-free 1-s run per iteration and the final one.
    samples_s = sum(2 * int(r["horizon"]) * 0.01 for r in rows)
    assert record["runs"] == 7 and record["robot_time_s"] == pytest.approx(samples_s + 3 * 1.0)
    assert record["summary"]["x0"] == 1

    # A second run into the same folder is refused (runs are never overwritten).
    assert main(["--out", str(out), "--iterations", "1", "--samples", "2", "--quiet"]) == 2


@pytest.fixture
def robot_driver(processes: Launcher):
    """driver_node running as on the robot (started by the operator, not by the command); the
    emulated board stands in for the robot's bus, and its emulated operator holds the base at x0's
    height while the leg is held."""
    def start(hold_angles: str) -> Process:  # stopped with the test (the harness's processes)
        return processes(ros2_run("hopper_driver", "driver_node", "-p", "emulate:=true", "-p", f"hold_angles:={hold_angles}"),
                         "driver_node")

    return start


def test_on_the_robots_driver_every_run_waits_for_the_operator_and_starts_at_the_release(
        tmp_path: Path, robot_driver, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    robot_driver("[1.3, 2.3]")
    prompts: list[str] = []
    monkeypatch.setattr("builtins.input", lambda prompt="": prompts.append(prompt) or "")
    out = tmp_path / "run"
    status = main(["--out", str(out), "--iterations", "1", "--samples", "2", "--eval-every", "1", "--quiet",
                   "--robot-driver"])
    assert status == 0, f"{capsys.readouterr().err}\nprompts: {prompts}"
    record = json.loads((out / "robot_learning.json").read_text())
    assert record["robot"] == "real (its driver_node)" and record["runs"] == 4  # 2 samples, 2 evaluations
    # one go-ahead per run; a driver that latched safe mode while the leg lay between runs is re-armed
    # only on the operator's word
    assert sum("bring the base to h = 0.200 m" in p for p in prompts) == 4
    assert all("bring the base" in p or "confirm to re-arm the driver" in p for p in prompts)
    bags = sorted((out / "bags").glob("**/bag"))
    assert len(bags) == 4
    for bag in bags:
        states = read_bag(bag, [topics.STATE]).by_topic(topics.STATE)
        stamps = [m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec for m in states]
        # recorded from before the hold; the run itself (its 1 s or horizon) after the release
        assert len(stamps) > 20 + 10


def test_a_driver_holding_other_angles_is_refused(
        tmp_path: Path, robot_driver, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    robot_driver("[1.0, 2.0]")
    monkeypatch.setattr("builtins.input", lambda prompt="": "")
    assert main(["--out", str(tmp_path / "a"), "--iterations", "1", "--samples", "2", "--quiet", "--robot-driver"]) == 1
    assert "start it with -p hold_angles:=[1.3, 2.3]" in capsys.readouterr().err


def test_the_operator_stops_the_loop_and_the_leg_is_released(
        tmp_path: Path, robot_driver, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    robot_driver("[1.3, 2.3]")
    answers = iter(["", "q"])  # the first run goes, the second is stopped
    monkeypatch.setattr("builtins.input", lambda prompt="": next(answers))
    out = tmp_path / "run"
    assert main(["--out", str(out), "--iterations", "1", "--samples", "2", "--quiet", "--robot-driver"]) == 1
    assert "stopped: the operator stopped the run" in capsys.readouterr().err
    assert len(list((out / "bags").glob("iter_001/rollout_0/bag/*.mcap"))) == 1  # the finished run's bag stays
    rclpy.init()
    try:
        node = rclpy.create_node("hold_check")
        messages: list[str] = []
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                 lambda m: messages.extend(s.message for s in m.status if "driver" in s.name), 10)
        deadline = time.monotonic() + 20
        while len(messages) < 2 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        assert messages and "holding" not in messages[-1]
        node.destroy_node()
    finally:
        rclpy.shutdown()
