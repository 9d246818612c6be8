"""The policy file: round trips for every kind, and exact complaints about bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from safetensors import safe_open
from safetensors.numpy import save_file

from hopper_common.policy.file import (
    HEADER_KEY,
    PolicyFileError,
    bag_sha256,
    git_revision,
    load_policy,
    make_provenance,
    read_policy_file,
    save_policy,
)
from hopper_common.policy.networks import FeedbackNetPolicy, TorqueNetPolicy
from hopper_common.policy.pd_hop import PdHopParameters, PdHopPolicy
from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.state import STATE_FIELDS


def _mlp(rng, sizes):
    return ([rng.normal(size=(sizes[i + 1], sizes[i])) for i in range(len(sizes) - 1)],
            [rng.normal(size=sizes[i + 1]) for i in range(len(sizes) - 1)],
            rng.normal(size=7), rng.uniform(0.5, 2.0, 7))


def _policies(rng):
    a = rng.normal(size=(6, 2, 2))
    return {
        "feedback_net": FeedbackNetPolicy(*_mlp(rng, [7, 10, 10, 10, 23])),
        "torque_net": TorqueNetPolicy(*_mlp(rng, [7, 10, 10, 10, 2]), robot="real", torque_limit=0.6),
        "tvlg": TvlgPolicy(rng.normal(size=(6, 2)), rng.normal(size=(6, 2, 7)), rng.normal(size=(6, 7)),
                           a @ np.swapaxes(a, 1, 2), dt=0.01, beyond_horizon="zero_torque"),
        "pd_hop": PdHopPolicy(PdHopParameters(stance_kp=(4.0, 6.0))),
    }


@pytest.mark.parametrize("kind", ["feedback_net", "torque_net", "tvlg", "pd_hop"])
def test_round_trip_every_kind(tmp_path: Path, kind: str) -> None:
    rng = np.random.default_rng(0)
    policy = _policies(rng)[kind]
    prov = make_provenance({"lr": 1e-3, "batches": 20000}, seed=3)
    path = save_policy(tmp_path / f"{kind}.policy.safetensors", policy, prov)
    loaded = load_policy(path)
    assert type(loaded) is type(policy)
    assert loaded.kind == kind and loaded.robot == policy.robot and loaded.torque_limit == policy.torque_limit
    assert loaded.name == f"{kind}:{path.name}"
    xs = rng.normal(size=(8, 7))
    xs[:, 6] = rng.integers(0, 2, 8)
    for x in xs:
        a, b = policy.output(x), loaded.output(x)
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.x_desired, b.x_desired)
    header = read_policy_file(path).header
    assert header["state_fields"] == list(STATE_FIELDS)
    assert header["provenance"]["config"] == {"lr": 1e-3, "batches": 20000}
    assert header["provenance"]["seed"] == 3
    assert header["format_version"] == 1


def test_provenance_hashes_bags_and_records_git(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "bag.mcap").write_bytes(b"\x89MCAP0\r\n" + b"x" * 100)
    (bag / "metadata.yaml").write_text("irrelevant")
    first = bag_sha256(bag)
    (bag / "metadata.yaml").write_text("rewritten by a tool")
    assert bag_sha256(bag) == first
    (bag / "bag.mcap").write_bytes(b"\x89MCAP0\r\n" + b"y" * 100)
    assert bag_sha256(bag) != first
    prov = make_provenance({}, [bag])
    assert prov["training_bags"] == [{"path": str(bag), "sha256": bag_sha256(bag)}]
    rev, _ = git_revision(Path(__file__).parent)
    assert prov["git_revision"] == rev and (rev is None or len(rev) == 40)
    with pytest.raises(TypeError):
        make_provenance({"bad": object()})


# ------------------------------------------------------------------------------------------
# Rejections
# ------------------------------------------------------------------------------------------


def _saved(tmp_path: Path, kind: str = "feedback_net") -> Path:
    return save_policy(tmp_path / "p.policy.safetensors", _policies(np.random.default_rng(1))[kind])


def _rewrite(path: Path, edit_header=None, edit_tensors=None) -> Path:
    with safe_open(str(path), framework="np") as f:
        header = json.loads(f.metadata()[HEADER_KEY])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    if edit_header:
        edit_header(header)
    if edit_tensors:
        edit_tensors(tensors)
    path.unlink()
    save_file(tensors, str(path), metadata={HEADER_KEY: json.dumps(header)})
    return path


def test_shape_disagreeing_with_header_is_named(tmp_path: Path) -> None:
    path = _saved(tmp_path)

    def shrink(t):
        t["layers.2.weight"] = t["layers.2.weight"][:, :7].copy()

    _rewrite(path, edit_tensors=shrink)
    with pytest.raises(PolicyFileError, match=r"layer 2 weight has shape \(10, 7\), header says \(10, 10\)"):
        load_policy(path)


def test_header_shapes_disagreeing_with_layer_sizes_are_named(tmp_path: Path) -> None:
    path = _saved(tmp_path)

    def widen(h):
        h["parameters"]["layer_sizes"] = [7, 10, 12, 10, 23]

    _rewrite(path, edit_header=widen)
    with pytest.raises(PolicyFileError, match=r"layer 1 weight has shape \(10, 10\), the layer sizes imply \(12, 10\)"):
        load_policy(path)


def test_flipped_weight_byte_fails_the_checksum(tmp_path: Path) -> None:
    path = _saved(tmp_path)
    data = bytearray(path.read_bytes())
    data[-20] ^= 0xFF  # inside the last tensor's bytes
    path.write_bytes(bytes(data))
    with pytest.raises(PolicyFileError, match="does not match its sha256"):
        load_policy(path)


def test_truncated_and_garbage_files(tmp_path: Path) -> None:
    path = _saved(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 100])
    with pytest.raises(PolicyFileError, match="not a readable safetensors file"):
        load_policy(path)
    path.write_bytes(b"\x80\x04pickle? no thanks" * 10)
    with pytest.raises(PolicyFileError, match="not a readable safetensors file"):
        load_policy(path)
    with pytest.raises(PolicyFileError, match="no such policy file"):
        load_policy(tmp_path / "missing.policy.safetensors")
    plain = tmp_path / "plain.safetensors"
    save_file({"w": np.ones(3)}, str(plain))
    with pytest.raises(PolicyFileError, match="no 'hopper_policy' header"):
        load_policy(plain)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda h: h.update(format_version=2), "format_version 2 is not supported .*newer version"),
        (lambda h: h.update(kind="mpc"), "kind 'mpc' is not one of"),
        (lambda h: h.update(state_fields=["h", "h_dot", "phi_k", "phi_k_dot", "phi_h", "phi_h_dot", "contact"]),
         "state_fields .* differ from this stack's"),
        (lambda h: h.update(action_fields=["knee", "hip"]), "action_fields .* differ"),
        (lambda h: h.update(robot="moon"), "robot 'moon' is not one of"),
        (lambda h: h.update(torque_limit=5.0), r"torque_limit 5.0 is not in \(0, 1.3\]"),
        (lambda h: h["parameters"].update(activation="gelu"), "activation 'gelu'"),
        (lambda h: h["parameters"]["output_layout"].update(K_order="column-major"), "output_layout"),
        (lambda h: h.pop("provenance"), r"header lacks \['provenance'\]"),
    ],
)
def test_header_mismatches_are_named(tmp_path: Path, edit, message: str) -> None:
    path = _rewrite(_saved(tmp_path), edit_header=edit)
    with pytest.raises(PolicyFileError, match=message):
        load_policy(path)


def test_missing_extra_and_non_finite_tensors(tmp_path: Path) -> None:
    path = _rewrite(_saved(tmp_path), edit_tensors=lambda t: t.pop("input_std"))
    with pytest.raises(PolicyFileError, match="tensor 'input_std' is in the header but not in the file"):
        load_policy(path)

    path = _rewrite(_saved(tmp_path), edit_tensors=lambda t: t.update(extra=np.zeros(3)))
    with pytest.raises(PolicyFileError, match="tensor 'extra' is in the file but not in the header"):
        load_policy(path)

    def nan_with_valid_checksum(path: Path) -> None:
        import hashlib

        def edit_t(t):
            t["layers.0.bias"][3] = np.nan

        _rewrite(path, edit_tensors=edit_t)
        with safe_open(str(path), framework="np") as f:
            b = f.get_tensor("layers.0.bias")

        def edit_h(h):
            h["tensors"]["layers.0.bias"]["sha256"] = hashlib.sha256(b.tobytes()).hexdigest()

        _rewrite(path, edit_header=edit_h)

    path = _saved(tmp_path)
    nan_with_valid_checksum(path)
    with pytest.raises(PolicyFileError, match="layer 0 bias has non-finite values"):
        load_policy(path)


def test_tvlg_and_pd_hop_specific_checks(tmp_path: Path) -> None:
    path = _rewrite(_saved(tmp_path, "tvlg"), edit_header=lambda h: h["parameters"].update(horizon=7))
    with pytest.raises(PolicyFileError, match=r"k has shape \(6, 2\), the horizon implies \(7, 2\)"):
        load_policy(path)
    path = _rewrite(_saved(tmp_path, "pd_hop"), edit_header=lambda h: h["parameters"].update(flight_kd=[0.1]))
    with pytest.raises(PolicyFileError, match="flight_kd must be a finite"):
        load_policy(path)


def test_file_is_safetensors_not_pickle(tmp_path: Path) -> None:
    data = _saved(tmp_path).read_bytes()
    header_len = int.from_bytes(data[:8], "little")
    header = json.loads(data[8 : 8 + header_len])
    assert "__metadata__" in header and HEADER_KEY in header["__metadata__"]


def test_a_damaged_header_is_refused_not_read_as_another_limit(tmp_path: Path) -> None:
    path = save_policy(tmp_path / "pd.policy.safetensors", PdHopPolicy(PdHopParameters(), torque_limit=1.17))
    data = path.read_bytes()
    at = data.find(b"1.17")
    assert at > 0
    path.write_bytes(data[:at + 3] + b"3" + data[at + 4:])  # 1.17 -> 1.13: still a valid limit
    with pytest.raises(PolicyFileError, match="header does not match its sha256"):
        load_policy(path)
    # A file written before the digest (no second metadata entry) still loads; a damaged key does not.
    legacy = tmp_path / "legacy.policy.safetensors"
    save_file({}, str(legacy), metadata={HEADER_KEY: json.dumps(read_header_of(data))})
    assert load_policy(legacy).torque_limit == 1.17
    save_file({}, str(legacy), metadata={HEADER_KEY: json.dumps(read_header_of(data)), "hopper_policy_sha25v": "0"})
    with pytest.raises(PolicyFileError, match=r"unknown entries \['hopper_policy_sha25v'\]"):
        load_policy(legacy)


def read_header_of(data: bytes) -> dict:
    import struct

    length = struct.unpack("<Q", data[:8])[0]
    return json.loads(json.loads(data[8:8 + length])["__metadata__"][HEADER_KEY])


@pytest.mark.parametrize("scale,words", [(1e100, "non-finite"), (1e3, "beyond any sane torque")])
def test_a_finite_but_absurd_net_is_refused_at_load_saying_which(tmp_path: Path, scale: float, words: str) -> None:
    """Every weight finite, so the tensor checks pass; run on the nominal states the net's torque is
    inf or astronomic. Clamped it would be a bang-bang controller, so the file is refused."""
    good = _policies(np.random.default_rng(3))["feedback_net"]
    absurd = FeedbackNetPolicy([w * scale for w in good.weights], good.biases, good.input_mean, good.input_std,
                               activation=good.activation, robot=good.robot, torque_limit=good.torque_limit)
    path = save_policy(tmp_path / "absurd.policy.safetensors", absurd)
    with pytest.raises(PolicyFileError) as info:
        load_policy(path)
    message = str(info.value)
    assert message.startswith(f"{path}: refused, its ") and words in message and "nominal state" in message
    assert "\n" not in message
    load_policy(save_policy(tmp_path / "good.policy.safetensors", good))  # the same net unscaled loads
