"""The pytest plugin of every hopper package's tests (loaded through the ``pytest11`` entry point).

- Before any test module is imported, the test process claims a ROS domain id of its own from the
  tests' range (:mod:`hopper_common.testing.domains`) and makes DDS loopback-only: every node the
  tests create, and every process they start, inherits that environment.
- Markers: ``ros`` (needs the built workspace: rclpy, hopper_msgs and ``ros2`` on PATH; skipped with
  the reason otherwise), ``multiprocess`` (nodes in other processes meet over DDS; rerun up to twice,
  because discovery matches each end of a topic separately and a first sample is sometimes lost),
  ``slow`` (several seconds or more of simulation, training or start-up), ``realtime`` (wall-clock
  bounds in one process). No test but a ``multiprocess`` one is rerun. ``make test`` runs the
  ``multiprocess`` and ``realtime`` tests alone, after the others.
- Bags before a build: without an installed hopper_msgs, the source tree's .msg files are used.
- Fixtures: ``processes`` (start a command, stopped at the end of the test), ``rclpy_context``
  (rclpy initialised once per test process) and ``other_domain`` (a second claimed id for the test).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Iterator

import pytest

from hopper_common.testing.domains import DomainClaim, claim_domain_id, isolate
from hopper_common.testing.processes import Launcher

MARKERS = {
    "ros": "needs the built workspace: rclpy, hopper_msgs and `ros2` on PATH (source scripts/env.sh)",
    "multiprocess": "nodes in several processes meet over DDS; rerun up to twice on failure (discovery races)",
    "slow": "takes several seconds or more (simulation, training, node start-up)",
    "realtime": "asserts wall-clock timing in one process; make test runs it alone, never beside other suites",
}
MULTIPROCESS_RERUNS = 2
RERUN_DELAY_S = 1.0
_CLAIM_KEY = pytest.StashKey[DomainClaim]()


def ros_missing() -> str | None:
    """Why the ROS side of the workspace is unavailable, or None when it is there."""
    try:
        import rclpy  # noqa: F401

        from hopper_msgs.msg import HopperState  # noqa: F401
    except ImportError as error:
        return f"needs the built workspace ({error}): source scripts/env.sh after make setup"
    if shutil.which("ros2") is None:
        return "no ros2 on PATH: source scripts/env.sh after make setup"
    return None


def source_msg_dir(config: pytest.Config) -> Path | None:
    """hopper_msgs/msg of the source tree the tests run from (``src/<package>/test/...``)."""
    for start in [Path(arg.split("::")[0]).resolve() for arg in config.args] + [config.rootpath]:
        for folder in (start, *start.parents):
            for candidate in (folder / "hopper_msgs" / "msg", folder / "ros2_ws" / "src" / "hopper_msgs" / "msg"):
                if candidate.is_dir():
                    return candidate
    return None


def use_source_message_definitions(config: pytest.Config) -> None:
    """Before the workspace is built, the bag readers and writers take the .msg files from the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory

        get_package_share_directory("hopper_msgs")
        return
    except Exception:  # not built (or no ament index at all)
        pass
    from hopper_common.bag.rollout import MSG_DIR_ENV

    found = source_msg_dir(config)
    if found is not None and not os.environ.get(MSG_DIR_ENV):
        os.environ[MSG_DIR_ENV] = str(found)


def pytest_configure(config: pytest.Config) -> None:
    for name, meaning in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {meaning}")
    claim = claim_domain_id()
    config.stash[_CLAIM_KEY] = claim
    isolate(os.environ, claim)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    use_source_message_definitions(config)


def pytest_unconfigure(config: pytest.Config) -> None:
    claim = config.stash.get(_CLAIM_KEY, None)
    if claim is not None:
        claim.release()


def pytest_report_header(config: pytest.Config) -> str:
    claim = config.stash.get(_CLAIM_KEY, None)
    return f"ROS_DOMAIN_ID {claim.domain_id if claim else '?'} (claimed, loopback-only)"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    missing = ros_missing()
    for item in items:
        if missing and item.get_closest_marker("ros") is not None:
            item.add_marker(pytest.mark.skip(reason=missing))
        if item.get_closest_marker("multiprocess") is not None and item.get_closest_marker("flaky") is None:
            item.add_marker(pytest.mark.flaky(reruns=MULTIPROCESS_RERUNS, reruns_delay=RERUN_DELAY_S))


@pytest.fixture
def processes(tmp_path: Path) -> Iterator[Launcher]:
    """``processes(argv, name)`` starts ``argv`` (log in ``tmp_path``); all are stopped after the test."""
    launcher = Launcher(tmp_path)
    yield launcher
    launcher.stop_all()


@pytest.fixture(scope="session")
def rclpy_context() -> Iterator[None]:
    import rclpy

    rclpy.init()
    yield
    rclpy.shutdown()


@pytest.fixture
def other_domain(monkeypatch: pytest.MonkeyPatch) -> Iterator[int]:
    """A second domain id claimed for this test and set in ``os.environ`` while it runs (processes
    started meanwhile join it, away from the graph of the session's domain)."""
    with claim_domain_id() as claim:
        monkeypatch.setenv("ROS_DOMAIN_ID", str(claim.domain_id))
        yield claim.domain_id


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs, for what a full disk does (mounting needs root, as on the build machines; skipped
    where none can be mounted). Unmounted lazily, so a file a test left open cannot block it."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1M", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here (not root)")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=True)
