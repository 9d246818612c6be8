"""The seed sweep: seed lists, the per-seed scores it reads, and one tiny pipeline end to end."""

import csv
import json

import numpy as np
import pytest

from hopper_common.state import X0_1
from hopper_learning.experiments.common import Context, load_counts
from hopper_learning.experiments.seed_sweep import (
    COLUMNS,
    clamped_steps,
    noise_cell_scores,
    own_joint_stiffness,
    parse_seeds,
    seed_sweep,
    stance_clamped_share,
)
from hopper_learning.tvlg import load_npz, pd_hold_policy, save_npz


def test_seed_lists_expand_ranges_and_refuse_nonsense():
    assert parse_seeds("0-9") == list(range(10))
    assert parse_seeds("0,3,5-7") == [0, 3, 5, 6, 7]
    assert parse_seeds("2,2,1") == [1, 2]
    assert parse_seeds(4) == [4]
    for bad in ("", "a-b", "5-3", "-1", "1;2"):
        with pytest.raises(ValueError, match="seeds"):
            parse_seeds(bad)


def test_scores_are_means_over_the_cells_and_ratios_to_the_teachers(tmp_path):
    path = tmp_path / "phvs_table.csv"
    rows = []
    for x0 in (1, 2):
        for beta in (0.0, 0.1):
            for policy, value, falls in (("feedback_net", 0.1, 1), ("torque_net", 0.3, 0), ("ilqr", 0.2, 2)):
                noisy_gain = 0.02 if policy == "feedback_net" and beta > 0.0 else 0.0
                rows.append({"x0": x0, "beta": beta, "policy": policy, "rollouts": 10,
                             "phvs_mean": value + 0.01 * x0 + noisy_gain, "phvs_std": 0.0, "hops_mean": 1.0,
                             "falls": falls})
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    s = noise_cell_scores(path)
    assert s["ilqr_phvs"] == pytest.approx(0.215)
    assert s["feedback_ratio"] == pytest.approx(0.125 / 0.215)
    assert s["torque_ratio"] == pytest.approx(0.315 / 0.215)
    assert (s["feedback_falls"], s["torque_falls"], s["ilqr_falls"]) == (4, 0, 8)
    assert s["noise_rollouts"] == 40
    # where the nets lose: per start state, and over the cells whose noise the selection never drew
    assert s["feedback_ratio_x01"] == pytest.approx((0.11 + 0.13) / (0.21 + 0.21))
    assert s["torque_ratio_x02"] == pytest.approx(0.32 / 0.22)
    assert s["feedback_ratio_noisy"] == pytest.approx((0.13 + 0.14) / (0.21 + 0.22))


def test_stiffness_of_a_pd_hold_is_its_kp(tmp_path):
    path = save_npz(pd_hold_policy(X0_1, 30, 2.5, 0.1, 0.01, ((2, 3), (4, 5))), tmp_path / "p.npz")
    assert np.allclose(own_joint_stiffness(load_npz(path)), 2.5)


def test_clamped_share_counts_stance_steps_whose_nominal_torque_is_at_the_limit(tmp_path):
    # The figure's ticks and the CSV column say where the box QP zeroed a teacher's gains: a nominal
    # torque at the limit, not merely near it, and only the stance steps count for the share.
    hold = pd_hold_policy(X0_1, 10, 2.5, 0.1, 0.01, ((2, 3), (4, 5)))
    limit = hold.torque_limit
    k = np.zeros((10, 2))
    k[2:6, 0] = limit           # hip at +limit, steps 2-5
    k[4, 1] = -limit            # knee at -limit, step 4
    k[7, 1] = 0.99 * limit      # near the limit: not clamped
    x_hat = hold.x_hat.copy()
    x_hat[:, 6] = 0.0
    x_hat[4:8, 6] = 1.0         # stance: steps 4-7
    policy = type(hold)(k, hold.K, x_hat, hold.sigma, robot=hold.robot)
    clamped = clamped_steps(policy)
    assert clamped[:, 0].tolist() == [False, False, True, True, True, True, False, False, False, False]
    assert np.flatnonzero(clamped[:, 1]).tolist() == [4]
    # stance pairs (4 steps x 2 joints): hip at steps 4, 5 and knee at step 4
    assert stance_clamped_share(load_npz(save_npz(policy, tmp_path / "p.npz"))) == pytest.approx(3 / 8)


@pytest.fixture(scope="module")
def quick_sweep(tmp_path_factory):
    root = tmp_path_factory.mktemp("sweep")
    ctx = Context(root / "out", {}, load_counts(quick=True), quick=True, workers=0, progress=False)
    return root, ctx, seed_sweep(ctx, root / "work")


def test_quick_sweep_writes_one_row_per_seed_with_the_documented_columns(quick_sweep):
    root, ctx, output = quick_sweep
    with open(ctx.out_dir / "seed_sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    seeds = ctx.counts["seed_sweep"]["seeds"]
    assert [int(r["seed"]) for r in rows] == parse_seeds(seeds)
    assert set(COLUMNS) | {"feedback_phvs_10s", "feedback_hops_10s", "teacher_kp_min", "feedback_x_hat_h_min",
                           "teacher_stance_clamped_share", "feedback_ratio_x01", "feedback_ratio_x02",
                           "feedback_ratio_noisy", "torque_ratio_noisy", "feedback_x03_phvs_10s",
                           "feedback_x03_hops_10s", "torque_x03_fell_10s"} <= set(rows[0])
    assert all(0.0 <= float(r["teacher_stance_clamped_share"]) <= 1.0 for r in rows)
    assert float(rows[0]["feedback_x_hat_h_min"]) <= float(rows[0]["feedback_x_hat_h_max"])
    for r in rows:
        assert float(r["feedback_ratio"]) == pytest.approx(float(r["feedback_phvs"]) / float(r["ilqr_phvs"]), rel=1e-4)
    assert (ctx.out_dir / "seed_sweep.png").stat().st_size > 0
    assert output.findings["feedback_ratio_min"] <= output.findings["feedback_ratio_median"]


def test_a_second_sweep_reuses_the_finished_pipelines(quick_sweep):
    root, ctx, first = quick_sweep
    marker = root / "work" / "seed_0" / ".stages" / "networks.json"
    run_id = json.loads(marker.read_text())["run_id"]
    again = seed_sweep(ctx, root / "work")
    assert json.loads(marker.read_text())["run_id"] == run_id
    assert again.findings["feedback_ratio_median"] == first.findings["feedback_ratio_median"]
