"""The tests' ROS domain-id allocator, as concurrent test runs meet it: distinct ids for processes
started together, in the tests' range and never in the one terminals derive, and an id free again
the moment its holder dies, however it dies."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from hopper_common.dds import DISCOVERY_RANGE_VARIABLE, LOOPBACK_PROFILE, PROFILE_VARIABLE
from hopper_common.testing import TEST_DOMAIN_IDS, USER_DOMAIN_IDS, claim_domain_id
from hopper_common.testing.domains import LOCK_DIR_VARIABLE, NoDomainIdFree

HOLDER = textwrap.dedent(
    """
    import sys
    from hopper_common.testing import claim_domain_id
    claim = claim_domain_id()
    print(claim.domain_id, flush=True)
    sys.stdin.read()  # hold the id until the parent closes our stdin
    """
)


@pytest.fixture
def lock_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A lock folder of this test's own, so that the test runs on the machine cannot change its outcome."""
    monkeypatch.setenv(LOCK_DIR_VARIABLE, str(tmp_path))
    return tmp_path


def holders(count: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", HOLDER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            for _ in range(count)]


def test_processes_started_together_hold_distinct_ids_of_the_tests_range(lock_dir: Path) -> None:
    assert not set(TEST_DOMAIN_IDS) & set(USER_DOMAIN_IDS) and max(TEST_DOMAIN_IDS) <= 232  # Fast DDS's last
    started = holders(8)
    try:
        ids = [int(p.stdout.readline()) for p in started]
        mine = claim_domain_id()
        assert len(set(ids + [mine.domain_id])) == 9, ids + [mine.domain_id]
        assert all(i in TEST_DOMAIN_IDS for i in ids + [mine.domain_id])
    finally:
        for p in started:
            p.communicate("", timeout=30)
    # Released with their holders: all nine can be claimed again, one by one.
    again = [claim_domain_id() for _ in range(len(TEST_DOMAIN_IDS) - 1)]
    assert {c.domain_id for c in again} == set(TEST_DOMAIN_IDS) - {mine.domain_id}
    with pytest.raises(NoDomainIdFree, match="100-232 are held"):
        claim_domain_id()


def test_a_killed_holders_id_is_free_and_the_command_form_holds_its_id_for_the_command(lock_dir: Path) -> None:
    (holder,) = holders(1)
    held = int(holder.stdout.readline())
    only = range(held, held + 1)
    with pytest.raises(NoDomainIdFree):
        claim_domain_id(only)
    holder.send_signal(signal.SIGKILL)
    holder.wait(timeout=30)
    claim_domain_id(only).release()  # no stale claim left behind

    # `python -m hopper_common.testing -- COMMAND` (scripts/test.sh): COMMAND runs loopback-only
    # on a claimed id, held until it exits.
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", PROFILE_VARIABLE, DISCOVERY_RANGE_VARIABLE)}
    command = subprocess.Popen(
        [sys.executable, "-m", "hopper_common.testing", "--", sys.executable, "-c",
         "import os, sys; print(os.environ['ROS_DOMAIN_ID'], os.environ['FASTRTPS_DEFAULT_PROFILES_FILE'], "
         "os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'], flush=True); sys.stdin.read()"],
        env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        domain, profile, discovery = command.stdout.readline().split()
        assert int(domain) in TEST_DOMAIN_IDS and profile == str(LOOPBACK_PROFILE) and discovery == "SYSTEM_DEFAULT"
        with pytest.raises(NoDomainIdFree):
            claim_domain_id(range(int(domain), int(domain) + 1))
    finally:
        command.communicate("", timeout=30)
    assert command.returncode == 0
    claim_domain_id(range(int(domain), int(domain) + 1)).release()
