"""Encoder zero calibration at the mechanical stops of the emulated robot, and its YAML file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hopper_driver.calibrate import calibrate_emulated, load_calibration, main, save_calibration
from hopper_driver.conversions import Calibration


def test_stop_search_recovers_the_encoder_offsets() -> None:
    calibration, truth = calibrate_emulated(seed=1)
    assert calibration.offsets_calibrated
    # The emulated stops are stiff springs (50 N m/rad): the 0.12 N m hold squeezes them ~2.4 mrad.
    np.testing.assert_allclose(calibration.joint_offsets, truth, atol=5e-3)


def test_calibration_file_round_trip(tmp_path: Path) -> None:
    path = save_calibration(tmp_path / "cal.yaml", Calibration(joint_offsets=(0.25, -1.5), height_intercept=1.05))
    loaded = load_calibration(path)
    assert loaded.joint_offsets == (0.25, -1.5) and loaded.height_intercept == 1.05 and loaded.offsets_calibrated


def test_bad_calibration_files_name_the_problem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("joint_offsets: [1.0]\n")
    with pytest.raises(ValueError, match=r"bad.yaml: joint_offsets must be two numbers"):
        load_calibration(bad)
    bad.write_text("joint_offsets: [1.0, 2.0]\nheight_slope: 0\n")
    with pytest.raises(ValueError, match="height_slope"):
        load_calibration(bad)
    with pytest.raises(ValueError, match="cannot read it"):
        load_calibration(tmp_path / "missing.yaml")


def test_console_script_writes_the_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "hopper_calibration.yaml"
    assert main(["--emulate", "--output", str(out), "--seed", "2"]) == 0
    loaded = load_calibration(out)
    assert "offsets hip" in capsys.readouterr().out
    assert np.all(np.isfinite(loaded.joint_offsets))
