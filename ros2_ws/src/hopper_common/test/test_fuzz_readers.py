"""Fuzzing the bag reader and the policy-file reader with damaged copies of real files.

Seeded (numpy's default_rng per case, so a failure names its seed and reproduces) and bounded
(``CASES`` mutations per kind, each read in milliseconds). Every case must end in one of:

* the reader's own error (BagError / PolicyFileError) naming the file;
* for bags, a recovered part that equals what was written (checked stamp by stamp) and says, in
  its warnings, that something was lost. A bit flipped anywhere in the MCAP must be detected:
  every byte is under a chunk, data-section or summary CRC, or is structure the parser needs;
* for policy files, a policy whose header and tensors equal the original's; a header rewritten
  with a garbage field (and a matching digest, as another tool might write it) is refused or
  builds a policy, never a traceback.

Never another exception type, never different values read as if nothing happened.
"""

from __future__ import annotations

import hashlib
import json
import struct
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest
import yaml

from hopper_common.policies import FeedbackNetPolicy, PdHopParameters, PdHopPolicy, TvlgPolicy
from hopper_common.policy_file import (
    HEADER_DIGEST_KEY,
    HEADER_KEY,
    PolicyFileError,
    policy_from_file,
    read_policy_file,
    save_policy,
)
from hopper_common.rollout_bag import read_rollout_episodes, write_rollout_bag
from hopper_common.rosbag2_read import BagError, summarize_bag

CASES = 60  # per mutation kind
STEPS = 250  # 2.5 s of rollout: three chunks of 1 s




# ------------------------------------------------------------------------------------------
# Bags
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    rng = np.random.default_rng(2026)
    states = rng.normal(size=(STEPS + 1, 7))
    states[:, 6] = rng.integers(0, 2, STEPS + 1)
    terms = dict(k=rng.normal(size=(STEPS, 2)), K=rng.normal(size=(STEPS, 2, 7)), x_desired=rng.normal(size=(STEPS, 7)))
    stamps = 1_000_000_000 + np.arange(STEPS + 1, dtype=np.int64) * 10_000_000
    bag = write_rollout_bag(tmp_path_factory.mktemp("fuzz") / "bag", states, rng.normal(size=(STEPS, 2)), stamps,
                            policy_terms=terms, metadata={"gamma": 0.1})
    (episode,) = read_rollout_episodes(bag, allow_recovery=False).episodes
    return {"bag": bag, "episode": episode, "mcap": (bag / "bag.mcap").read_bytes(),
            "metadata": (bag / "metadata.yaml").read_text()}


def _damaged_copy(original: dict[str, Any], where: Path, mcap: bytes | None = None,
                  metadata: str | bytes | None = None) -> Path:
    bag = where / "bag"
    bag.mkdir(parents=True)
    (bag / "bag.mcap").write_bytes(original["mcap"] if mcap is None else mcap)
    meta = original["metadata"] if metadata is None else metadata
    (bag / "metadata.yaml").write_bytes(meta.encode() if isinstance(meta, str) else meta)
    return bag


def _check_bag(bag: Path, original: dict[str, Any], must_detect: bool) -> str:
    """Read ``bag`` as training and ``ros2 bag info`` do; return the outcome, raise on a violation."""
    try:
        summary = summarize_bag(bag)
    except BagError as exc:
        assert str(bag) in str(exc), exc
    else:
        assert summary.message_count <= 3 * STEPS + 1
        assert not must_detect or summary.damaged, "ros2 bag info saw nothing wrong"
    try:
        recording = read_rollout_episodes(bag)
    except BagError as exc:
        assert str(bag) in str(exc), exc
        return "error"
    ref = original["episode"]
    for episode in recording.episodes:
        index = np.searchsorted(ref.stamps_ns, episode.stamps_ns)
        assert np.array_equal(ref.stamps_ns[index], episode.stamps_ns), "stamps that were never written"
        for name in ("states", "foot_force"):
            np.testing.assert_array_equal(getattr(episode, name), getattr(ref, name)[index], err_msg=name)
        for name in ("commands", "k", "K", "x_desired", "u_mean"):
            np.testing.assert_array_equal(getattr(episode, name), getattr(ref, name)[index[:-1]], err_msg=name)
        assert episode.metadata == {"gamma": 0.1}
    whole = len(recording.episodes) == 1 and recording.episodes[0].num_steps == STEPS
    if must_detect or not whole:
        assert recording.recovered and recording.warnings, "data was lost without a warning"
    return "recovered" if recording.recovered else "whole"


def _flip_bits(data: bytes, rng: np.random.Generator) -> bytes:
    out = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        out[int(rng.integers(0, len(out)))] ^= 1 << int(rng.integers(0, 8))
    return bytes(out)


def _invert_64(data: bytes, rng: np.random.Generator) -> bytes:
    out = bytearray(data)
    start = int(rng.integers(0, len(out) - 64))
    out[start:start + 64] = bytes(255 - b for b in out[start:start + 64])
    return bytes(out)


def _truncate(data: bytes, rng: np.random.Generator) -> bytes:
    return data[: int(rng.integers(0, len(data)))]


@pytest.mark.parametrize("mutate, must_detect", [(_flip_bits, True), (_invert_64, True), (_truncate, True)],
                         ids=["bit_flips", "inverted_64_bytes", "truncation"])
def test_damaged_mcap(tmp_path: Path, original: dict[str, Any], mutate: Callable, must_detect: bool) -> None:
    outcomes: dict[str, int] = {}
    for seed in range(CASES):
        mcap = mutate(original["mcap"], np.random.default_rng(seed))
        bag = _damaged_copy(original, tmp_path / str(seed), mcap=mcap)
        try:
            outcome = _check_bag(bag, original, must_detect and mcap != original["mcap"])
        except Exception as exc:  # any other type, or a violated check: name the case
            raise AssertionError(f"seed {seed}: {type(exc).__name__}: {exc}") from exc
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get("whole", 0) == 0, outcomes


def _garbage_value(rng: np.random.Generator) -> Any:
    choices: list[Any] = [None, True, 0, -1, 2**70, 1.5, float("nan"), "", "x" * 5, [1, 2], [], {"a": [1]},
                          {"nanoseconds": "soon"}, [{"topic_metadata": 3}], [None]]
    return choices[int(rng.integers(0, len(choices)))]


def _garbage_metadata(original: dict[str, Any], rng: np.random.Generator) -> str | bytes:
    kind = int(rng.integers(0, 4))
    if kind == 0:
        return rng.bytes(int(rng.integers(0, 400)))
    if kind == 1:
        text = original["metadata"]
        return text[: int(rng.integers(0, len(text)))]
    doc = yaml.safe_load(original["metadata"])
    info = doc["rosbag2_bagfile_information"]
    key = sorted(info)[int(rng.integers(0, len(info)))]
    if key == "custom_data":  # its one value is the rollout's metadata; garbage must not pass as it
        info[key] = {"hopper_rollout": _garbage_value(rng)} if kind == 2 else _garbage_value(rng)
    elif kind == 2:
        del info[key]
    else:
        info[key] = _garbage_value(rng)
    return yaml.safe_dump(doc)


def test_garbage_metadata(tmp_path: Path, original: dict[str, Any]) -> None:
    outcomes: dict[str, int] = {}
    for seed in range(CASES):
        metadata = _garbage_metadata(original, np.random.default_rng(seed))
        bag = _damaged_copy(original, tmp_path / str(seed), metadata=metadata)
        try:
            outcome = _check_bag(bag, original, must_detect=False)
        except Exception as exc:
            raise AssertionError(f"seed {seed}: {type(exc).__name__}: {exc}") from exc
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get("error", 0) > 0 and outcomes.get("whole", 0) > 0, outcomes  # both kinds of field


# ------------------------------------------------------------------------------------------
# Policy files
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def policy_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[bytes, Any]]:
    rng = np.random.default_rng(7)
    sizes = [7, 10, 10, 10, 23]
    a = rng.normal(size=(5, 2, 2))
    policies = {
        "feedback_net": FeedbackNetPolicy([rng.normal(size=(sizes[i + 1], sizes[i])) for i in range(4)],
                                          [rng.normal(size=sizes[i + 1]) for i in range(4)],
                                          rng.normal(size=7), rng.uniform(0.5, 2.0, 7)),
        "tvlg": TvlgPolicy(rng.normal(size=(5, 2)), rng.normal(size=(5, 2, 7)), rng.normal(size=(5, 7)),
                           a @ np.swapaxes(a, 1, 2), dt=0.01, beyond_horizon="hold_last"),
        "pd_hop": PdHopPolicy(PdHopParameters(stance_kp=(4.0, 6.0))),
    }
    where = tmp_path_factory.mktemp("policies")
    files = {}
    for kind, policy in policies.items():
        path = save_policy(where / f"{kind}.policy.safetensors", policy, {"seed": 3})
        files[kind] = (path.read_bytes(), read_policy_file(path))
    return files


def _check_policy(path: Path, reference: Any, damaged_bytes: bool) -> str:
    try:
        pf = read_policy_file(path)
        policy_from_file(pf)
    except PolicyFileError as exc:
        assert str(path) in str(exc), exc
        return "error"
    if not damaged_bytes:
        return "other"
    assert pf.header == reference.header, "a different header read as valid"
    assert sorted(pf.tensors) == sorted(reference.tensors)
    for name, value in reference.tensors.items():
        np.testing.assert_array_equal(pf.tensors[name], value, err_msg=name)
    return "same"


def _garbage_header(data: bytes, rng: np.random.Generator) -> bytes:
    """The safetensors JSON header rewritten with one field of the hopper header damaged."""
    length = struct.unpack("<Q", data[:8])[0]
    outer = json.loads(data[8:8 + length])
    header = json.loads(outer["__metadata__"][HEADER_KEY])
    target, key = header, sorted(header)[int(rng.integers(0, len(header)))]
    if isinstance(header[key], dict) and header[key] and rng.integers(0, 2):  # one level down
        target, key = header[key], sorted(header[key])[int(rng.integers(0, len(header[key])))]
    if rng.integers(0, 2):
        del target[key]
    else:
        target[key] = _garbage_value(rng)
    text = json.dumps(header)
    outer["__metadata__"][HEADER_KEY] = text
    outer["__metadata__"][HEADER_DIGEST_KEY] = hashlib.sha256(text.encode()).hexdigest()
    text = json.dumps(outer).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + data[8 + length:]


@pytest.mark.parametrize("kind", ["feedback_net", "tvlg", "pd_hop"])
@pytest.mark.parametrize("mutate", [_flip_bits, _invert_64, _truncate, _garbage_header],
                         ids=["bit_flips", "inverted_64_bytes", "truncation", "garbage_header"])
def test_damaged_policy_file(tmp_path: Path, policy_files: dict, kind: str, mutate: Callable) -> None:
    data, reference = policy_files[kind]
    outcomes: dict[str, int] = {}
    for seed in range(CASES):
        path = tmp_path / f"{seed}.policy.safetensors"
        path.write_bytes(mutate(data, np.random.default_rng(seed)))
        try:
            outcome = _check_policy(path, reference, damaged_bytes=mutate is not _garbage_header)
        except Exception as exc:
            raise AssertionError(f"seed {seed}: {type(exc).__name__}: {exc}") from exc
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get("error", 0) > 0, outcomes
