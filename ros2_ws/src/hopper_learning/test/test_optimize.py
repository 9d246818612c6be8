import csv
from pathlib import Path

import numpy as np
import pytest

from hopper_learning.cli.optimize import main
from hopper_learning.loop.optimize import config_from_mapping, gmm_prior, load_config, optimize
from hopper_learning.tvlg import load_npz

MSG_DIR = Path(__file__).resolve().parents[2] / "hopper_msgs" / "msg"


def test_packaged_config_has_the_paper_defaults():
    config = load_config()
    assert config.run.samples == 5 and config.run.iterations == 50 and config.run.trajectory_steps == 100
    assert config.gmm.components == 5
    assert config.dynamics.use_ridge and np.isclose(config.dynamics.ridge_lambda, 1e-2) and config.dynamics.use_gmm_prior
    assert config.ilqr.kl_epsilon == 0.5 and config.ilqr.policy_sigma == 0.01
    assert np.isclose(config.ilqr.torque_limit, 0.9 * 1.3)
    assert config.horizon.step == 5
    cost = config.cost_function()
    assert cost.land_target == (1.3, 2.3) and cost.angle_weight == 0.2 and cost.torque_weight == 0.001


def test_config_errors_name_section_and_key():
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['lambda'\] in section 'dynamics'"):
        config_from_mapping({"dynamics": {"lambda": 0.1}})
    with pytest.raises(ValueError, match="ilqr.kl_epsilon must be a number"):
        config_from_mapping({"ilqr": {"kl_epsilon": "big"}})
    with pytest.raises(ValueError, match="dynamics_source"):
        config_from_mapping({"run": {"dynamics_source": "oracle"}})


def test_gmm_prior_buffer_counts_rollouts_or_iterations():
    """buffer_iterations: k keeps the last k iterations' rollouts, so one rollout per iteration also
    gives the prior less data (the dynamics-samples study); null keeps 20 rollouts at any count."""
    rollout = np.random.default_rng(0).normal(size=(1, 10, 16))
    for samples, buffer_iterations, kept in ((1, 2, 2), (5, 4, 20), (1, None, 3), (5, None, 20)):
        config = config_from_mapping({"run": {"samples": samples}, "gmm": {"buffer_iterations": buffer_iterations}})
        prior = gmm_prior(config, np.random.default_rng(0))
        for _ in range(3 if samples == 1 else 5):
            prior.update(np.repeat(rollout, samples, axis=0))
        assert prior.n_points == kept * 10, (samples, buffer_iterations)
    with pytest.raises(ValueError, match="gmm.buffer_iterations must be a positive number"):
        config_from_mapping({"gmm": {"buffer_iterations": 0}})


def short_config(**run):
    return config_from_mapping({
        "run": {"iterations": 3, "samples": 3, "trajectory_steps": 30, "eval_samples": 1, **run},
        "horizon": {"initial": 20, "maximum": 30},
    })


def test_short_run_writes_bags_policies_metrics_and_changes_the_policy(tmp_path):
    out = tmp_path / "run"
    result = optimize(short_config(), out, progress=False, msg_dir=MSG_DIR)
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [int(r["iteration"]) for r in rows] == [1, 2, 3]
    for r in rows:
        # Each update stays inside the trust region of its iteration (epsilon * multiplier, per step).
        assert float(r["kl"]) <= float(r["kl_epsilon"]) * int(r["horizon"]) * (1 + 1e-9)
        assert 0.01 <= float(r["step_mult"]) <= 10.0
        assert float(r["cond_max"]) < 1e10 and r["n_ill_conditioned"] == "0"
        assert int(r["n_rollouts"]) == 3
    policies = sorted((out / "policies").glob("iter_*.npz"))
    assert [p.name for p in policies] == ["iter_000.npz", "iter_001.npz", "iter_002.npz", "iter_003.npz"]
    first, last = load_npz(policies[0]), load_npz(policies[-1])
    assert not np.allclose(first.k[:20], last.k[:20])
    assert np.all(np.abs(last.k) <= 1.17 + 1e-9)
    assert len(list((out / "bags" / "iter_002").glob("rollout_*/metadata.yaml"))) == 3
    assert (out / "summary.json").exists() and result.summary["final_horizon"] >= 20
    from hopper_common.policy.file import load_policy, read_policy_file

    common = load_policy(out / "tvlg.policy.safetensors")
    assert common.kind == "tvlg" and np.array_equal(common.k, result.policy.k)
    provenance = read_policy_file(out / "tvlg.policy.safetensors").header["provenance"]
    assert len(provenance["training_bags"]) == 3 and "iter_003" in provenance["training_bags"][0]["path"]
    with np.load(out / "dynamics" / "iter_003.npz") as fit:
        assert fit["Fxu"].shape == (int(rows[-1]["horizon"]), 7, 9) and np.all(fit["condition"] < 1e10)
    with pytest.raises(FileExistsError, match="never overwritten"):
        optimize(short_config(), out, progress=False, msg_dir=MSG_DIR)


def test_ablation_without_priors_reports_ill_conditioning_and_keeps_the_policy(tmp_path):
    config = config_from_mapping({
        "run": {"iterations": 2, "samples": 3, "trajectory_steps": 30, "write_bags": False},
        "horizon": {"initial": 20, "maximum": 30},
        "dynamics": {"use_ridge": False, "use_gmm_prior": False},
    })
    result = optimize(config, tmp_path / "ablation", progress=False)
    for row in result.metrics:
        assert row["n_ill_conditioned"] > 0 and "skipped update: ill-conditioned" in row["message"]
    first = load_npz(tmp_path / "ablation" / "policies" / "iter_000.npz")
    assert np.array_equal(first.k, result.policy.k)


def test_cli_rejects_a_bad_config_with_a_message(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("ilqr:\n  epsilon: 0.5\n")
    assert main(["--config", str(bad), "--out", str(tmp_path / "r"), "--quiet"]) == 2
    assert "unknown key(s) ['epsilon'] in section 'ilqr'" in capsys.readouterr().err


def test_the_fall_line_hides_a_later_collapse_unless_it_is_switched_off():
    """The horizon rule sees a collapse only as the simulator's first failure: with the 0.1-m fall line a
    landing below it is latched as "fall" and the knee reaching the floor later is never reported; with
    ``simulator.fall_height: null`` the collapse is what the latch reports. The default is the old line."""
    import math

    from hopper_common.state import initial_state
    from hopper_learning.loop.optimize import run_simulator

    def first_failure(fall_height):
        config = load_config(None, {"simulator": {"robot": "real", "fall_height": fall_height}})
        sim = run_simulator(config)
        try:
            sim.reset(initial_state(1))
            for _ in range(100):  # no torque: the leg folds, the hip passes 0.1 m, then the knee lands
                sim.step(np.zeros(2))
            return sim.failure, sim.config.fall_height
        finally:
            sim.close()

    assert load_config(None).simulator.fall_height == 0.1
    assert first_failure(0.1) == ("fall", 0.1)
    failure, line = first_failure(None)
    assert failure in ("knee_ground_contact", "hip_ground_contact") and line == -math.inf
    with pytest.raises(ValueError, match="simulator.fall_height"):
        load_config(None, {"simulator": {"fall_height": float("nan")}})
