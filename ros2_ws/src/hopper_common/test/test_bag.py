"""Bag I/O against real bags: written by our writer, cut by a kill, truncated, garbage, wrong types."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

from hopper_common import topics
from hopper_common.bag.read import BagError, read_bag
from hopper_common.bag.rollout import (
    HOPPER_STATE_TYPE,
    MSG_DIR_ENV,
    POLICY_OUTPUT_TYPE,
    TORQUE_COMMAND_TYPE,
    hopper_msg_dir,
    hopper_typestore,
    read_rollout_bag,
    read_rollout_episodes,
    write_rollout_bag,
)
from hopper_common.bag.write import BagWriter


def _episode(steps: int = 50, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(steps + 1, 7))
    x[:, 6] = rng.integers(0, 2, steps + 1)
    return dict(
        states=x,
        commands=rng.uniform(-1.0, 1.0, size=(steps, 2)),
        stamps_ns=1_000_000_000 + np.arange(steps + 1, dtype=np.int64) * 10_000_000,
        terms=dict(
            k=rng.normal(size=(steps, 2)),
            K=rng.normal(size=(steps, 2, 7)),
            x_desired=rng.normal(size=(steps, 7)),
        ),
        foot_force=rng.uniform(0.0, 5.0, steps + 1),
    )


def _write(path: Path, ep: dict, **kw) -> Path:
    return write_rollout_bag(
        path, ep["states"], ep["commands"], ep["stamps_ns"], policy_terms=ep["terms"],
        policy_name="tvlg:unit", foot_force=ep["foot_force"], **kw,
    )


def _header(store, stamp_ns: int):
    T = store.types
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](stamp_ns // 10**9, stamp_ns % 10**9), frame_id=""
    )


def _state_msg(store, stamp_ns: int, x) -> object:
    return store.types[HOPPER_STATE_TYPE](
        header=_header(store, stamp_ns), h=x[0], h_dot=x[1], phi_h=x[2], phi_h_dot=x[3],
        phi_k=x[4], phi_k_dot=x[5], contact=bool(x[6]), foot_force=0.0, robot_id="hopper",
    )


def _command_msg(store, stamp_ns: int, hip: float, knee: float) -> object:
    return store.types[TORQUE_COMMAND_TYPE](header=_header(store, stamp_ns), hip=hip, knee=knee)


# ------------------------------------------------------------------------------------------
# Round trip and rosbag2 compatibility
# ------------------------------------------------------------------------------------------


def test_rollout_round_trip_is_exact(tmp_path: Path) -> None:
    ep = _episode()
    _write(tmp_path / "bag", ep, metadata={"seed": 7, "gamma": 0.1})
    r = read_rollout_bag(tmp_path / "bag")
    np.testing.assert_array_equal(r.states, ep["states"])
    np.testing.assert_array_equal(r.commands, ep["commands"])
    np.testing.assert_array_equal(r.stamps_ns, ep["stamps_ns"])
    np.testing.assert_array_equal(r.foot_force, ep["foot_force"])
    np.testing.assert_array_equal(r.k, ep["terms"]["k"])
    np.testing.assert_array_equal(r.K, ep["terms"]["K"])
    np.testing.assert_array_equal(r.x_desired, ep["terms"]["x_desired"])
    dx = ep["states"][:-1] - ep["terms"]["x_desired"]
    expected_u = ep["terms"]["k"] + np.einsum("tij,tj->ti", ep["terms"]["K"], dx)
    np.testing.assert_allclose(r.u_mean, expected_u, rtol=0, atol=1e-12)
    assert r.num_steps == 50 and r.policy == "tvlg:unit"
    assert r.metadata == {"seed": 7, "gamma": 0.1}
    assert not r.recovered and r.warnings == []


def test_rollout_without_policy_terms_or_foot_force(tmp_path: Path) -> None:
    ep = _episode(steps=5)
    write_rollout_bag(tmp_path / "bag", ep["states"], ep["commands"], ep["stamps_ns"])
    r = read_rollout_bag(tmp_path / "bag")
    assert r.k is None and r.K is None and r.x_desired is None and r.u_mean is None
    assert not r.has_policy_terms
    assert np.all(np.isnan(r.foot_force))
    np.testing.assert_array_equal(r.commands, ep["commands"])


def test_written_bag_is_a_valid_rosbag2_directory(tmp_path: Path) -> None:
    ep = _episode(steps=20)
    bag = _write(tmp_path / "bag", ep)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["bag.mcap"] and (bag / "bag.mcap").is_file()
    assert info["message_count"] == 21 + 20 + 20
    by_topic = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {n: t["message_count"] for n, t in by_topic.items()} == {
        topics.STATE: 21, topics.COMMAND: 20, topics.POLICY_OUTPUT: 20,
    }
    assert by_topic[topics.STATE]["topic_metadata"]["type"] == HOPPER_STATE_TYPE
    for t in by_topic.values():
        assert t["topic_metadata"]["serialization_format"] == "cdr"
        assert t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
        assert t["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    assert info["starting_time"]["nanoseconds_since_epoch"] == int(ep["stamps_ns"][0])
    assert info["duration"]["nanoseconds"] == int(ep["stamps_ns"][-1] - ep["stamps_ns"][0])

    # rosbags' own rosbag2 reader opens it and decodes our (unpadded) CDR.
    from rosbags.rosbag2 import Reader

    store = hopper_typestore()
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {topics.STATE: 21, topics.COMMAND: 20, topics.POLICY_OUTPUT: 20}
        states = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()
                  if c.topic == topics.STATE]
    assert [s.h for s in states] == list(ep["states"][:, 0])

    # The MCAP profile and schemas are the ones ros2 bag expects.
    from mcap.reader import make_reader

    with open(bag / "bag.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}


def test_generic_writer_accepts_dds_bytes_with_trailing_padding(tmp_path: Path) -> None:
    store = hopper_typestore()
    with BagWriter(tmp_path / "rec", custom_data={"robot": "sim"}, typestore=hopper_typestore()) as bag:
        bag.add_topic(topics.COMMAND, "hopper_msgs/TorqueCommand")
        bag.add_topic(topics.TERRAIN, "hopper_msgs/msg/Terrain", qos={"durability": "transient_local", "depth": 1})
        for i in range(10):
            raw = bytes(store.serialize_cdr(_command_msg(store, i, 0.1 * i, -0.1 * i), TORQUE_COMMAND_TYPE))
            bag.write(topics.COMMAND, raw + b"\x00" * 4, i)  # Fast-CDR pads DDS payloads
        bag.write(topics.TERRAIN, store.types["hopper_msgs/msg/Terrain"](floor_height=0.0, slope=0.1), 3)
    with pytest.raises(Exception):  # why the reader is mcap_ros2, not rosbags' decoder
        store.deserialize_cdr(raw + b"\x00" * 4, TORQUE_COMMAND_TYPE)
    contents = read_bag(tmp_path / "rec")
    assert contents.custom_data == {"robot": "sim"}
    commands = contents.by_topic(topics.COMMAND)
    assert [m.message.hip for m in commands] == [0.1 * i for i in range(10)]
    assert contents.by_topic(topics.TERRAIN)[0].message.slope == 0.1
    info = contents.metadata
    terrain = [t for t in info["topics_with_message_count"] if t["topic_metadata"]["name"] == topics.TERRAIN][0]
    assert terrain["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"


def test_rclpy_serialized_messages_read_back(tmp_path: Path) -> None:
    serialization = pytest.importorskip("rclpy.serialization")
    msgs = pytest.importorskip("hopper_msgs.msg")
    state = msgs.HopperState(h=0.25, phi_h=1.3, phi_k=2.3, contact=True, foot_force=3.5)
    state.header.stamp.sec, state.header.stamp.nanosec = 2, 500
    with BagWriter(tmp_path / "rec", typestore=hopper_typestore()) as bag:
        bag.add_topic(topics.STATE, HOPPER_STATE_TYPE)
        bag.write(topics.STATE, serialization.serialize_message(state), 2_000_000_500)
    (m,) = read_bag(tmp_path / "rec").messages
    assert (m.message.h, m.message.phi_k, m.message.contact, m.message.foot_force) == (0.25, 2.3, True, 3.5)
    assert m.message.header.stamp.nanosec == 500


# ------------------------------------------------------------------------------------------
# Writer errors
# ------------------------------------------------------------------------------------------


def test_writer_rejects_bad_use(tmp_path: Path) -> None:
    store = hopper_typestore()
    bag = BagWriter(tmp_path / "bag", typestore=hopper_typestore())
    with pytest.raises(BagError, match="unknown message type 'hopper_msgs/msg/Nope'"):
        bag.add_topic("/x", "hopper_msgs/msg/Nope")
    bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
    with pytest.raises(BagError, match="already added"):
        bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
    with pytest.raises(BagError, match="topic /hopper/state was not added"):
        bag.write(topics.STATE, b"\x00\x01\x00\x00", 0)
    with pytest.raises(BagError, match="not serialized CDR"):
        bag.write(topics.COMMAND, b"garbage!", 0)
    with pytest.raises(BagError, match="has type hopper_msgs/msg/HopperState"):
        bag.write(topics.COMMAND, _state_msg(store, 0, np.zeros(7)), 0)
    with pytest.raises(BagError, match="non-negative int"):
        bag.write(topics.COMMAND, _command_msg(store, 0, 0, 0), -5)
    with pytest.raises(BagError, match="unknown QoS reliability 'sometimes'"):
        bag.add_topic(topics.STATE, HOPPER_STATE_TYPE, qos={"reliability": "sometimes"})
    bag.close()
    with pytest.raises(BagError, match="closed"):
        bag.write(topics.COMMAND, _command_msg(store, 0, 0, 0), 0)
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "bag", typestore=hopper_typestore())


def test_write_rollout_validates_its_arrays(tmp_path: Path) -> None:
    ep = _episode(steps=4)
    x, u, s = ep["states"], ep["commands"], ep["stamps_ns"]
    with pytest.raises(BagError, match=r"commands has shape \(3, 2\), expected \(4, 2\)"):
        write_rollout_bag(tmp_path / "a", x, u[:3], s)
    bad = x.copy()
    bad[2, 1] = np.nan
    with pytest.raises(BagError, match=r"states\[2, 1\] is nan"):
        write_rollout_bag(tmp_path / "b", bad, u, s)
    with pytest.raises(BagError, match="strictly increasing"):
        write_rollout_bag(tmp_path / "c", x, u, s[::-1].copy())
    half = x.copy()
    half[1, 6] = 0.5
    with pytest.raises(BagError, match=r"states\[1\].contact is 0.5"):
        write_rollout_bag(tmp_path / "d", half, u, s)
    with pytest.raises(BagError, match=r"K has shape \(4, 7, 2\)"):
        write_rollout_bag(tmp_path / "e", x, u, s, policy_terms={**ep["terms"], "K": np.zeros((4, 7, 2))})
    with pytest.raises(BagError, match="policy_terms lacks 'x_desired'"):
        write_rollout_bag(tmp_path / "f", x, u, s, policy_terms={"k": ep["terms"]["k"], "K": ep["terms"]["K"]})
    assert not any((tmp_path / n).exists() for n in "abcdef")


def test_missing_hopper_msgs_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(MSG_DIR_ENV, raising=False)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    with pytest.raises(BagError, match="hopper_msgs is not installed"):
        hopper_typestore()
    with pytest.raises(BagError, match="no .msg files"):
        hopper_typestore(tmp_path)


# ------------------------------------------------------------------------------------------
# Kills, truncation, garbage
# ------------------------------------------------------------------------------------------

_KILLED_RECORDER = textwrap.dedent(
    """
    import os, signal, sys
    import numpy as np
    from hopper_common import topics
    from hopper_common.bag.rollout import HOPPER_STATE_TYPE, TORQUE_COMMAND_TYPE, hopper_typestore
    from hopper_common.bag.write import BagWriter
    path, steps = sys.argv[1], int(sys.argv[2])
    bag = BagWriter(path, chunk_duration_s=0.2, typestore=hopper_typestore())
    bag.add_topic(topics.STATE, HOPPER_STATE_TYPE)
    bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
    State, Command = bag.message_class(HOPPER_STATE_TYPE), bag.message_class(TORQUE_COMMAND_TYPE)
    Header, Time = bag.message_class("std_msgs/msg/Header"), bag.message_class("builtin_interfaces/msg/Time")
    for t in range(steps):
        stamp = 10_000_000 * (t + 1)
        header = Header(stamp=Time(0, stamp), frame_id="")
        bag.write(topics.STATE, State(header=header, h=0.001 * t, h_dot=0.0, phi_h=1.3, phi_h_dot=0.0,
                                      phi_k=2.3, phi_k_dot=0.0, contact=False, foot_force=0.0, robot_id="hopper"), stamp)
        bag.write(topics.COMMAND, Command(header=header, hip=0.01 * t, knee=-0.01 * t), stamp)
    print(bag.flushed_message_count, bag.message_count, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
    """
)


def test_killed_recorder_keeps_every_flushed_chunk(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run(
        [sys.executable, "-c", _KILLED_RECORDER, str(tmp_path / "rec"), "95"],
        capture_output=True, text=True, env=env, timeout=60,
    )
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    flushed, written = map(int, proc.stdout.split())
    assert 0 < flushed < written == 190
    assert not (tmp_path / "rec" / "metadata.yaml").exists()

    with pytest.raises(BagError, match="metadata.yaml is missing"):
        read_bag(tmp_path / "rec", allow_recovery=False)
    contents = read_bag(tmp_path / "rec")
    assert contents.recovered and len(contents.messages) == flushed
    assert any(f"recovered {flushed} messages" in w for w in contents.warnings)

    r = read_rollout_bag(tmp_path / "rec")
    assert r.recovered
    states_kept, commands_kept = (flushed + 1) // 2, flushed // 2  # written state, command, state, ...
    steps = min(commands_kept, states_kept - 1)
    assert r.num_steps == steps
    np.testing.assert_allclose(r.states[:, 0], 0.001 * np.arange(steps + 1))
    np.testing.assert_allclose(r.commands[:, 0], 0.01 * np.arange(steps))


def _chunked_rollout_bag(path: Path, steps: int = 200) -> tuple[Path, dict]:
    ep = _episode(steps=steps, seed=1)
    store = hopper_typestore()
    with BagWriter(path, chunk_duration_s=0.1, typestore=hopper_typestore()) as bag:
        for topic, type_name in ((topics.STATE, HOPPER_STATE_TYPE), (topics.COMMAND, TORQUE_COMMAND_TYPE)):
            bag.add_topic(topic, type_name)
        for t in range(steps + 1):
            stamp = int(ep["stamps_ns"][t])
            bag.write(topics.STATE, _state_msg(store, stamp, ep["states"][t]), stamp)
            if t < steps:
                bag.write(topics.COMMAND, _command_msg(store, stamp, *ep["commands"][t]), stamp)
    return path, ep


@pytest.mark.parametrize("keep_fraction", [0.3, 0.75, 0.97])
def test_truncated_mcap_reads_its_complete_chunks(tmp_path: Path, keep_fraction: float) -> None:
    bag, ep = _chunked_rollout_bag(tmp_path / "bag")
    mcap = bag / "bag.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * keep_fraction)])

    with pytest.raises(BagError, match="truncated or corrupt"):
        read_rollout_bag(bag, allow_recovery=False)
    r = read_rollout_bag(bag)
    assert r.recovered and any("recovered" in w for w in r.warnings)
    assert 0 < r.num_steps <= 200  # a cut inside the summary section loses no message
    np.testing.assert_array_equal(r.states, ep["states"][: r.num_steps + 1])
    np.testing.assert_array_equal(r.commands, ep["commands"][: r.num_steps])
    # Chunks span 0.1 s = 10 steps: at most the last (unfinished) chunk is lost.
    kept_bytes = int(len(data) * keep_fraction)
    assert r.num_steps >= 200 * kept_bytes / len(data) - 25


def test_garbage_and_missing_files_are_bag_errors(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no such bag"):
        read_bag(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no metadata.yaml and no .mcap"):
        read_bag(tmp_path / "empty")

    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "garbage.mcap").write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(BagError, match=r"garbage.mcap: not an MCAP file"):
        read_rollout_bag(garbage)

    bag = _write(tmp_path / "bag", _episode(steps=3))
    (bag / "bag.mcap").unlink()
    with pytest.raises(BagError, match=r"metadata.yaml lists \['bag.mcap'\], which is missing"):
        read_rollout_bag(bag)

    bag = _write(tmp_path / "bag2", _episode(steps=3))
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    with pytest.raises(BagError, match="metadata.yaml is unreadable"):
        read_rollout_bag(bag)


def test_corrupted_chunk_record_is_detected(tmp_path: Path) -> None:
    bag = _write(tmp_path / "bag", _episode(steps=30))
    mcap = bag / "bag.mcap"
    data = bytearray(mcap.read_bytes())
    header_length = int.from_bytes(data[9:17], "little")
    chunk = 8 + 1 + 8 + header_length  # magic, header record, then the first chunk record
    assert data[chunk] == 0x06
    data[chunk + 1 : chunk + 9] = (2**62).to_bytes(8, "little")  # absurd record length
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match="bag.mcap is truncated or corrupt"):
        read_rollout_bag(bag)


# ------------------------------------------------------------------------------------------
# Content errors
# ------------------------------------------------------------------------------------------


def test_missing_topic_and_wrong_type(tmp_path: Path) -> None:
    store = hopper_typestore()
    with BagWriter(tmp_path / "only_states", typestore=hopper_typestore()) as bag:
        bag.add_topic(topics.STATE, HOPPER_STATE_TYPE)
        bag.write(topics.STATE, _state_msg(store, 1, np.zeros(7)), 1)
    with pytest.raises(BagError, match="topic /hopper/command is missing"):
        read_rollout_bag(tmp_path / "only_states")

    with BagWriter(tmp_path / "wrong", typestore=hopper_typestore()) as bag:
        bag.add_topic(topics.STATE, TORQUE_COMMAND_TYPE)
        bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
        bag.write(topics.STATE, _command_msg(store, 1, 0, 0), 1)
    with pytest.raises(BagError, match="topic /hopper/state has type hopper_msgs/msg/TorqueCommand, "
                                       "expected hopper_msgs/msg/HopperState"):
        read_rollout_bag(tmp_path / "wrong")

    with BagWriter(tmp_path / "wrong_output", typestore=hopper_typestore()) as bag:
        bag.add_topic(topics.STATE, HOPPER_STATE_TYPE)
        bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
        bag.add_topic(topics.POLICY_OUTPUT, TORQUE_COMMAND_TYPE)
    with pytest.raises(BagError, match=f"expected {POLICY_OUTPUT_TYPE}"):
        read_rollout_bag(tmp_path / "wrong_output")


def _rollout_by_hand(path: Path, states: list, command_stamps: list[int]) -> Path:
    store = hopper_typestore()
    with BagWriter(path, typestore=hopper_typestore()) as bag:
        bag.add_topic(topics.STATE, HOPPER_STATE_TYPE)
        bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
        for i, x in enumerate(states):
            bag.write(topics.STATE, _state_msg(store, (i + 1) * 10, x), (i + 1) * 10)
        for stamp in command_stamps:
            bag.write(topics.COMMAND, _command_msg(store, stamp, 0.1, 0.2), stamp)
    return path


def test_nan_state_is_named(tmp_path: Path) -> None:
    states = [np.zeros(7) for _ in range(4)]
    states[2][4] = np.nan
    bag = _rollout_by_hand(tmp_path / "nan", states, [10, 20, 30])
    with pytest.raises(BagError, match=r"state at stamp 30 ns has phi_k = nan"):
        read_rollout_bag(bag)


def test_counts_and_stamp_matching(tmp_path: Path) -> None:
    z = [np.zeros(7) for _ in range(5)]
    ok = read_rollout_bag(_rollout_by_hand(tmp_path / "ok", z, [30, 10, 20, 40]))  # order-independent
    assert ok.num_steps == 4 and list(ok.stamps_ns) == [10, 20, 30, 40, 50] and not ok.warnings

    # A live recording: the controller answered the last state too, its outcome was never recorded.
    live = read_rollout_bag(_rollout_by_hand(tmp_path / "live", z, [10, 20, 30, 40, 50]))
    assert live.num_steps == 4 and list(live.stamps_ns) == [10, 20, 30, 40, 50]
    assert live.warnings == [f"{tmp_path / 'live'}: read 1 episode(s) of 4 steps; dropped "
                             "1 /hopper/command message(s) in no episode"]

    short = read_rollout_bag(_rollout_by_hand(tmp_path / "short", z, [10, 20, 30]))
    assert short.num_steps == 3 and "1 /hopper/state message(s) in no episode" in short.warnings[0]
    orphan = read_rollout_bag(_rollout_by_hand(tmp_path / "orphan", z, [10, 20, 30, 40, 55]))
    assert orphan.num_steps == 4
    assert "1 /hopper/command message(s) from after the last recorded state" in orphan.warnings[0]
    with pytest.raises(BagError, match="holds 2 episodes"):  # state 20 unanswered: the step is unknown
        read_rollout_bag(_rollout_by_hand(tmp_path / "gap", z, [10, 30, 40]))
    with pytest.raises(BagError, match="two /hopper/command messages carry header stamp 20"):
        read_rollout_bag(_rollout_by_hand(tmp_path / "dup", z, [10, 20, 20, 30]))


# ------------------------------------------------------------------------------------------
# Integrity: chunk, data-section and summary CRCs
# ------------------------------------------------------------------------------------------


def _flip_bit_in_value(mcap: Path, value: float, bit: int = 52) -> int:
    """Flip one bit of the (first) little-endian float64 ``value`` in ``mcap``; return its offset."""
    import struct

    data = bytearray(mcap.read_bytes())
    offset = data.find(struct.pack("<d", value))
    assert offset > 0, f"{value} not found in {mcap}"
    data[offset + bit // 8] ^= 1 << (bit % 8)
    mcap.write_bytes(bytes(data))
    return offset


def test_every_chunk_and_section_carries_a_crc(tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap.records import Chunk, DataEnd
    from mcap.stream_reader import StreamReader

    bag, _ = _chunked_rollout_bag(tmp_path / "bag", steps=50)
    with open(bag / "bag.mcap", "rb") as f:
        records = list(StreamReader(f, emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) >= 5 and all(c.uncompressed_crc != 0 for c in chunks)
    assert [r for r in records if isinstance(r, DataEnd)][0].data_section_crc != 0
    with open(bag / "bag.mcap", "rb") as f:
        assert make_reader(f).get_summary() is not None  # ros2 bag's seeking reader uses the summary
    assert not read_bag(bag).warnings


def test_a_flipped_bit_in_message_data_is_never_read_as_data(tmp_path: Path) -> None:
    # The knee angle 2.03 rad must not come back as another angle (here 4.06: the exponent's bit).
    states = np.zeros((31, 7))
    states[:, 4] = 2.0 + 0.001 * np.arange(31)
    states[3, 4] = 2.03
    bag = write_rollout_bag(tmp_path / "bag", states, np.zeros((30, 2)), np.arange(31, dtype=np.int64) * 10_000_000)
    _flip_bit_in_value(bag / "bag.mcap", 2.03)
    with pytest.raises(BagError, match=r"bag.mcap: chunk 1 \(log time 0 to 300000000 ns, .*\) fails its CRC"):
        read_rollout_bag(bag, allow_recovery=False)
    with pytest.raises(BagError, match="fails its CRC: dropped unread"):  # the one chunk held every message
        read_rollout_bag(bag)


def test_a_corrupt_chunk_of_a_long_recording_is_dropped_and_named(tmp_path: Path) -> None:
    bag, ep = _chunked_rollout_bag(tmp_path / "bag", steps=200)  # chunks of 0.1 s = 10 steps
    victim = float(ep["states"][105, 4])
    _flip_bit_in_value(bag / "bag.mcap", victim)
    recording = read_rollout_episodes(bag)
    assert recording.recovered
    (damage,) = [w for w in recording.warnings if "fails its CRC" in w]
    assert "bag.mcap: chunk 11 (log time 2000000000 to 2100000000 ns" in damage
    first, second = recording.episodes  # the hole in the stamps cuts the recording
    assert first.stamps_ns[-1] < ep["stamps_ns"][105] < second.stamps_ns[0]
    for episode in recording.episodes:  # what is read is what was written
        index = np.searchsorted(ep["stamps_ns"], episode.stamps_ns)
        np.testing.assert_array_equal(episode.states, ep["states"][index])
        np.testing.assert_array_equal(episode.commands, ep["commands"][index[:-1]])
    assert first.num_steps + second.num_steps >= 200 - 12


def test_a_corrupt_first_chunk_leaves_the_others_readable(tmp_path: Path) -> None:
    # The first chunk declares the schemas and channels; the summary repeats them.
    bag, ep = _chunked_rollout_bag(tmp_path / "bag", steps=200)
    _flip_bit_in_value(bag / "bag.mcap", float(ep["states"][2, 4]))
    recording = read_rollout_episodes(bag)
    assert any("chunk 1 (" in w and "fails its CRC" in w for w in recording.warnings)
    (episode,) = recording.episodes
    assert episode.stamps_ns[0] > ep["stamps_ns"][2] and episode.num_steps >= 180
    index = np.searchsorted(ep["stamps_ns"], episode.stamps_ns)
    np.testing.assert_array_equal(episode.states, ep["states"][index])

    mcap = bag / "bag.mcap"  # without the summary (a killed recorder) those messages cannot be decoded
    data = mcap.read_bytes()
    footer = len(data) - 8 - 29
    mcap.write_bytes(data[: int.from_bytes(data[footer + 9:footer + 17], "little")])
    contents = read_bag(bag)
    assert contents.recovered and not contents.messages
    assert any("messages on channel(s) [1, 2], declared nowhere readable: dropped" in w for w in contents.warnings)


def test_damage_outside_the_chunks_is_reported(tmp_path: Path) -> None:
    bag = _write(tmp_path / "bag", _episode(steps=30))
    mcap = bag / "bag.mcap"
    clean = mcap.read_bytes()
    footer = len(clean) - 8 - 29  # closing magic; footer record: opcode, length, 2 offsets, CRC
    summary_start = int.from_bytes(clean[footer + 9:footer + 17], "little")
    data = bytearray(clean)
    data[summary_start + 16] ^= 0x01  # a letter of the first schema name repeated in the summary
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match="the summary section fails its CRC"):
        read_bag(bag, allow_recovery=False)
    contents = read_bag(bag)  # the data itself is intact and read
    assert contents.recovered and len(contents.by_topic(topics.STATE)) == 31

    header_length = int.from_bytes(clean[9:17], "little")
    chunk = 8 + 9 + header_length  # magic, header record, then the chunk record
    assert clean[chunk] == 0x06
    message_index = chunk + 9 + int.from_bytes(clean[chunk + 1:chunk + 9], "little")
    assert clean[message_index] == 0x07
    data = bytearray(clean)
    data[message_index + 9 + 2 + 4 + 3] ^= 0x10  # a log time in the index, outside every chunk
    mcap.write_bytes(bytes(data))
    with pytest.raises(BagError, match="the data section fails its CRC"):
        read_bag(bag, allow_recovery=False)


def test_bags_written_without_crcs_say_they_cannot_be_checked(tmp_path: Path) -> None:
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = hopper_typestore()
    with Writer(tmp_path / "old", version=9, storage_plugin=StoragePlugin.MCAP) as writer:  # as bags were written
        conn = writer.add_connection(topics.STATE, HOPPER_STATE_TYPE, typestore=store)
        writer.write(conn, 1, bytes(store.serialize_cdr(_state_msg(store, 1, np.zeros(7)), HOPPER_STATE_TYPE)))
    contents = read_bag(tmp_path / "old", allow_recovery=False)
    assert len(contents.messages) == 1 and not contents.recovered
    assert contents.warnings == [f"{tmp_path / 'old'}: old.mcap: 1 of 1 chunks carry no CRC (written before CRCs "
                                 "were): a flipped bit in them cannot be detected"]


def test_a_bag_of_states_without_robot_id_still_reads(tmp_path: Path) -> None:
    """Bags recorded before states carried their robot: each bag embeds its own definitions."""
    old_dir = tmp_path / "msg"
    old_dir.mkdir()
    for f in hopper_msg_dir().glob("*.msg"):  # the definitions this workspace writes
        text = f.read_text()
        if f.name == "HopperState.msg":
            assert "string robot_id" in text
            text = text[:text.index("\n# Which robot measured")] + "\n"
        (old_dir / f.name).write_text(text)
    path = tmp_path / "old"
    with BagWriter(path, typestore=hopper_typestore(old_dir)) as bag:
        bag.add_topic(topics.STATE, HOPPER_STATE_TYPE)
        bag.add_topic(topics.COMMAND, TORQUE_COMMAND_TYPE)
        State, Command = bag.message_class(HOPPER_STATE_TYPE), bag.message_class(TORQUE_COMMAND_TYPE)
        Header, Time = bag.message_class("std_msgs/msg/Header"), bag.message_class("builtin_interfaces/msg/Time")
        for t in range(5):
            header = Header(stamp=Time(1, 10_000_000 * t), frame_id="")
            bag.write(topics.STATE, State(header=header, h=0.2 + 0.01 * t, h_dot=0.0, phi_h=1.3, phi_h_dot=0.0,
                                          phi_k=2.3, phi_k_dot=0.0, contact=False, foot_force=0.5), 10**9 + 10**7 * t)
            if t < 4:
                bag.write(topics.COMMAND, Command(header=header, hip=0.1, knee=-0.1), 10**9 + 10**7 * t)
    rollout = read_rollout_bag(path)
    np.testing.assert_allclose(rollout.states[:, 0], 0.2 + 0.01 * np.arange(5))
    assert not hasattr(read_bag(path).messages[0].message, "robot_id")
