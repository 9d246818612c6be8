"""learn_on_robot over ROS, short: two iterations of two runs on driver_node + the CAN-level emulator.

What a user of the command relies on: every sample is a bag of a run that policy_node answered with
the served TVLG policy (its /hopper/policy_output recorded), the fit saw exactly those runs, the
policy moved, and the robot time and run count are written down. Needs the built workspace.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("hopper_msgs.msg")
if shutil.which("ros2") is None:
    pytest.skip("no ros2 command: source scripts/env.sh after make setup", allow_module_level=True)

from hopper_common.dds import loopback_only  # noqa: E402

loopback_only(os.environ, domain_id=100 + (os.getpid() + 61) % 100)

from hopper_common import topics  # noqa: E402
from hopper_common.policy_file import load_policy  # noqa: E402
from hopper_common.rosbag2_read import read_bag  # noqa: E402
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
