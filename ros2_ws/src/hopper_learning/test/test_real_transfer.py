"""experiment real_transfer over ROS, short: one ground, two runs per cell, both paths.

The bundled feedback net and a zero-torque TVLG policy (k = K = 0: the leg folds and the robot sits
down) run as policy_node against driver_node + the CAN-level emulator; the test holds what a user of
the table relies on: a bag per run, a row per policy x path with its runs counted, PHVS finite, and a
robot that collapses counted as a fall on both paths. Needs the built workspace (colcon test).
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("hopper_msgs.msg")
pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]

from hopper_common.bag.read import read_bag  # noqa: E402
from hopper_common.policy.file import save_policy  # noqa: E402
from hopper_common.policy.tvlg import TvlgPolicy  # noqa: E402
from hopper_common.state import ACTION_DIM, STATE_DIM  # noqa: E402
from hopper_learning.experiments import run_experiment  # noqa: E402
from hopper_learning.experiments.common import Context, load_counts  # noqa: E402


def zero_torque_policy(path: Path, steps: int = 100) -> Path:
    policy = TvlgPolicy(np.zeros((steps, ACTION_DIM)), np.zeros((steps, ACTION_DIM, STATE_DIM)), np.zeros((steps, STATE_DIM)),
                        np.zeros((steps, ACTION_DIM, ACTION_DIM)), beyond_horizon="zero_torque", robot="real")
    return save_policy(path, policy)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_short_real_transfer_records_bags_and_counts_a_collapse_as_a_fall(tmp_path: Path) -> None:
    counts = load_counts(True, {"real_transfer.grounds": ["flat"], "real_transfer.runs": 2,
                                "real_transfer.duration_s": 1.0, "real_transfer.policies": ["feedback_net", "ilqr_x01"],
                                "real_transfer.paths": ["can", "physics", "link"]})
    zero = zero_torque_policy(tmp_path / "zero.policy.safetensors")
    ctx = Context(tmp_path / "out", {"ilqr_x01": zero}, counts, quick=True, workers=0, progress=False)
    output = run_experiment("real_transfer", ctx, tmp_path / "work")

    table = read_csv(tmp_path / "out" / "real_transfer.csv")
    assert {"policy", "ground", "path", "phvs_mean", "phvs_std", "runs", "falls"} <= set(table[0])
    cells = {(r["policy"], r["path"]): r for r in table}
    assert set(cells) == {(p, x) for p in ("feedback_net", "ilqr_x01") for x in ("can", "physics", "link")}
    for role in ("feedback_net", "ilqr_x01"):  # the in-process link is the can path without DDS: the same runs
        for column in ("phvs_mean", "phvs_true_mean", "falls", "falls_true", "hops_mean"):
            assert float(cells[(role, "link")][column]) == pytest.approx(float(cells[(role, "can")][column]), abs=1e-12), column
    assert all(r["ground"] == "flat" and r["runs"] == "2" for r in table)
    assert all(math.isfinite(float(r["phvs_mean"])) for r in table)
    for path in ("can", "physics"):
        assert cells[("ilqr_x01", path)]["falls"] == "2", cells[("ilqr_x01", path)]  # it sat down: a fall
        assert cells[("ilqr_x01", path)]["falls_true"] == "2"  # and the emulator's true states agree
        assert float(cells[("feedback_net", path)]["phvs_mean"]) > float(cells[("ilqr_x01", path)]["phvs_mean"])
    runs = read_csv(tmp_path / "out" / "real_transfer_runs.csv")
    can_runs = [r for r in runs if r["path"] == "can"]
    assert len(can_runs) == 4
    for r in can_runs:
        bag = read_bag(r["bag"])  # recorded over ROS: states, the commands answering them, the floor
        assert len(bag.by_topic("/hopper/state")) >= 100 and bag.by_topic("/hopper/command") and bag.by_topic("/hopper/terrain")
        if r["policy"] == "ilqr_x01":
            assert r["failure"] in ("knee_ground_contact", "hip_ground_contact")
    assert (tmp_path / "out" / "real_transfer.png").stat().st_size > 0
    assert output.findings["feedback_net/flat/can"]["runs"] == 2


def test_the_damping_axis_reaches_the_emulated_robot_and_the_table(tmp_path: Path) -> None:
    """Two true dampings, same emulator seed: the robot's true trajectories differ over CAN and in the
    physics, and the table has a row per damping with the new columns (oracle_phvs empty). At latency
    0 the states the driver published are the true ones of that instant (the default's are 4 ms old)."""
    from hopper_learning.cli.experiment import number_list
    from hopper_learning.graph_run import true_states

    counts = load_counts(True, {"real_transfer.grounds": ["flat"], "real_transfer.runs": 1,
                                "real_transfer.duration_s": 0.5, "real_transfer.policies": ["feedback_net"],
                                "real_transfer.damping": number_list("0.005,0.05", "--damping"),
                                "real_transfer.latency_ms": 0})
    ctx = Context(tmp_path / "out", {}, counts, quick=True, workers=0, progress=False)
    output = run_experiment("real_transfer", ctx, tmp_path / "work")

    table = read_csv(tmp_path / "out" / "real_transfer.csv")
    assert {"damping", "torque_scale", "oracle_phvs", "phvs_true_mean", "falls_true", "phvs_mean", "falls"} <= set(table[0])
    assert sorted((r["path"], float(r["damping"]), float(r["torque_scale"])) for r in table) == [
        (x, d, 1.0) for x in ("can", "physics") for d in (0.005, 0.05)]
    assert all(r["oracle_phvs"] in ("", "nan") for r in table)
    assert all(r["latency_ms"] == "0" for r in table)
    runs = read_csv(tmp_path / "out" / "real_transfer_runs.csv")
    bags = {float(r["damping"]): r["bag"] for r in runs if r["path"] == "can"}
    truth = {}
    for damping, bag in bags.items():
        stamps = np.array(sorted(m.message.header.stamp.sec * 10**9 + m.message.header.stamp.nanosec
                                 for m in read_bag(bag).by_topic("/hopper/emulator/true_state")))[:40]
        truth[damping] = true_states(Path(bag), stamps)
    assert truth[0.005].shape == truth[0.05].shape == (40, 7)
    measured = read_bag(bags[0.005]).by_topic("/hopper/state")[:40]
    angles = np.array([[m.message.phi_h, m.message.phi_k] for m in measured])
    assert np.max(np.abs(angles - truth[0.005][:, [2, 4]])) < 2e-3  # latency 0: the reading of that instant
    assert np.max(np.abs(truth[0.005][:, :6] - truth[0.05][:, :6])) > 1e-3  # the hidden truth changed the robot
    physics = {float(r["damping"]): float(r["phvs_true_mean"]) for r in table if r["path"] == "physics"}
    assert physics[0.005] != physics[0.05]
    assert (tmp_path / "out" / "real_transfer_damping.png").stat().st_size > 0
    assert "feedback_net/flat/can/damping=0.005,torque_scale=1" in output.findings


def test_a_bad_damping_list_is_named() -> None:
    from hopper_learning.cli.experiment import main

    assert main(["real_transfer", "--damping", "0.01,soft", "--out", "/nonexistent/x"]) == 2


def test_the_latency_is_a_whole_number_of_milliseconds_the_driver_takes() -> None:
    from hopper_learning.experiments.real_transfer import Truth, truths

    assert [t.driver_parameters() for t in truths(None, None, 2)] == [["-p", "emulator_latency_ms:=2"]]
    assert Truth().columns("can")["latency_ms"] == 4 and Truth(latency_ms=0).columns("physics")["latency_ms"] == 0
    for bad in (2.5, -1, 10, True):
        with pytest.raises(ValueError, match="latency_ms"):
            truths(None, None, bad)


def test_the_driver_settings_of_a_cell_are_driver_fields_checked_before_anything_runs() -> None:
    from hopper_learning.experiments.real_transfer import _driver_arguments, driver_config

    assert driver_config({"joint_limit_action": "clamp"}).joint_limit_action == "clamp"
    assert _driver_arguments({"joint_limit_action": "clamp", "hip_limits": (-0.7, 2.5)}) == [
        "-p", "joint_limit_action:=clamp", "-p", "hip_limits:=[-0.7,2.5]"]
    with pytest.raises(ValueError, match="unknown field.*limit_action"):
        driver_config({"limit_action": "clamp"})
    with pytest.raises(ValueError, match="joint_limit_action"):
        driver_config({"joint_limit_action": "ignore"})
