"""The training pipeline end to end with the --fast preset: resumption, the data set, a hopping net.

One fast pipeline run (module fixture) serves every test; the resumption tests then re-run stages
of that same output folder.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

from hopper_common.policy.file import load_policy, read_policy_file  # noqa: E402
from hopper_common.policy.networks import FeedbackNetPolicy  # noqa: E402
from hopper_common.robot import SIM  # noqa: E402
from hopper_learning.distill.data import dataset_from_bags  # noqa: E402
from hopper_learning.distill.teacher_bags import (  # noqa: E402
    DistillRolloutConfig,
    bag_paths,
    dataset_from_bag_dir,
    load_dataset,
    plan_rollouts,
    record_distill_rollouts,
)
from hopper_learning.pipeline.config import FEEDBACK_FILE, TORQUE_FILE, load_pipeline_config  # noqa: E402
from hopper_learning.pipeline.config import STAGES as ALL_STAGES  # noqa: E402
from hopper_learning.pipeline.stages import Pipeline, expand_force  # noqa: E402

STAGES = load_pipeline_config(fast=True).stages  # the packaged pipeline's: without the rest teacher


@pytest.fixture(scope="module")
def fast_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipeline") / "out"
    config = load_pipeline_config(fast=True)
    summary = Pipeline(out, config, progress=False).run()
    return out, config, summary


def _run_ids(out: Path) -> dict[str, str]:
    return {s: json.loads((out / ".stages" / f"{s}.json").read_text())["run_id"] for s in STAGES}


def test_fast_run_writes_the_documented_layout(fast_run):
    out, config, summary = fast_run
    assert all(summary["stages"][s]["ran"] for s in STAGES)
    policy = load_policy(out / FEEDBACK_FILE)
    assert isinstance(policy, FeedbackNetPolicy)
    assert read_policy_file(out / TORQUE_FILE).kind == "torque_net"
    # policy_node may be pointed at OUT: exactly one file of each network kind in it.
    kinds = [read_policy_file(p).kind for p in out.rglob("*.policy.safetensors")]
    assert kinds.count("feedback_net") == 1 and kinds.count("torque_net") == 1
    for stage in ("ilqr_x01", "ilqr_x02"):
        assert (out / stage / "policy.npz").is_file() and (out / stage / "metrics.csv").is_file()
    table = (out / "evaluation" / "phvs_table.csv").read_text().splitlines()
    e = config.evaluation
    assert len(table) == 1 + 2 * len(e.betas) * len(e.policies)
    assert set(summary["held_out"]) == {"feedback_net", "torque_net"}
    assert np.isfinite(summary["held_out"]["feedback_net"]["loss"])


def test_dataset_from_bags_has_every_rollout_and_g_equals_k_plus_K_dx(fast_run):
    out, config, _ = fast_run
    d = config.distill
    gammas = d.gammas()
    bags = bag_paths(out / "data" / "bags")
    assert len(bags) == 2 * len(gammas) * d.rollouts_per_level
    data = dataset_from_bags(bags)
    assert data.num_rollouts == len(bags)
    assert len(data) == len(bags) * d.steps  # every visited state but the last of each rollout
    g = data.k + np.einsum("mij,mj->mi", data.K, data.states - data.x_hat)
    np.testing.assert_allclose(data.g, g, rtol=0, atol=1e-12)
    stored = load_dataset(out / "data" / "dataset.npz")  # what the networks trained on
    np.testing.assert_array_equal(stored.states, data.states)
    np.testing.assert_array_equal(stored.g, data.g)
    np.testing.assert_array_equal(stored.K, data.K)

    from hopper_common.bag.rollout import read_rollout_bag

    by_gamma: dict[float, list] = {}
    for path in bags:
        r = read_rollout_bag(path)
        by_gamma.setdefault(float(r.metadata["gamma"]), []).append(r)
    assert sorted(by_gamma) == pytest.approx(list(gammas))
    levels = {src: float(read_rollout_bag(src).metadata["gamma"]) for src in stored.sources}
    assert stored.noise_levels == tuple(levels[src] for src in stored.sources)  # kept for max_noise_level
    for r in by_gamma[0.0]:  # Sigma = 0: the applied command is the mean, held to the nominal 90 % limit
        g0 = r.k + np.einsum("tij,tj->ti", r.K, r.states[:-1] - r.x_desired)
        limit = SIM.nominal_torque_limit
        np.testing.assert_allclose(r.commands, np.clip(g0, -limit, limit), atol=1e-9)
        np.testing.assert_allclose(r.u_mean, np.clip(g0, -limit, limit), atol=1e-9)
    for gamma in gammas[1:3]:  # the applied noise has variance gamma where no clamping interferes
        rs = by_gamma[float(gamma)]
        g_all = np.concatenate([r.u_mean for r in rs])
        u_all = np.concatenate([r.commands for r in rs])
        free = np.abs(g_all) < SIM.max_torque - 3 * np.sqrt(gamma)
        noise = (u_all - g_all)[free]
        assert noise.size > 300
        assert np.var(noise) == pytest.approx(gamma, rel=0.15)


def test_network_from_the_fast_preset_hops_from_x01(fast_run):
    """The base leaves the ground: a take-off lifting the foot >= 1 cm after a stance, as the
    optimiser counts lift-offs. Needs the iLQR policies to hop (they do: see ilqr info). Before the
    members were selected in closed loop (distill/training.py), the fast preset's single net stood still."""
    from hopper_common.metrics import count_liftoffs
    from hopper_learning.evaluation import Scenario, rollout

    out, _, summary = fast_run
    assert summary["ilqr"]["ilqr_x01"]["liftoffs"] >= 1, "the iLQR policy x0^1 itself does not hop"
    result = rollout(load_policy(out / FEEDBACK_FILE), Scenario(initial=1, duration_s=1.0, beta=0.0),
                     np.random.default_rng(0))
    assert result.failure is None
    assert count_liftoffs(result.states, SIM, min_clearance=0.01) >= 1


def test_finished_stages_are_skipped_and_a_removed_output_is_redone(fast_run):
    out, config, _ = fast_run
    before = _run_ids(out)
    policy_mtime = (out / "ilqr_x01" / "policy.npz").stat().st_mtime_ns
    summary = Pipeline(out, config, progress=False).run()
    assert not any(summary["stages"][s]["ran"] for s in STAGES)
    assert _run_ids(out) == before

    (out / TORQUE_FILE).unlink()
    summary = Pipeline(out, config, progress=False).run()
    ran = {s for s in STAGES if summary["stages"][s]["ran"]}
    assert ran == {"networks", "evaluation"}
    assert "torque.policy.safetensors is missing" in summary["stages"]["networks"]["reason"]
    assert (out / TORQUE_FILE).is_file()
    assert (out / "ilqr_x01" / "policy.npz").stat().st_mtime_ns == policy_mtime
    after = _run_ids(out)
    assert {s for s in STAGES if after[s] != before[s]} == {"networks", "evaluation"}


def test_force_redoes_a_stage_and_its_dependents_only(fast_run):
    out, config, _ = fast_run
    assert expand_force(["data"]) == {"data", "networks", "evaluation"}
    assert expand_force(["ilqr_x02"]) == {"ilqr_x02", "data", "networks", "evaluation"}
    assert expand_force(["all"]) == set(ALL_STAGES) == set(STAGES) | {"ilqr_x03"}
    with pytest.raises(ValueError, match="no such stage"):
        expand_force(["trainig"])
    before = _run_ids(out)
    summary = Pipeline(out, config, progress=False).run(force=["evaluation"])
    assert {s for s in STAGES if summary["stages"][s]["ran"]} == {"evaluation"}
    assert {s for s in STAGES if _run_ids(out)[s] != before[s]} == {"evaluation"}


def test_a_changed_stage_config_reruns_that_stage(fast_run):
    out, _, _ = fast_run
    changed = load_pipeline_config(fast=True, overrides={"evaluation": {"rollouts": 4}})
    pipeline = Pipeline(out, changed, progress=False)
    assert pipeline.status("evaluation") == "its configuration changed"
    assert pipeline.status("networks") == ""
    more_data = load_pipeline_config(fast=True, overrides={"distill": {"rollouts_per_level": 6}})
    assert Pipeline(out, more_data, progress=False).status("data") == "its configuration changed"


def test_the_evaluation_can_draw_its_noise_from_another_seed(fast_run, tmp_path):
    import csv
    import shutil

    out, _, _ = fast_run
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    other = load_pipeline_config(fast=True, overrides={"evaluation": {"seed": 7}})
    summary = Pipeline(copy, other, progress=False).run()
    assert {s for s in STAGES if summary["stages"][s]["ran"]} == {"evaluation"}  # same nets, new draws

    def cells(folder: Path) -> dict[tuple[str, str, str], str]:
        with open(folder / "evaluation" / "phvs_table.csv", newline="") as fh:
            return {(r["x0"], r["beta"], r["policy"]): r["phvs_mean"] for r in csv.DictReader(fh)}

    before, after = cells(out), cells(copy)
    noise_free = {k for k in before if float(k[1]) == 0.0}
    assert noise_free and all(before[k] == after[k] for k in noise_free)
    assert any(before[k] != after[k] for k in set(before) - noise_free)


def test_evaluation_rollouts_begun_while_the_feedback_net_trains_give_the_same_table(fast_run, tmp_path):
    """With 2 workers the torque net's core runs the teachers' and the torque net's evaluation
    rollouts once that net is trained, and a noise-free cell's rollouts run once; the evaluation
    run on its own must give the same numbers, and each row what its rollout alone gives."""
    import csv

    from hopper_learning.evaluation import run_task

    out, config, _ = fast_run
    assert config.workers > 1
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    # a feedback net 24x the torque net's batches: its core is free for every rollout of the others.
    # The eager step, not the compiled one: a fresh machine's cold compile of each net's step (tens of
    # seconds, either net first) would decide the race instead (15 of 16 began early in one CI run).
    long_feedback = load_pipeline_config(fast=True, overrides={"train": {"step": "eager",
                                                                         "feedback_net": {"batches": 12000},
                                                                         "torque_net": {"batches": 500}}})
    e = long_feedback.evaluation

    def evaluation_files() -> dict[str, bytes]:
        return {p.name: p.read_bytes() for p in (copy / "evaluation").iterdir() if p.suffix in (".csv", ".md")}

    def evaluation_info() -> dict:
        return json.loads((copy / ".stages" / "evaluation.json").read_text())["info"]

    summary = Pipeline(copy, long_feedback, progress=False).run()
    assert {s for s in STAGES if summary["stages"][s]["ran"]} == {"networks", "evaluation"}
    noisy, noise_free = [b for b in e.betas if b > 0.0], [b for b in e.betas if b == 0.0]
    assert noise_free and noisy
    per_policy = 2 * (len(noisy) * e.rollouts + len(noise_free))  # x0^1, x0^2; one noise-free rollout
    assert evaluation_info()["rollouts_run"] == len(e.policies) * per_policy
    assert evaluation_info()["rollouts_begun_early"] == (len(e.policies) - 1) * per_policy
    begun_while_training = evaluation_files()
    assert set(begun_while_training) == {"phvs_table.csv", "phvs_table.md", "rollouts.csv"}

    Pipeline(copy, long_feedback, progress=False).run(force=["evaluation"])
    assert evaluation_info()["rollouts_begun_early"] == 0
    assert evaluation_files() == begun_while_training
    with open(copy / "evaluation" / "rollouts.csv", newline="") as fh:
        row = next(r for r in csv.DictReader(fh) if r["policy"] == "ilqr" and r["x0"] == "2"
                   and float(r["beta"]) == 0.0 and r["rollout"] == str(e.rollouts - 1))
    alone = run_task({"policy": str(copy / "ilqr_x02" / "policy.npz"), "seed": long_feedback.seed, "robot": "sim",
                      "scenario": {"initial": 2, "duration_s": e.duration_s, "beta": 0.0}, "keys": [2, 0, e.rollouts - 1]})
    assert float(row["phvs"]) == alone["phvs"] and int(row["hops"]) == alone["hops"]


def test_rollouts_are_the_same_whatever_the_worker_count(fast_run, tmp_path):
    out, _, _ = fast_run
    policies = {1: out / "ilqr_x01" / "policy.npz", 2: out / "ilqr_x02" / "policy.npz"}
    small = dict(gamma_stop=0.1, gamma_step=0.1, rollouts_per_level=2, steps=30)
    data = []
    for workers in (1, 2):
        config = DistillRolloutConfig(**small, workers=workers)
        record_distill_rollouts(policies, tmp_path / f"w{workers}", config, progress=False)
        data.append(dataset_from_bag_dir(tmp_path / f"w{workers}" / "bags", workers))
    assert len(data[0]) == 2 * 2 * 2 * 30
    np.testing.assert_array_equal(data[0].states, data[1].states)
    np.testing.assert_array_equal(data[0].g, data[1].g)
    with pytest.raises(FileExistsError, match="bag exists already"):
        record_distill_rollouts(policies, tmp_path / "w1", DistillRolloutConfig(**small, workers=1), progress=False)


def test_changing_ground_adds_rollouts_and_leaves_the_flat_ones_as_they_were(fast_run, tmp_path):
    from hopper_common.bag.rollout import read_rollout_bag

    out, _, _ = fast_run
    policies = {1: out / "ilqr_x01" / "policy.npz", 2: out / "ilqr_x02" / "policy.npz"}
    small = dict(gamma_stop=0.1, gamma_step=0.1, rollouts_per_level=1, steps=100, workers=1)
    flat = DistillRolloutConfig(**small)
    ground = DistillRolloutConfig.from_mapping(
        {**small, "terrain": {"max_height_fraction": 0.5, "max_slope_deg": 15.0, "rollouts_per_level": 1}})
    assert ground.num_rollouts_per_policy == 2 * flat.num_rollouts_per_policy
    # one worker runs ground and flat rollouts in turn: each starts on the flat floor again
    record_distill_rollouts(policies, tmp_path / "ground", ground, progress=False)
    record_distill_rollouts(policies, tmp_path / "flat", flat, progress=False)
    names = sorted(p.name for p in (tmp_path / "ground" / "bags").iterdir())
    assert names == sorted([*(p.name for p in (tmp_path / "flat" / "bags").iterdir()),
                            *(p.name + "_ground" for p in (tmp_path / "flat" / "bags").iterdir())])
    for name in (p.name for p in (tmp_path / "flat" / "bags").iterdir()):
        a = read_rollout_bag(tmp_path / "flat" / "bags" / name)
        b = read_rollout_bag(tmp_path / "ground" / "bags" / name)
        np.testing.assert_array_equal(a.states, b.states)
    changed, leg = 0, 0.5 * SIM.leg_length
    for name in names:
        if not name.endswith("_ground"):
            continue
        floors = read_rollout_bag(tmp_path / "ground" / "bags" / name).metadata["floors"]
        changed += len(floors)
        assert all(abs(height) <= leg and abs(slope) <= math.radians(15.0) for _, height, slope in floors)
    assert changed > 0  # the teachers hop within the second, so the floor moves at their apexes
    data = dataset_from_bag_dir(tmp_path / "ground" / "bags")
    assert len(data) == len(names) * 100
    with pytest.raises(ValueError, match="terrain.max_height_fraction"):
        DistillRolloutConfig.from_mapping({"terrain": {"max_height_fraction": 1.5}})
    # a flat run's data-stage fingerprint is the one it had before the key existed
    assert "terrain" not in load_pipeline_config(fast=True).stage_config("data")


def test_a_rest_teacher_adds_its_rollouts_to_the_data_and_leaves_the_papers_teachers_as_they_were(fast_run, tmp_path):
    """rest_teacher: a third iLQR teacher from standing at rest (x0^3); its rollouts join the training
    data, the evaluation stays the paper's, and the two teachers already optimised are reused."""
    from hopper_common.state import REST_INDEX, initial_state

    out, config, _ = fast_run
    assert config.teacher_x0s == (1, 2) and "ilqr_x03" not in config.stages
    run = tmp_path / "out"
    shutil.copytree(out, run, ignore=shutil.ignore_patterns("evaluation"))
    rest = load_pipeline_config(fast=True, overrides={"rest_teacher": True})
    assert rest.teacher_x0s == (1, 2, REST_INDEX) and rest.optimize[REST_INDEX].run.x0 == REST_INDEX
    assert rest.stage_config("ilqr_x01") == config.stage_config("ilqr_x01")
    summary = Pipeline(run, rest, progress=False).run()
    ran = {s for s in rest.stages if summary["stages"][s]["ran"]}
    assert ran == {"ilqr_x03", "data", "networks", "evaluation"}
    assert "ilqr_x03 ran again" in summary["stages"]["data"]["reason"]
    names = sorted(p.name for p in (run / "data" / "bags").iterdir())
    per_teacher = rest.distill.num_rollouts_per_policy
    assert len(names) == 3 * per_teacher and sum(n.startswith("x03_") for n in names) == per_teacher
    data = load_dataset(run / "data" / "dataset.npz")
    x03 = [i for i, s in enumerate(data.sources) if Path(s).name.startswith("x03_")]
    assert len(x03) == per_teacher
    starts = np.array([data.states[np.flatnonzero(data.rollout == i)[0]] for i in x03])
    np.testing.assert_allclose(starts, np.tile(initial_state(REST_INDEX), (per_teacher, 1)), atol=1e-6)
    assert {int(r["x0"]) for r in summary["phvs_table"]} == {1, 2}  # evaluated from the paper's starts only
    assert set(summary["ilqr"]) == {"ilqr_x01", "ilqr_x02", "ilqr_x03"}
    # without the option the packaged pipeline's data stage reads the two teachers it always read
    assert Pipeline(out, config, progress=False).status("data") == ""
    with pytest.raises(ValueError, match="rest_teacher must be true or false, got 1"):
        load_pipeline_config(overrides={"rest_teacher": 1})


def test_nets_that_see_the_whole_state_keep_their_fingerprint_and_ignored_inputs_change_it():
    # Runs trained before network.ignored_inputs existed must not retrain when resumed.
    default = load_pipeline_config(fast=True).stage_config("networks")
    assert "ignored_inputs" not in default["network"]
    blind = load_pipeline_config(fast=True, overrides={"train": {"network": {"ignored_inputs": ["h"]}}})
    assert blind.train.network.ignored_indices == (0,)
    assert list(blind.stage_config("networks")["network"]["ignored_inputs"]) == ["h"]


def test_options_left_at_their_defaults_keep_the_networks_fingerprint_and_set_ones_change_it():
    # Runs trained before learning_rate_schedule and floor_shift_fraction existed: constant, no shift.
    default = load_pipeline_config(fast=True).stage_config("networks")
    assert "learning_rate_schedule" not in default["feedback_net"]
    annealed = load_pipeline_config(fast=True, overrides={"train": {"feedback_net": {"learning_rate_schedule": "cosine"}}})
    assert annealed.stage_config("networks")["feedback_net"]["learning_rate_schedule"] == "cosine"
    assert "learning_rate_schedule" not in annealed.stage_config("networks")["torque_net"]
    assert "floor_shift_fraction" not in default
    shifted = load_pipeline_config(fast=True, overrides={"train": {"floor_shift_fraction": 0.25}})
    assert shifted.stage_config("networks")["floor_shift_fraction"] == 0.25
    assert "x0_repeats" not in default
    weighted = load_pipeline_config(fast=True, overrides={"train": {"x0_repeats": [1, 2]}})
    assert weighted.stage_config("networks")["x0_repeats"] == [1, 2]
    with pytest.raises(ValueError, match="x0_repeats must be two whole numbers"):
        load_pipeline_config(fast=True, overrides={"train": {"x0_repeats": [1, 0]}})
    # Another training draw: other nets (their seeds move by 1000) on the same teachers and data.
    redrawn = load_pipeline_config(fast=True, overrides={"seed": 3, "training_draw": 2})
    same = load_pipeline_config(fast=True, overrides={"seed": 3})
    assert redrawn.train.seed == 2003 and same.train.seed == 3
    assert redrawn.stage_config("data") == same.stage_config("data")
    assert redrawn.stage_config("ilqr_x01") == same.stage_config("ilqr_x01")
    assert redrawn.stage_config("networks") != same.stage_config("networks")
    with pytest.raises(ValueError, match="training_draw must be >= 0"):
        load_pipeline_config(fast=True, overrides={"training_draw": -1})
    with pytest.raises(ValueError, match="learning_rate_schedule 'linear' is not one of"):
        load_pipeline_config(fast=True, overrides={"train": {"torque_net": {"learning_rate_schedule": "linear"}}})


def test_bad_inputs_are_named():
    with pytest.raises(FileNotFoundError, match="nowhere.npz"):
        plan_rollouts({1: "/nonexistent/nowhere.npz"}, "/tmp/unused", DistillRolloutConfig())
    with pytest.raises(ValueError, match="gamma_step"):
        DistillRolloutConfig(gamma_step=0.0)
    with pytest.raises(ValueError, match="rollouts_per_level"):
        DistillRolloutConfig.from_mapping({"rollouts_per_level": 2.5})
    with pytest.raises(ValueError, match="betas"):
        load_pipeline_config(overrides={"evaluation": {"betas": [-0.1]}})
    with pytest.raises(ValueError, match="unknown key"):
        load_pipeline_config(overrides={"evaluation": {"noise": 0.1}})
    assert len(DistillRolloutConfig().gammas()) == 31  # the paper's [0, 0.30] by 0.01


def _failing_stage() -> None:
    from hopper_learning.pipeline.stages import StageError

    raise StageError("networks", ValueError("no members"))


def test_a_stage_failure_in_a_worker_process_arrives_named():
    """experiment seed_sweep runs pipelines in a process pool: a failing stage must come back as
    itself, not as a broken pool (its exception travels back pickled)."""
    from concurrent.futures import ProcessPoolExecutor

    from hopper_learning.pipeline.stages import StageError

    with ProcessPoolExecutor(1) as pool:
        with pytest.raises(StageError, match="stage networks failed: ValueError: no members") as failure:
            pool.submit(_failing_stage).result()
    assert failure.value.stage == "networks"


def test_a_failing_stage_names_itself_and_keeps_the_finished_ones(fast_run):
    """Runs last: it leaves the shared run's data stage failed."""
    from hopper_learning.pipeline.stages import StageError

    out, _, _ = fast_run
    too_long = load_pipeline_config(fast=True, overrides={"distill": {"steps": 150}})  # > the 100-step policies
    with pytest.raises(StageError, match="stage data failed: .*horizon 100 is shorter than the 150 steps"):
        Pipeline(out, too_long, progress=False).run()
    assert not (out / ".stages" / "data.json").exists()
    assert (out / ".stages" / "ilqr_x01.json").exists() and (out / "ilqr_x01" / "policy.npz").exists()


def test_a_bundled_policy_is_the_runs_net_and_names_its_robot_file_portably(fast_run, tmp_path):
    """``pipeline --bundle``: the run's feedback net under the bundled name, with its provenance beside it;
    a robot parameter file is recorded as ``package://...`` (or its bare name) with its numbers, never by
    the folders of the machine that made it."""
    import yaml

    from hopper_common.robot import REAL, robot_file_text
    from hopper_learning.pipeline.outputs import bundle_feedback_policy, portable_path

    out, _, _ = fast_run
    run = tmp_path / "run"
    shutil.copytree(out, run, ignore=shutil.ignore_patterns("data", "ilqr_x0*", "networks", "evaluation"))
    for i in (1, 2):
        (run / f"ilqr_x0{i}").mkdir()
        for name in ("policy.npz", "summary.json"):
            shutil.copy(out / f"ilqr_x0{i}" / name, run / f"ilqr_x0{i}" / name)
    robot = tmp_path / "machine" / "share" / "hopper_learning" / "config" / "robot.yaml"
    robot.parent.mkdir(parents=True)
    robot.write_text(robot_file_text(REAL, "real"))
    config = yaml.safe_load((run / "pipeline.yaml").read_text())
    config["robot"] = str(robot)
    (run / "pipeline.yaml").write_text(yaml.safe_dump(config))
    policy_path, json_path = bundle_feedback_policy(run, tmp_path / "policies")
    assert policy_path.name == "default_feedback.policy.safetensors"  # the net's own robot names the file
    bundled, trained = load_policy(policy_path), load_policy(out / FEEDBACK_FILE)
    assert all(np.array_equal(a, b) for a, b in zip(bundled.weights, trained.weights))
    for text in (json_path.read_text(), json.dumps(read_policy_file(policy_path).provenance)):
        assert str(tmp_path) not in text and "package://hopper_learning/config/robot.yaml" in text
    assert read_policy_file(policy_path).provenance["robot_parameters"]["max_torque"] == REAL.max_torque
    assert portable_path(str(Path("/", "opt", "robots", "mine.yaml"))) == "mine.yaml"  # outside any share folder
