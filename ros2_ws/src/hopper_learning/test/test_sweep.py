"""The process pool, in-process runs and Ray give the same results for the same seeds."""

import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from hopper_common.policy.file import save_policy
from hopper_common.policy.pd_hop import PdHopPolicy
from hopper_learning.evaluation import Scenario, TerrainResampling
from hopper_learning.experiments.sweep import run_tasks


@pytest.fixture(scope="module")
def tasks(tmp_path_factory):
    path = save_policy(tmp_path_factory.mktemp("sweep") / "pd.policy.safetensors", PdHopPolicy())
    out = []
    for i in range(8):
        s = Scenario(initial=2, beta=0.05 * (i % 3), duration_s=0.4,
                     resampling=TerrainResampling(0.05, math.radians(15)) if i % 2 else None)
        out.append({"policy": str(path), "scenario": s.to_dict(), "seed": 11, "keys": [i, 0],
                    "random_initial": i >= 4, "tag": {"i": i}})
    return out


@pytest.fixture(scope="module")
def in_process(tasks):
    return run_tasks("hopper_learning.evaluation:run_task", tasks, workers=0, progress=False)


def test_results_come_back_in_task_order(in_process):
    assert [r["tag"]["i"] for r in in_process] == list(range(8))
    assert len({r["phvs"] for r in in_process}) > 1  # the tasks really differ


def test_pool_equals_in_process(tasks, in_process):
    pooled = run_tasks("hopper_learning.evaluation:run_task", tasks, workers=2, chunk_size=3, progress=False)
    assert pooled == in_process


def test_ray_equals_pool(tasks, in_process):
    pytest.importorskip("ray", reason="ray is not installed in this environment (optional backend)")
    on_ray = run_tasks("hopper_learning.evaluation:run_task", tasks, workers=2, ray_address="local", progress=False)
    assert on_ray == in_process


@pytest.fixture
def other_ray_cluster(monkeypatch):
    """A user's own `ray start --head` cluster on 127.0.0.1, recorded in the Ray temp folder every
    ray.init of this process consults (RAY_TMPDIR points a private one, so no other run on the
    machine sees it). Stopped by its process group, never by `ray stop` (which ends every Ray
    process of the user)."""
    pytest.importorskip("ray", reason="ray is not installed in this environment (optional backend)")
    temp = tempfile.mkdtemp(prefix="rayo-", dir="/tmp")  # short: Ray's socket paths live under it
    env = {**os.environ, "RAY_TMPDIR": temp, "RAY_USAGE_STATS_ENABLED": "0"}
    head = subprocess.Popen(
        [str(Path(sys.executable).with_name("ray")), "start", "--head", "--block", "--node-ip-address", "127.0.0.1",
         "--port", "0", "--num-cpus", "1", "--include-dashboard", "false", "--disable-usage-stats"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    record = Path(temp) / "ray" / "ray_current_cluster"
    try:
        deadline = time.monotonic() + 120
        while not (record.exists() and record.read_text().strip()):
            assert head.poll() is None and time.monotonic() < deadline, "ray start --head did not come up"
            time.sleep(0.2)
        monkeypatch.setenv("RAY_TMPDIR", temp)
        yield record.read_text().strip()
    finally:
        os.killpg(head.pid, signal.SIGTERM)  # --block: ray start ends the cluster it started
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        shutil.rmtree(temp, ignore_errors=True)


def test_ray_local_starts_its_own_instance_beside_another_cluster(tasks, in_process, other_ray_cluster):
    """`--ray-address local` with a user's cluster on the machine: a private instance, same results
    (a plain ray.init(num_cpus=...) joined the recorded cluster and refused num_cpus)."""
    on_ray = run_tasks("hopper_learning.evaluation:run_task", tasks[:2], workers=2, ray_address="local", progress=False)
    assert on_ray == in_process[:2]


def test_bad_task_function_is_named():
    with pytest.raises(ValueError, match="module:function"):
        run_tasks("no_colon", [{}], workers=0)
    with pytest.raises(ValueError, match="cannot import"):
        run_tasks("hopper_learning.evaluation:nope", [{}], workers=0)


def test_dynamics_task_is_reproducible(tmp_path):
    task = {"seed": 3, "samples": 2, "iterations": 1, "steps": 20}
    a = run_tasks("hopper_learning.experiments.sweep:dynamics_task", [{**task, "out": str(tmp_path / "a")}], workers=0, progress=False)
    b = run_tasks("hopper_learning.experiments.sweep:dynamics_task", [{**task, "out": str(tmp_path / "b")}], workers=0, progress=False)
    strip = lambda r: {k: v for k, v in r.items() if k not in ("out", "wall_time_s")}  # noqa: E731
    assert strip(a[0]) == strip(b[0]) and a[0]["samples"] == 2
