"""The ROS arguments of a node's command line, checked before rcl sees them."""

from __future__ import annotations

from pathlib import Path

import pytest

from hopper_common.ros_arguments import RosArgumentError, check_ros_arguments, key_matches, node_keys, split_ros_arguments


def test_parameters_files_and_remaps_are_collected_inside_ros_args_only() -> None:
    found = split_ros_arguments(["node", "-p", "x", "--ros-args", "-p", "a:=1", "--params-file", "f.yaml",
                                 "-r", "__node:=n", "--enable-rosout-logs", "--", "-p", "junk"])
    assert found.params == ["a:=1"] and found.params_files == ["f.yaml"] and found.remaps == ["__node:=n"]


@pytest.mark.parametrize(("argv", "words"), [
    (["--ros-args", "-p", "noequals"], "ROS argument -p 'noequals': expected NAME:=VALUE"),
    (["--ros-args", "-p", ":=3"], "expected NAME:=VALUE"),
    (["--ros-args", "-p", "a:=[1,"], "ROS argument -p 'a:=[1,': the value is not YAML"),
    (["--ros-args", "--params-file"], "ROS argument --params-file needs a value"),
    (["--ros-args", "-r", "nothing"], "expected FROM:=TO"),
    (["--ros-args", "--bogus"], "unknown ROS argument '--bogus'"),
])
def test_malformed_ros_arguments_are_one_line(argv: list[str], words: str) -> None:
    with pytest.raises(RosArgumentError, match=None) as error:
        check_ros_arguments(argv, ["n"])
    assert words in str(error.value) and "\n" not in str(error.value)


def test_a_params_file_that_rcl_cannot_load_names_the_file(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.yaml"
    garbage.write_bytes(b"\x00\xff{{: [\n")
    not_yaml = tmp_path / "bad.yaml"
    not_yaml.write_text("n: {ros__parameters: [1, 2\n")
    no_block = tmp_path / "flat.yaml"
    no_block.write_text("rate_hz: 3\n")
    for path, words in [(tmp_path / "missing.yaml", "no such file"), (tmp_path, "not a file"),
                        (garbage, "not a text (UTF-8) file"), (not_yaml, "not YAML"),
                        (no_block, "rate_hz must map to {ros__parameters: ...}, got 3")]:
        with pytest.raises(RosArgumentError) as error:
            node_keys(str(path))
        assert str(error.value).startswith(f"--params-file {path}: ") and words in str(error.value), error.value


def test_node_keys_follow_rcl_wildcards_and_nesting(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters: {a: 1}\nns:\n  inner:\n    ros__parameters: {b: 2}\n")
    assert node_keys(str(path)) == ["/**", "ns/inner"]
    assert key_matches("/**", "/hopper_sim") and key_matches("**", "/ns/deep/x")
    assert key_matches("hopper_sim", "/hopper_sim") and key_matches("/hopper_sim", "/hopper_sim")
    assert not key_matches("sim_node", "/hopper_sim") and not key_matches("hopper_sim", "/ns/hopper_sim")
    assert key_matches("/ns/*", "/ns/hopper_sim") and key_matches("/**/hopper_sim", "/a/b/hopper_sim")
    assert key_matches("hopper_*", "/hopper_sim") and not key_matches("/ns/*", "/ns/a/b")


def test_a_params_file_for_no_node_of_the_process_warns(tmp_path: Path) -> None:
    path = tmp_path / "sim.yaml"
    path.write_text("sim_node:\n  ros__parameters: {rate_hz: 50.0}\n")
    warnings = check_ros_arguments(["--ros-args", "--params-file", str(path)], ["hopper_sim"])
    assert warnings == [f"--params-file {path}: its node keys (sim_node) match no node of this process (/hopper_sim): "
                        "its parameters are ignored"]
    # The node renamed to what the file says: it applies.
    assert check_ros_arguments(["--ros-args", "--params-file", str(path), "-r", "__node:=sim_node"], ["hopper_sim"]) == []
    assert check_ros_arguments(["--ros-args", "-r", "__ns:=/robot", "--params-file", str(path)], ["sim_node"]) != []
