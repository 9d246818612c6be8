"""The fig:result_nominal_traj / PHVS tool on a recorded episode (``nominal_traj_plot``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hopper_common.bag.rollout import write_rollout_bag
from hopper_common.state import X0_1

pytest.importorskip("hopper_sim")
pytest.importorskip("matplotlib")

from hopper_learning.cli.nominal_traj_plot import main  # noqa: E402

STEPS = 30


@pytest.fixture
def episode_bag(tmp_path: Path) -> tuple[Path, np.ndarray]:
    """An episode from x0^1 with the feedback terms a policy_node would have published."""
    rng = np.random.default_rng(0)
    x = X0_1 + 0.05 * rng.normal(size=(STEPS + 1, 7))
    x[:, 1] = rng.normal(size=STEPS + 1)
    x[:, 6] = (rng.random(STEPS + 1) > 0.5).astype(float)
    x[0] = X0_1
    terms = dict(k=np.zeros((STEPS, 2)), K=rng.normal(size=(STEPS, 2, 7)), x_desired=x[:-1].copy())
    commands = 0.1 * rng.normal(size=(STEPS, 2))
    stamps = np.arange(STEPS + 1, dtype=np.int64) * 10_000_000
    path = write_rollout_bag(tmp_path / "episode", x, commands, stamps, policy_terms=terms, policy_name="test")
    return path, x


def test_cli_writes_figures_gif_and_phvs(episode_bag, tmp_path: Path):
    path, x = episode_bag
    out = tmp_path / "out"
    assert main([str(path), "-o", str(out), "--from-initial-state", "1", "--window", "0.1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    steps = summary["steps"]
    assert steps >= STEPS - 1 and summary["policy"] == "test"
    expected = np.mean(np.maximum(0.0, x[1:steps + 1, 1]) ** 2)  # eq:policy_perf_metric by hand
    assert summary["phvs"] == pytest.approx(expected, rel=1e-12)
    for name in ("nominal_traj.png", "nominal_traj_full.png", "hop.gif"):
        assert (out / name).stat().st_size > 1000
    assert main([str(path), "-o", str(out / "x"), "--from-initial-state", "2"]) == 1
