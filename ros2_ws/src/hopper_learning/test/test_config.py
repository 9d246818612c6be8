"""The one rule for configs: packaged YAML == dataclass defaults, user keys merged over it, types checked."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from hopper_learning.baselines.ppo import PPOConfig, load_ppo_config
from hopper_learning.cli.optimize import main as optimize_main
from hopper_learning.config import from_mapping, merge
from hopper_learning.distill.teacher_bags import DistillRolloutConfig
from hopper_learning.distill.train_config import TrainConfig, load_train_config
from hopper_learning.loop.optimize import OptimizeConfig, config_from_mapping, load_config
from hopper_learning.pipeline.config import EvaluationConfig, load_pipeline_config


def test_every_packaged_yaml_holds_the_dataclass_defaults():
    optimize = load_config()
    default = OptimizeConfig()
    # The cost section spells out HopperJumpCost's defaults, which OptimizeConfig leaves implicit.
    assert dataclasses.replace(optimize, cost={}) == default
    assert optimize.cost_function() == default.cost_function()
    assert load_train_config() == TrainConfig()
    assert load_ppo_config() == PPOConfig()
    pipeline = load_pipeline_config()
    assert pipeline.distill == DistillRolloutConfig()
    assert pipeline.train == TrainConfig()
    assert pipeline.evaluation == EvaluationConfig()
    for x0 in (1, 2):
        assert pipeline.optimize[x0] == load_config(overrides={"run": {"x0": x0}})


def test_user_keys_merge_over_the_packaged_file(tmp_path: Path):
    user = tmp_path / "user.yaml"
    user.write_text("run: {iterations: 3}\nilqr: {kl_epsilon: 1e-1}\n")
    config = load_config(user)
    assert config.run.iterations == 3 and config.ilqr.kl_epsilon == 0.1  # "1e-1" is a string to YAML
    assert config.run.samples == OptimizeConfig().run.samples and config.gmm == OptimizeConfig().gmm
    user.write_text("torque_net: {batches: 7}\n")
    train = load_train_config(user)
    assert train.torque_net.batches == 7 and train.torque_net.learning_rate == TrainConfig().torque_net.learning_rate
    assert merge({"a": {"b": 1, "c": 2}, "d": [1]}, {"a": {"b": 3}, "d": [2]}) == {"a": {"b": 3, "c": 2}, "d": [2]}


@pytest.mark.parametrize("section, message", [
    ({"run": {"iterations": True}}, "run.iterations must be an integer, got True"),
    ({"run": {"x0": 4}}, "run.x0 must be 1, 2 or 3"),
    ({"run": {"x0": "1"}}, "run.x0 must be an integer, got '1'"),
    ({"run": {"write_bags": 1}}, "run.write_bags must be true or false, got 1"),
    ({"gmm": {"components": 2.5}}, "gmm.components must be an integer, got 2.5"),
    ({"gmm": [1]}, "section 'gmm' must be a mapping"),
    ({"runs": {}}, r"unknown key\(s\) \['runs'\]"),
])
def test_optimize_config_refuses_what_is_not_its_type(section, message):
    with pytest.raises(ValueError, match=message):
        config_from_mapping(section, "f.yaml")


def test_optimize_cli_names_a_bad_config_in_one_line(tmp_path: Path, capsys):
    bad = tmp_path / "bad.yaml"
    for text, message in (("run: {iterations: true}\n", "run.iterations must be an integer"),
                          ("run: {x0: 0}\n", "run.x0 must be 1, 2 or 3")):
        bad.write_text(text)
        assert optimize_main(["--config", str(bad), "--out", str(tmp_path / "run"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1 and "Traceback" not in err
        assert not (tmp_path / "run").exists()


def test_the_other_configs_follow_the_same_rule():
    with pytest.raises(ValueError, match="normalize_observations must be true or false"):
        load_ppo_config(overrides={"normalize_observations": "no"})
    with pytest.raises(ValueError, match="steps must be an integer"):
        DistillRolloutConfig.from_mapping({"steps": True})
    with pytest.raises(ValueError, match=r"evaluation.rollouts must be an integer"):
        load_pipeline_config(overrides={"evaluation": {"rollouts": 2.5}})
    with pytest.raises(ValueError, match="seed must be an integer"):
        load_pipeline_config(overrides={"seed": "1"})
    with pytest.raises(ValueError, match=r"x0\[1\] must be an integer"):
        load_train_config(overrides={"selection": {"x0": [1, "two"]}})
    assert from_mapping(EvaluationConfig, {"seed": None}).seed is None


def test_experiments_yaml_is_the_counts_dataclass_with_quick_as_overrides_only():
    from hopper_learning.config import package_config_path, read_yaml_mapping
    from hopper_learning.experiments.config import ExperimentCounts, load_experiment_counts

    assert load_experiment_counts(quick=False) == ExperimentCounts()
    full = ExperimentCounts().to_dict()
    quick_file = read_yaml_mapping(package_config_path("experiments.yaml"), "experiments config")["quick"]
    restated = [f"{s}.{k}" for s, keys in quick_file.items() for k, v in keys.items() if full[s][k] == v]
    assert restated == []  # a layer holds only what it changes
    quick = load_experiment_counts(quick=True)
    assert quick.noise.rollouts == 2 and quick.marathon.policies == ExperimentCounts().marathon.policies


def test_experiment_overrides_go_through_the_same_rule():
    from hopper_learning.experiments.common import load_counts

    counts = load_counts(True, {"noise.rollouts": 3, "seed": 4, "marathon.duration_s": "1e-1"})
    assert counts["noise"]["rollouts"] == 3 and counts["seed"] == 4 and counts["marathon"]["duration_s"] == 0.1
    for overrides, message in (({"noise.rolouts": 3}, r"unknown key\(s\) \['rolouts'\] in section 'noise'"),
                               ({"noise.rollouts": 2.5}, "noise.rollouts must be an integer, got 2.5"),
                               ({"seed_sweep.fast": "yes"}, "seed_sweep.fast must be true or false"),
                               ({"nosuch.key": 1}, "expected SECTION.KEY with SECTION in"),
                               ({"noise": 1}, "expected SECTION.KEY")):
        with pytest.raises(ValueError, match=message):
            load_counts(False, overrides)


def test_experiments_file_refuses_unknown_keys_naming_it(tmp_path: Path):
    from hopper_learning.experiments.common import load_counts

    bad = tmp_path / "experiments.yaml"
    bad.write_text("full: {noise: {rollouts: true}}\n")
    with pytest.raises(ValueError, match=f"{bad}: noise.rollouts must be an integer, got True"):
        load_counts(False, path=bad)
    bad.write_text("seed: 0\nfull: {}\nquik: {}\n")
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['quik'\]"):
        load_counts(True, path=bad)


def test_the_pipeline_config_restates_no_stage_value():
    from hopper_learning.config import package_config_path, read_yaml_mapping

    raw = read_yaml_mapping(package_config_path("pipeline.yaml"), "pipeline config")
    assert raw["optimize"] == {} and raw["train"] == {}  # the stages' values live in optimize.yaml, train.yaml
    assert load_pipeline_config().optimize[1].run.iterations == 50  # "optimized for 50 iLQR iterations"
