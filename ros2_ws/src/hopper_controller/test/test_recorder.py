"""The recording core: topics declared at their first message, raw CDR in, flush by wall time."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hopper_common import topics
from hopper_common.bag.read import BagError, read_bag
from hopper_common.bag.rollout import HOPPER_STATE_TYPE, hopper_typestore
from hopper_common.run_lock import LOCK_NAME
from hopper_controller.recorder import STACK_TOPICS, BagRecorder, TopicSpec, default_bag_name, spec_for


def state_cdr(i: int) -> bytes:
    store = hopper_typestore()
    State = store.types[HOPPER_STATE_TYPE]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    msg = State(header=Header(stamp=Time(1, i), frame_id=""), h=float(i), h_dot=0.0, phi_h=0.0,
                phi_h_dot=0.0, phi_k=0.0, phi_k_dot=0.0, contact=False, foot_force=0.0, robot_id="hopper")
    return bytes(store.serialize_cdr(msg, HOPPER_STATE_TYPE))


def test_every_stack_topic_has_a_type_the_bag_knows():
    store = hopper_typestore()
    for topic in (topics.STATE, topics.COMMAND, topics.POLICY_OUTPUT, topics.JOINT_STATES, topics.TERRAIN,
                  topics.CLOCK, topics.DIAGNOSTICS, topics.ESTOP):
        assert topic in STACK_TOPICS
        assert STACK_TOPICS[topic].type_name in store.types
    assert STACK_TOPICS[topics.TERRAIN].durability == "transient_local"
    assert spec_for("/other") is None and spec_for("/other", "std_msgs/msg/String").type_name == "std_msgs/msg/String"


def test_records_raw_cdr_and_declares_topics_lazily(tmp_path: Path):
    rec = BagRecorder(tmp_path / "bag")
    rec.declare(topics.STATE, STACK_TOPICS[topics.STATE])
    rec.declare(topics.COMMAND, STACK_TOPICS[topics.COMMAND])
    for i in range(5):
        assert rec.write(topics.STATE, state_cdr(i), 10_000 + i)
    assert not rec.write("/unknown", state_cdr(0), 20_000)
    assert "no type declared" in rec.rejected["/unknown"]
    rec.close()
    bag = read_bag(tmp_path / "bag")
    assert not bag.recovered and list(bag.topics) == [topics.STATE]  # no message, no topic
    assert [m.message.h for m in bag.messages] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert [m.log_time_ns for m in bag.messages] == [10_000 + i for i in range(5)]
    assert "/unknown: NOT RECORDED" in rec.summary()


def test_wrong_type_is_rejected_not_written(tmp_path: Path):
    rec = BagRecorder(tmp_path / "bag")
    rec.declare("/x", TopicSpec("nope_msgs/msg/Nothing"))
    assert not rec.write("/x", state_cdr(0), 1)
    assert "unknown message type" in rec.rejected["/x"]
    rec.close()


def test_flush_by_wall_time_when_messages_stop(tmp_path: Path):
    rec = BagRecorder(tmp_path / "bag", chunk_duration_s=1.0)
    rec.declare(topics.STATE, STACK_TOPICS[topics.STATE])
    assert not rec.flush_if_due(0)
    rec.write(topics.STATE, state_cdr(0), 5)
    assert rec.unflushed == 1
    assert not rec.flush_if_due(500_000_000)  # younger than a chunk
    assert rec.flush_if_due(1_000_000_000)
    assert rec.unflushed == 0
    # What was flushed survives a recorder that never closes (read like after a SIGKILL).
    bag = read_bag(tmp_path / "bag")
    assert bag.recovered and len(bag.messages) == 1
    rec.close()


def test_existing_bag_is_never_overwritten(tmp_path: Path):
    (tmp_path / "bag").mkdir()
    with pytest.raises(Exception, match="exists already"):
        BagRecorder(tmp_path / "bag")


def test_default_name_is_rosbag2_style():
    import datetime

    assert default_bag_name(datetime.datetime(2024, 5, 6, 7, 8, 9)) == "rosbag2_2024_05_06-07_08_09"


def test_recorder_yaml_lists_the_stack_topics():
    import yaml

    config = yaml.safe_load((Path(__file__).resolve().parents[1] / "config" / "recorder.yaml").read_text())
    params = config["recorder_node"]["ros__parameters"]
    assert params["topics"] == list(STACK_TOPICS)
    assert set(params) == {"output", "topics", "all_topics", "chunk_duration_s", "discovery_period_s"}


def test_a_second_recorder_into_a_live_bag_names_the_first(tmp_path: Path):
    first = BagRecorder(tmp_path / "bag")
    try:
        with pytest.raises(BagError) as error:
            BagRecorder(tmp_path / "bag")
        assert str(error.value).startswith(f"{tmp_path / 'bag'}: exists already; a bag is never overwritten "
                                           f"(it is being recorded by another live run (pid {os.getpid()}, started ")
    finally:
        first.close()
    assert not (tmp_path / "bag" / LOCK_NAME).exists()
    with pytest.raises(BagError) as error:  # finished: refused as any existing bag, no live holder named
        BagRecorder(tmp_path / "bag")
    assert str(error.value) == f"{tmp_path / 'bag'}: exists already; a bag is never overwritten"




def test_a_full_disk_stops_recording_and_keeps_the_written_chunks(small_disk: Path):
    rec = BagRecorder(small_disk / "bag", chunk_duration_s=0.01)
    rec.declare(topics.STATE, STACK_TOPICS[topics.STATE])
    written = 0
    for i in range(100_000):
        if not rec.write(topics.STATE, state_cdr(i % 1_000_000), 1_000_000_000 + i * 1_000_000):
            break
        written += 1
    assert rec.failure is not None and "No space left on device" in rec.failure, rec.failure
    assert written > 1000  # the disk held more than a few chunks before it filled
    rec.close()  # no summary fits: released without raising
    kept = int(rec.failure.split("; the ")[1].split(" messages")[0])
    contents = read_bag(small_disk / "bag")
    assert contents.recovered and len(contents.messages) >= kept > 0
    assert [m.log_time_ns for m in contents.messages][:kept] == [1_000_000_000 + i * 1_000_000 for i in range(kept)]
