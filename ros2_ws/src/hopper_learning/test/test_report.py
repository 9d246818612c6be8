"""The quick report end to end (tiny counts, small policy files), and the claim verdicts."""

import json
import re
import shutil

import numpy as np
import pytest

from hopper_common.policy.file import save_policy
from hopper_common.policy.networks import FeedbackNetPolicy, TorqueNetPolicy
from hopper_common.state import PHI_H, PHI_H_DOT, PHI_K, PHI_K_DOT, X0_1, X0_2
from hopper_learning.cli.experiment import main as experiment_main
from hopper_learning.experiments import EXPERIMENTS, ppo_progress_files
from hopper_learning.experiments.common import (
    Context,
    ExperimentOutput,
    discover_policies,
    load_counts,
    load_output,
    portable,
    save_output,
)
from hopper_learning.experiments.nominal_traj import gain_findings
from hopper_learning.experiments.report import build_report, verdicts
from hopper_learning.tvlg import pd_hold_policy, save_npz


def crouch_feedback_net():
    """A constant-output feedback net: k = 0, a joint PD to the landing pose (x_hat), width 8."""
    bias = np.zeros(23)
    K = np.zeros((2, 7))
    K[0, PHI_H], K[0, PHI_H_DOT], K[1, PHI_K], K[1, PHI_K_DOT] = -2.0, -0.05, -2.0, -0.05
    bias[2:16] = K.reshape(-1)
    x_hat = X0_1.copy()
    bias[16:] = x_hat
    return FeedbackNetPolicy([np.zeros((8, 7)), np.zeros((23, 8))], [np.zeros(8), bias], np.zeros(7), np.ones(7))


def tiny_torque_net(seed):
    rng = np.random.default_rng(seed)
    return TorqueNetPolicy([rng.normal(0, 0.3, (6, 7)), rng.normal(0, 0.3, (2, 6))], [np.zeros(6), np.zeros(2)],
                           np.zeros(7), np.ones(7) * 2.0)


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    policies = {
        "ilqr_x01": save_npz(pd_hold_policy(X0_1, 100, 1.0, 0.0, 0.01, ((2, 3), (4, 5))), root / "p" / "ilqr_x01.npz"),
        "ilqr_x02": save_npz(pd_hold_policy(X0_2, 100, 1.0, 0.0, 0.01, ((2, 3), (4, 5))), root / "p" / "ilqr_x02.npz"),
        "torque_net": save_policy(root / "p" / "torque_net.policy.safetensors", tiny_torque_net(0)),
        "feedback_net": save_policy(root / "p" / "feedback_net.policy.safetensors", crouch_feedback_net()),
        "ppo": save_policy(root / "p" / "ppo.policy.safetensors", tiny_torque_net(1)),
    }
    ctx = Context(root / "reports", dict(policies), load_counts(quick=True), quick=True, workers=0, progress=False)
    md, outputs = build_report(ctx, root / "work", command="report --quick (test)")
    return md, outputs, ctx


def test_quick_report_has_every_experiment_plot_and_table(quick_report):
    md, outputs, ctx = quick_report
    text = md.read_text()
    assert set(outputs) == set(EXPERIMENTS)
    for name, out in outputs.items():
        assert out.title in text
        for png in out.png:
            assert png.is_file() and png.stat().st_size > 2000
            assert f"]({png.name})" in text
        for csv in out.csv:
            assert csv.is_file() and len(csv.read_text().splitlines()) >= 2
    # the paper's numbers beside ours (marathon), seeds, machine and wall times
    assert "(paper 9.4 ± 2.0)" in text and "seed: 0" in text and "CPUs" in text and "wall time per step" in text
    assert "not judged (quick preset)" in text
    report = json.loads((ctx.out_dir / "report.json").read_text())
    assert report["quick"] and set(report["timings_s"]) >= set(EXPERIMENTS)
    # reports/ is committed: no file of it may name a folder of the machine it ran on
    absolute = re.compile(r"(?<![\w.])" + re.escape(str(ctx.out_dir.parent)))
    for written in ctx.out_dir.iterdir():
        if written.suffix in (".md", ".json", ".csv"):
            assert not absolute.search(written.read_text()), written.name


def test_portable_makes_machine_paths_relative_and_leaves_topics_alone(tmp_path):
    run = tmp_path / "run" / "feedback.policy.safetensors"
    text = f"report --policies {tmp_path / 'run'} --policy feedback_net={run} on /hopper/state at 1.3 m/s"
    out = portable(text, base=tmp_path)
    assert out == "report --policies run --policy feedback_net=run/feedback.policy.safetensors on /hopper/state at 1.3 m/s"
    assert portable({"bag": [str(run)], "n": 3}, base=tmp_path) == {"bag": ["run/feedback.policy.safetensors"], "n": 3}


def test_quick_report_measured_the_given_policies(quick_report):
    _, outputs, ctx = quick_report
    assert outputs["noise_x01"].rollouts == 4 * 2 * 2  # 4 policies x 2 betas x 2 rollouts
    assert set(outputs["random_starts"].findings["per_policy"]) == {"ilqr_x01", "ilqr_x02", "torque_net", "feedback_net", "ppo"}
    # the constant feedback net's gains are what the bias says, in every phase
    f = outputs["nominal_traj"].findings
    assert f["hip_gain_flight"] == pytest.approx(2.0) and f["knee_gain_flight"] == pytest.approx(2.0)
    rows = (ctx.out_dir / "marathon.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 2 * 2  # 2 policies x 2 heights x 2 slopes


def test_sample_efficiency_takes_every_given_ppo_seed(tmp_path):
    """The report and `experiment sample_efficiency` take the measured PPO run plus ppo_extra_runs
    (the report once used only the measured one); a given run without a curve is an error, not dropped."""
    runs = [tmp_path / f"ppo_seed{s}" for s in range(3)]
    for run in runs:
        run.mkdir()
        (run / "progress.csv").write_text("episode,return\n")
    (runs[0] / "ppo.policy.safetensors").write_bytes(b"")

    def ctx(extra):
        counts = load_counts(quick=True, overrides={"sample_efficiency.ppo_extra_runs": [str(r) for r in extra]})
        return Context(tmp_path / "out", {"ppo": runs[0] / "ppo.policy.safetensors"}, counts, quick=True, workers=0)

    assert ppo_progress_files(ctx(runs[1:]), {}) == [r / "progress.csv" for r in runs]
    trained = {"ppo_runs": [{"out": str(runs[2])}]}
    assert ppo_progress_files(ctx([]), trained) == [runs[2] / "progress.csv"]
    with pytest.raises(FileNotFoundError, match="ppo_seed9 holds no progress.csv"):
        ppo_progress_files(ctx([tmp_path / "ppo_seed9"]), {})


def test_experiment_measures_only_the_roles_asked_for(tmp_path, capsys):
    """`experiment floor_drop --measure feedback_net` with only that file measures it alone and trains no
    PPO for the missing role (without --measure the missing roles are built first)."""
    net = save_policy(tmp_path / "feedback_net.policy.safetensors", crouch_feedback_net())
    work = tmp_path / "work"
    argv = ["floor_drop", "--quick", "--workers", "0", "--quiet", "--out", str(tmp_path / "out"), "--work", str(work),
            "--policy", f"feedback_net={net}"]
    assert experiment_main(argv + ["--measure", "feedback_net"]) == 0
    rows = (tmp_path / "out" / "floor_drop.csv").read_text().splitlines()[1:]
    assert rows and {r.split(",")[0] for r in rows} == {"feedback_net"}
    assert not work.exists() or not any(work.iterdir())
    assert experiment_main(argv + ["--measure", "feedback_net,ppo2"]) == 2
    assert "--measure 'feedback_net,ppo2': roles must be some of" in capsys.readouterr().err


def test_a_reused_output_links_the_files_of_its_own_folder(tmp_path):
    # reports/ is committed and regenerated with --reuse from copies: the saved outputs must not point
    # into the folder they were first written in (a clean clone has none of it).
    first = tmp_path / "first"
    first.mkdir()
    (first / "a.csv").write_text("x\n1\n")
    (first / "a.png").write_bytes(b"png")
    elsewhere = tmp_path / "elsewhere.csv"
    elsewhere.write_text("x\n")
    save_output(ExperimentOutput("a", "A", [first / "a.csv", elsewhere], [first / "a.png"]), first)
    saved = json.loads((first / "a.output.json").read_text())
    assert saved["csv"] == ["a.csv", str(elsewhere)] and saved["png"] == ["a.png"]
    copy = tmp_path / "copy"
    shutil.copytree(first, copy)
    shutil.rmtree(first)
    loaded = load_output(copy, "a")
    assert loaded.csv == [copy / "a.csv", elsewhere] and loaded.png == [copy / "a.png"]
    # an output saved before paths were relative: absolute paths into a folder that is gone
    legacy = json.loads((copy / "a.output.json").read_text()) | {"csv": [str(first / "a.csv"), str(tmp_path / "gone.csv")]}
    (copy / "a.output.json").write_text(json.dumps(legacy))
    assert load_output(copy, "a").csv == [copy / "a.csv", tmp_path / "gone.csv"]


def test_gain_findings_see_a_drop_at_touchdown():
    states = np.zeros((11, 7))
    states[5:, 6] = 1.0  # touch-down at t = 5
    K = np.zeros((10, 2, 7))
    K[:, 0, PHI_H] = K[:, 1, PHI_K] = -3.0
    K[5:8, 0, PHI_H] = K[5:8, 1, PHI_K] = -0.5
    f = gain_findings(states, K)
    assert f["hip_gain_flight"] == 3.0 and f["hip_gain_impact"] == 0.5 and f["knee_gain_stance_after_impact"] == 3.0
    assert f["hip_gain_drop_at_touchdown"] == pytest.approx(2.5) and f["touchdowns"] == 1


def test_verdicts_follow_the_numbers():
    def out(name, per_policy):
        return ExperimentOutput(name, name, findings={"per_policy": {r: {"mean_over_x": v, "by_x": {}} for r, v in per_policy.items()}})

    good = verdicts({"random_starts": out("random_starts", {"ilqr_x01": 0.01, "ilqr_x02": 0.02, "torque_net": 0.1, "feedback_net": 0.2})})
    bad = verdicts({"random_starts": out("random_starts", {"ilqr_x01": 0.3, "torque_net": 0.1, "feedback_net": 0.2})})
    assert good[0][3] == "yes" and bad[0][3] == "no" and re.search(r"feedback net 0\.200", good[0][2])
    reach = {"iLQR x0^1": {"target": 0.1, "episodes": 250.0, "wall_time_s": 10.0, "final_phvs": 0.2, "converged_episodes": 200.0},
             "PPO": {"target": 0.1, "episodes": 5000.0, "wall_time_s": 300.0, "final_phvs": 0.2, "converged_episodes": 4000.0}}
    v = verdicts({"sample_efficiency": ExperimentOutput("s", "s", findings={"reach": reach, "target": 0.1})})
    assert v[0][3] == "yes" and "5000 episodes" in v[0][2]


def test_discovers_the_pipeline_folder_layout(tmp_path):
    # hopper_learning.pipeline writes OUT/{feedback,torque}.policy.safetensors and OUT/ilqr_x0{1,2}/policy.npz
    for name in ("feedback.policy.safetensors", "torque.policy.safetensors", "ilqr_x01/policy.npz",
                 "ilqr_x02/policy.npz", "ppo_seed0/ppo.policy.safetensors"):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(b"x")
    found = {role: p.relative_to(tmp_path).as_posix() for role, p in discover_policies(tmp_path).items()}
    assert found == {"feedback_net": "feedback.policy.safetensors", "torque_net": "torque.policy.safetensors",
                     "ilqr_x01": "ilqr_x01/policy.npz", "ilqr_x02": "ilqr_x02/policy.npz",
                     "ppo": "ppo_seed0/ppo.policy.safetensors"}
