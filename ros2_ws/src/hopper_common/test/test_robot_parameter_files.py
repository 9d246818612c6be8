"""Per-joint damping, the unknown damping of the `real` set, and parameter files as robot sets."""

from __future__ import annotations

from pathlib import Path

import pytest

from hopper_common.robot import REAL, SIM, load_robot_file, robot_file_text, robot_parameters


def test_the_sets_have_a_damping_per_joint_and_the_real_one_is_marked_unknown() -> None:
    assert SIM.joint_damping == (0.05, 0.05) and SIM.damping_known
    assert REAL.joint_damping == (0.05, 0.05) and not REAL.damping_known
    # It says where a value comes from instead.
    assert "simulator's guess" in REAL.damping_source and "identify" in REAL.damping_source
    assert "randomised over [0.005, 0.03]" in REAL.damping_source


def test_one_damping_value_is_both_joints_and_a_bad_one_is_refused() -> None:
    assert REAL.with_overrides({"joint_damping": 0.02}).joint_damping == (0.02, 0.02)
    assert REAL.with_overrides({"joint_damping": [0.01, 0.02]}).joint_damping == (0.01, 0.02)
    for bad in ([0.01], [0.01, -0.1], [float("nan"), 0.01], "a"):
        with pytest.raises(ValueError, match="joint_damping"):
            REAL.with_overrides({"joint_damping": bad})


def test_a_parameter_file_round_trips_and_loads_where_a_set_name_is_accepted(tmp_path: Path) -> None:
    robot = REAL.with_overrides({"joint_damping": (0.0123, 0.0087), "damping_source": "unknown: identified (test)"})
    path = tmp_path / "robot.yaml"
    path.write_text(robot_file_text(robot, "real", "a comment\nover two lines"))
    text = path.read_text()
    assert text.startswith("# a comment\n# over two lines\n") and "base: real" in text
    assert "hip_mass" not in text  # only what differs from the base
    loaded = robot_parameters(str(path))
    assert loaded == robot and loaded.name == "real"  # the base's name: its recipes and bundles apply
    assert robot_parameters(str(path)).to_dict()["joint_damping"] == [0.0123, 0.0087]


def test_a_file_without_a_source_says_the_damping_comes_from_it(tmp_path: Path) -> None:
    path = tmp_path / "r.yaml"
    path.write_text("robot:\n  base: real\n  joint_damping: [0.01, 0.02]\n")
    robot = load_robot_file(path)
    assert robot.joint_damping == (0.01, 0.02) and robot.damping_source == f"unknown: from the parameter file {path}"


@pytest.mark.parametrize("text, message", [
    ("robot: [1, 2]\n", "needs a mapping 'robot'"),
    ("robot:\n  base: moon\n", "robot.base must be one of"),
    ("robot:\n  base: real\n  joint_dampng: 0.01\n", r"unknown key\(s\) robot.\['joint_dampng'\]"),
    ("robot:\n  base: real\n  max_torque: strong\n", "robot.max_torque has the wrong type"),
    ("robot:\n  base: real\n  joint_damping: [0.01, 0.02, 0.03]\n", "joint_damping must be one number or"),
    ("robot: {base: real\n", "cannot read it"),
])
def test_a_bad_parameter_file_is_one_error_naming_the_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        robot_parameters(str(path))
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_a_missing_file_and_an_unknown_name_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="cannot read it"):
        robot_parameters(str(tmp_path / "none.yaml"))
    with pytest.raises(ValueError, match=r"choose one of \['real', 'sim'\] or a parameter file"):
        robot_parameters("moon")


def test_a_policy_for_a_parameter_file_names_its_base_set(tmp_path: Path) -> None:
    """What a policy file records: the set whose limits it obeys, not a path of the training machine."""
    from hopper_common.policy.pd_hop import PdHopPolicy

    path = tmp_path / "robot.yaml"
    path.write_text("robot:\n  base: real\n  joint_damping: [0.01, 0.02]\n")
    policy = PdHopPolicy(robot=str(path))
    assert policy.robot == "real" and policy.torque_limit == REAL.nominal_torque_limit
