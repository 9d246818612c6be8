"""policy_kind / policy_file -> the policy that runs, or a message saying what is wrong."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hopper_common.policy.file import save_policy
from hopper_common.policy.networks import FeedbackNetPolicy, TorqueNetPolicy
from hopper_common.policy.pd_hop import PdHopPolicy
from hopper_common.robot import REAL
from hopper_controller.policy_source import (
    DEFAULT_FEEDBACK_POLICY,
    POLICY_DIR,
    PolicySourceError,
    bundled_policy_name,
    load_configured_policy,
)


def feedback_net(seed: int = 0, robot: str = "sim") -> FeedbackNetPolicy:
    rng = np.random.default_rng(seed)
    sizes = [7, 10, 10, 10, 23]
    # Weights of an initialiser's scale (1/sqrt(10)): unit-variance ones can reach torques the loader refuses.
    return FeedbackNetPolicy([rng.normal(scale=0.3, size=(sizes[i + 1], sizes[i])) for i in range(4)],
                             [rng.normal(size=sizes[i + 1]) for i in range(4)], np.zeros(7), np.ones(7),
                             robot=robot)


def torque_net(seed: int = 0) -> TorqueNetPolicy:
    rng = np.random.default_rng(seed)
    return TorqueNetPolicy([rng.normal(size=(10, 7)), rng.normal(size=(2, 10))], [np.zeros(10), np.zeros(2)],
                           np.zeros(7), np.ones(7))


def test_explicit_file_loads_and_names_the_policy(tmp_path: Path):
    path = save_policy(tmp_path / "fb.policy.safetensors", feedback_net())
    loaded = load_configured_policy("feedback_net", str(path), "sim")
    assert isinstance(loaded.policy, FeedbackNetPolicy) and loaded.path == path
    assert loaded.policy.name == "feedback_net:fb.policy.safetensors" and not loaded.warnings
    np.testing.assert_array_equal(loaded.policy.output(np.ones(7)).u, feedback_net().output(np.ones(7)).u)


def test_default_is_the_bundled_feedback_policy(tmp_path: Path):
    with pytest.raises(PolicySourceError, match="bundled feedback policy is not installed"):
        load_configured_policy("feedback_net", "", "sim", share_dir=tmp_path)
    save_policy(tmp_path / POLICY_DIR / DEFAULT_FEEDBACK_POLICY, feedback_net(3))
    loaded = load_configured_policy("feedback_net", "", "sim", share_dir=tmp_path)
    assert loaded.path == tmp_path / POLICY_DIR / DEFAULT_FEEDBACK_POLICY


def test_a_robot_runs_its_own_bundled_policy_and_else_the_sim_one(tmp_path: Path):
    save_policy(tmp_path / POLICY_DIR / DEFAULT_FEEDBACK_POLICY, feedback_net(3))
    fallback = load_configured_policy("feedback_net", "", "real", share_dir=tmp_path)
    assert fallback.path == tmp_path / POLICY_DIR / DEFAULT_FEEDBACK_POLICY
    assert any("trained for robot parameter set 'sim'" in w for w in fallback.warnings)
    own = tmp_path / POLICY_DIR / bundled_policy_name("real")
    save_policy(own, feedback_net(4, robot="real"))
    loaded = load_configured_policy("feedback_net", "", "real", share_dir=tmp_path)
    assert loaded.path == own and loaded.policy.robot == "real" and not loaded.warnings
    assert load_configured_policy("feedback_net", "", "sim", share_dir=tmp_path).path.name == DEFAULT_FEEDBACK_POLICY


def test_kind_mismatch_is_refused(tmp_path: Path):
    path = save_policy(tmp_path / "tn.policy.safetensors", torque_net())
    with pytest.raises(PolicySourceError, match=r"tn.policy.safetensors: holds a torque_net policy, but policy_kind is feedback_net"):
        load_configured_policy("feedback_net", str(path), "sim")


def test_corrupted_and_missing_files_are_refused_with_the_path(tmp_path: Path):
    path = save_policy(tmp_path / "fb.policy.safetensors", feedback_net())
    data = bytearray(path.read_bytes())
    data[-8:] = b"\x00" * 8  # flips weights: the sha256 check must see it
    path.write_bytes(bytes(data))
    with pytest.raises(PolicySourceError, match="fb.policy.safetensors.*sha256"):
        load_configured_policy("feedback_net", str(path), "sim")
    path.write_bytes(bytes(data[:100]))
    with pytest.raises(PolicySourceError, match="fb.policy.safetensors.*not a readable safetensors"):
        load_configured_policy("feedback_net", str(path), "sim")
    with pytest.raises(PolicySourceError, match="nope.policy.safetensors: no such policy file"):
        load_configured_policy("feedback_net", str(tmp_path / "nope.policy.safetensors"), "sim")


def test_run_folder_needs_exactly_one_file_of_the_kind(tmp_path: Path):
    save_policy(tmp_path / "a" / "fb.policy.safetensors", feedback_net())
    save_policy(tmp_path / "a" / "tn.policy.safetensors", torque_net())
    loaded = load_configured_policy("torque_net", str(tmp_path / "a"), "sim")
    assert loaded.path == tmp_path / "a" / "tn.policy.safetensors"
    save_policy(tmp_path / "a" / "tn2.policy.safetensors", torque_net(1))
    with pytest.raises(PolicySourceError, match="2 torque_net policy files"):
        load_configured_policy("torque_net", str(tmp_path / "a"), "sim")
    with pytest.raises(PolicySourceError, match="no readable tvlg policy file"):
        load_configured_policy("tvlg", str(tmp_path / "a"), "sim")


def test_a_folder_is_searched_one_level_only(tmp_path: Path):
    """``policy_file:=/`` once read the whole disk (16 s); only the folder's own files count."""
    save_policy(tmp_path / "run" / "sub" / "tn.policy.safetensors", torque_net())
    with pytest.raises(PolicySourceError, match="no readable torque_net policy file .* subfolders not searched"):
        load_configured_policy("torque_net", str(tmp_path / "run"), "sim")
    save_policy(tmp_path / "run" / "tn.policy.safetensors", torque_net(1))
    loaded = load_configured_policy("torque_net", str(tmp_path / "run"), "sim")
    assert loaded.path == tmp_path / "run" / "tn.policy.safetensors"


def test_file_required_for_torque_net_and_tvlg():
    for kind in ("torque_net", "tvlg"):
        with pytest.raises(PolicySourceError, match=f"{kind} needs policy_file"):
            load_configured_policy(kind, "", "sim")


def test_pd_hop_built_in_uses_the_robot_limits():
    loaded = load_configured_policy("pd_hop", "", "real")
    assert isinstance(loaded.policy, PdHopPolicy) and loaded.path is None
    assert loaded.policy.torque_limit == pytest.approx(REAL.nominal_torque_limit)


def test_other_robot_is_allowed_but_reported(tmp_path: Path):
    path = save_policy(tmp_path / "fb.policy.safetensors", feedback_net(robot="sim"))
    loaded = load_configured_policy("feedback_net", str(path), "real")
    assert len(loaded.warnings) == 1 and "'sim'" in loaded.warnings[0] and str(REAL.max_torque) in loaded.warnings[0]


def test_unknown_kind_and_robot_are_refused():
    with pytest.raises(PolicySourceError, match="policy_kind 'ppo' is not one of"):
        load_configured_policy("ppo", "", "sim")
    with pytest.raises(PolicySourceError, match="unknown robot parameter set 'moon'"):
        load_configured_policy("pd_hop", "", "moon")
