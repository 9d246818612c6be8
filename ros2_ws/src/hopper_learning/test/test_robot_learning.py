"""The loop on the `real` parameter set, and its offline step from bags (no ROS graph needed)."""

from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_directory

from hopper_common.policy.file import load_policy, make_provenance, read_policy_file, save_policy
from hopper_learning.cli.next_policy import main as next_policy_main
from hopper_learning.loop.on_robot import next_policy_from_bags, policy_noise_variance
from hopper_learning.loop.optimize import config_from_mapping, load_config, optimize
from hopper_learning.pipeline.config import load_pipeline_config, robot_optimize_config
from hopper_learning.tvlg import load_npz, pd_hold_policy

MSG_DIR = Path(__file__).resolve().parents[2] / "hopper_msgs" / "msg"


def short_config(**sections):
    base = {"run": {"iterations": 3, "samples": 3, "trajectory_steps": 30, "eval_samples": 0},
            "horizon": {"initial": 20, "maximum": 30, "step": 5}}
    for key, value in sections.items():
        base[key] = {**base.get(key, {}), **value}
    return config_from_mapping(base)


def test_the_real_robot_config_resolves_its_own_torque_limit_and_horizon_rule():
    real = load_config(robot_optimize_config("real"))
    assert real.simulator.robot == "real" and real.robot.max_torque == 0.675
    assert np.isclose(real.ilqr.torque_limit, 0.9 * 0.675)  # Section II-C: 90 % of the robot's limit
    assert real.horizon.min_base_height < load_config().horizon.min_base_height
    assert np.isclose(load_config().ilqr.torque_limit, 0.9 * 1.3)
    with pytest.raises(ValueError, match="simulator.robot.*unknown robot parameter set 'moon'"):
        config_from_mapping({"simulator": {"robot": "moon"}, "ilqr": {"torque_limit": None}})


def test_the_real_preset_of_the_pipeline_applies_to_robots_based_on_real_and_to_no_other(tmp_path):
    """pipeline.yaml's ``real`` section (the collapse-visible horizon, teachers sampled over their optimised
    steps) reaches the `real` set and parameter files based on it, never the sim recipe, and --fast stacks on it."""
    from dataclasses import replace

    from hopper_common.robot import SIM, robot_file_text

    sim = load_pipeline_config()
    assert sim.optimize[1].simulator.fall_height == 0.1 and not sim.distill.optimised_steps_only
    assert "fall_height" not in sim.stage_config("ilqr_x01")["simulator"]  # the sim fingerprints do not move
    assert "optimised_steps_only" not in sim.stage_config("data")
    shipped = Path(get_package_share_directory("hopper_learning")) / "config" / "robot_real_midpoint.yaml"
    other = tmp_path / "robot.yaml"
    other.write_text(robot_file_text(replace(SIM, joint_damping=(0.02, 0.02)), "sim"))
    for robot in ("real", str(shipped)):
        config = load_pipeline_config(fast=True, overrides={"robot": robot})
        assert all(c.simulator.fall_height is None for c in config.optimize.values()), robot
        assert config.distill.optimised_steps_only and config.optimize[1].run.iterations == 40, robot
    assert load_pipeline_config(overrides={"robot": str(shipped)}).optimize[2].robot.joint_damping == (0.012, 0.012)
    assert load_pipeline_config(overrides={"robot": str(other)}).optimize[1].simulator.fall_height == 0.1


def test_pipeline_robot_real_reaches_every_stage_and_keeps_sim_fingerprints():
    sim, real = load_pipeline_config(), load_pipeline_config(overrides={"robot": "real"})
    assert real.robot == "real" and real.distill.robot == "real" and real.train.robot == "real"
    assert all(c.simulator.robot == "real" and np.isclose(c.ilqr.torque_limit, 0.6075) for c in real.optimize.values())
    assert real.stage_config("evaluation")["robot"] == "real"
    # Runs made before the robot key existed were sim runs: their stage fingerprints do not move.
    assert "robot" not in sim.stage_config("ilqr_x01")["simulator"] and "robot" not in sim.stage_config("data")
    assert "robot" not in sim.stage_config("evaluation")
    with pytest.raises(ValueError, match="robot: unknown robot parameter set"):
        load_pipeline_config(overrides={"robot": "moon"})


def test_real_loop_holds_its_nominal_torques_and_names_its_robot(tmp_path):
    out = tmp_path / "run"
    optimize(short_config(simulator={"robot": "real"}, ilqr={"torque_limit": None}), out, progress=False,
             msg_dir=MSG_DIR)
    last = load_npz(out / "policies" / "iter_003.npz")
    assert last.robot == "real" and np.all(np.abs(last.k) <= 0.6075 + 1e-9)
    header = read_policy_file(out / "tvlg.policy.safetensors").header
    assert header["robot"] == "real" and np.isclose(header["torque_limit"], 0.6075)


def test_offline_step_from_the_bags_reproduces_the_loops_next_policy(tmp_path):
    """Bags + the policy that produced them (+ earlier bags for the prior) -> the same policy the loop made."""
    out = tmp_path / "run"
    config = short_config()
    optimize(config, out, progress=False, msg_dir=MSG_DIR)
    bags = lambda it: sorted((out / "bags" / f"iter_{it:03d}").glob("rollout_*"))  # noqa: E731
    produced_by = load_npz(out / "policies" / "iter_002.npz")
    new, row = next_policy_from_bags(produced_by, bags(3), config, prior_bags=[*bags(1), *bags(2)])
    expected = load_npz(out / "policies" / "iter_003.npz")
    for name in ("k", "K", "x_hat", "sigma"):
        np.testing.assert_array_equal(getattr(new, name), getattr(expected, name), err_msg=name)
    assert row["iteration"] == 3 and new.metadata["iteration"] == "3"
    # Without the earlier iterations the prior differs, and so does the update: the bags matter.
    alone, _ = next_policy_from_bags(produced_by, bags(3), config)
    assert not np.array_equal(alone.k, expected.k)


def test_next_policy_cli_writes_a_policy_file_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "run"
    optimize(short_config(), out, progress=False, msg_dir=MSG_DIR)
    produced_by = load_npz(out / "policies" / "iter_002.npz")
    # As learn_on_robot serves it: the loop's state in the file's provenance.
    policy_file = save_policy(tmp_path / "p2.policy.safetensors", produced_by,
                              make_provenance(None, (), loop=dict(produced_by.metadata)))
    bags = [str(b) for b in sorted((out / "bags" / "iter_003").glob("rollout_*"))]
    target = tmp_path / "p3.policy.safetensors"
    prior = [str(b) for it in (1, 2) for b in sorted((out / "bags" / f"iter_{it:03d}").glob("rollout_*"))]
    assert next_policy_main(["--policy", str(policy_file), "--bags", *bags, "--prior-bags", *prior,
                             "--out", str(target)]) == 0
    assert "iteration 3" in capsys.readouterr().out
    written = load_policy(target)
    assert written.kind == "tvlg" and read_policy_file(target).provenance["loop"]["iteration"] == "3"
    np.testing.assert_array_equal(written.K, load_npz(out / "policies" / "iter_003.npz").K)
    # An existing output is never overwritten; a non-tvlg policy and a broken bag are refused by name.
    assert next_policy_main(["--policy", str(policy_file), "--bags", *bags, "--out", str(target)]) == 2
    assert "exists" in capsys.readouterr().err
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "x.mcap").write_bytes(b"not an mcap")
    assert next_policy_main(["--policy", str(policy_file), "--bags", str(tmp_path / "broken"),
                             "--out", str(tmp_path / "p4.policy.safetensors")]) == 2
    assert "broken" in capsys.readouterr().err
    assert not (tmp_path / "p4.policy.safetensors").exists()


def test_policy_node_can_only_sample_an_isotropic_constant_covariance():
    policy = pd_hold_policy(np.zeros(7), 10, kp=1.0, kd=0.0, sigma=0.02, joint_indices=((2, 3), (4, 5)))
    assert policy_noise_variance(policy, 10) == pytest.approx(0.02)
    sigma = policy.sigma.copy()
    sigma[5, 0, 0] = 0.05
    with pytest.raises(ValueError, match="not one constant beta I"):
        policy_noise_variance(policy.with_sigma(sigma), 10)
