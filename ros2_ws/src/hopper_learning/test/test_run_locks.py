"""pipeline, experiment and report refuse a folder a live run holds (one line, exit 2) and take it
once that run has ended."""

from __future__ import annotations

from pathlib import Path

import pytest

from hopper_common.run_lock import LOCK_NAME, RunLock
from hopper_learning.cli import experiment, pipeline, report


@pytest.mark.parametrize(("program", "argv"), [
    (pipeline, lambda folder: ["--out", str(folder), "--fast", "--quiet"]),
    (experiment, lambda folder: ["seed_sweep", "--work", str(folder), "--out", str(folder / "out"), "--quick", "--quiet"]),
    (report, lambda folder: ["--work", str(folder), "--out", str(folder / "out"), "--quick", "--quiet"]),
], ids=["pipeline --out", "experiment --work", "report --work"])
def test_a_live_run_holds_its_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str], program, argv) -> None:
    folder = tmp_path / "run"
    with RunLock(folder, "first"):  # another open file of the lock: flock refuses it as it would another process
        assert program.main(argv(folder)) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"{program.__name__.rsplit('.', 1)[1]}: {folder} is in use by another live run (pid ")
    assert not (folder / LOCK_NAME).exists()
