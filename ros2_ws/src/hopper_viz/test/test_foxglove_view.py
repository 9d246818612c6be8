"""foxglove_view as the Foxglove app meets it: a WebSocket client of our own speaks the Foxglove
WebSocket protocol to the viewer while sim_node and policy_node hop, and decodes what arrives."""

from __future__ import annotations

import base64
import json
import math
import re
import struct
import subprocess
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
import yaml

from hopper_common.testing import Process, ros2_run, wait_until

# The test process's own DDS domain, loopback-only, comes from the harness (hopper_common.testing).
pytestmark = [pytest.mark.ros, pytest.mark.multiprocess, pytest.mark.slow]
# The protocol's name in the Foxglove SDK (0.30) and in the older ros-foxglove-bridge servers.
FOXGLOVE_SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def wait_for_port(viewer: Process, timeout_s: float = 60.0) -> int:
    def said() -> re.Match | None:
        return re.search(r"ws://127\.0\.0\.1:(\d+)", viewer.output())

    wait_until(said, timeout_s, what="the viewer to say where it serves", alive={"foxglove_view": viewer})
    return int(said().group(1))


@pytest.fixture(scope="module")
def viewer(tmp_path_factory):
    logs = tmp_path_factory.mktemp("viewer")
    started = [
        Process(ros2_run("hopper_viz", "foxglove_view", "-p", "port:=0"), logs / "viewer.log"),
        Process(ros2_run("hopper_controller", "policy_node"), logs / "policy.log"),
        Process(ros2_run("hopper_sim", "sim_node"), logs / "sim.log"),
    ]
    try:
        yield wait_for_port(started[0]), started
    finally:
        for process in reversed(started):
            process.stop()


def protobuf_class(channel: dict):
    """The message class of a protobuf channel, from the FileDescriptorSet the server advertised."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def collect(port: int, topics: list[str], seconds: float) -> tuple[str, dict, dict[str, list[tuple[int, bytes]]]]:
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}", subprotocols=FOXGLOVE_SUBPROTOCOLS, open_timeout=10) as ws:
        server_info = json.loads(ws.recv(timeout=10))
        assert server_info["op"] == "serverInfo", server_info
        channels: dict[str, dict] = {}
        deadline = time.monotonic() + 30
        while not set(topics) <= set(channels):  # channels are advertised as the viewer creates them
            assert time.monotonic() < deadline, f"advertised only {sorted(channels)}"
            message = ws.recv(timeout=10)
            if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                channels.update({c["topic"]: c for c in json.loads(message)["channels"]})
        by_subscription = {i: topic for i, topic in enumerate(topics)}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": channels[topic]["id"]} for i, topic in by_subscription.items()]}))
        received: dict[str, list[tuple[int, bytes]]] = {topic: [] for topic in topics}
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            message = ws.recv(timeout=10)
            if isinstance(message, bytes) and message[0] == MESSAGE_DATA:
                subscription, log_time = struct.unpack_from("<IQ", message, 1)
                received[by_subscription[subscription]].append((log_time, message[13:]))
        return ws.subprotocol, channels, received


def test_foxglove_client_receives_the_hopping_stack(viewer):
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String

    from hopper_common.rollout_bag import hopper_typestore
    from hopper_msgs.msg import HopperState, PolicyOutput

    port, processes = viewer
    wanted = ["/hopper/state", "/hopper/policy_output", "/hopper/command", "/joint_states", "/hopper/terrain",
              "/robot_description", "/hopper/transforms", "/hopper/scene"]
    # Discovery and the simulator's start take a few seconds: wait until states flow, then measure.
    deadline = time.monotonic() + 60
    while True:
        subprotocol, channels, received = collect(port, ["/hopper/state"], 1.0)
        if len(received["/hopper/state"]) > 50 or time.monotonic() > deadline:
            break
    subprotocol, channels, received = collect(port, wanted, 3.0)
    assert subprotocol in FOXGLOVE_SUBPROTOCOLS

    # The stack's topics: CDR with the ros2msg schema the bags carry, so one layout reads both.
    store = hopper_typestore()
    for topic, type_name in (("/hopper/state", "hopper_msgs/msg/HopperState"),
                             ("/hopper/policy_output", "hopper_msgs/msg/PolicyOutput")):
        channel = channels[topic]
        assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == ("cdr", "ros2msg", type_name)
        assert channel["schema"] == store.generate_msgdef(type_name, ros_version=2)[0]

    states = [deserialize_message(data, HopperState) for _, data in received["/hopper/state"]]
    stamps = [s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec for s in states]
    assert len(states) >= 2
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert 90.0 <= rate <= 110.0, rate  # every state at 100 Hz of robot time, none dropped
    log_times = [t for t, _ in received["/hopper/state"]]
    wall_rate = (len(log_times) - 1) / ((log_times[-1] - log_times[0]) * 1e-9)
    assert 80.0 <= wall_rate <= 120.0, wall_rate
    assert all(math.isfinite(s.h) and -0.5 < s.h < 1.0 for s in states)
    assert max(s.h for s in states) - min(s.h for s in states) > 0.02, "the leg is hopping"
    outputs = [deserialize_message(data, PolicyOutput) for _, data in received["/hopper/policy_output"]]
    assert len(outputs) >= 0.8 * len(states) and all(len(o.gains) == 14 for o in outputs)

    # The leg in 3D: transforms of the URDF's joints at the measured positions, and its visuals.
    transforms_class = protobuf_class(channels["/hopper/transforms"])
    trees = [transforms_class.FromString(data) for _, data in received["/hopper/transforms"]]
    measured = [t for t in trees if t.transforms[0].child_frame_id == "rail_anchor"]
    desired = [t for t in trees if t.transforms[0].child_frame_id == "desired/rail_anchor"]
    assert len(measured) >= 0.8 * len(states) and desired
    frames = [(f.parent_frame_id, f.child_frame_id) for f in measured[-1].transforms]
    assert frames == [("world", "rail_anchor"), ("rail_anchor", "base"), ("base", "thigh"), ("thigh", "shank")]
    heights = [t.transforms[1].translation.z for t in measured]
    assert min(heights) >= min(s.h for s in states) - 0.05 and max(heights) - min(heights) > 0.02
    assert all(t.transforms[3].translation.z == pytest.approx(-0.1) for t in measured)  # the sim thigh

    scene_class = protobuf_class(channels["/hopper/scene"])
    scenes = [scene_class.FromString(data) for _, data in received["/hopper/scene"]]
    assert scenes, "the scene is re-sent for clients that connect late"
    entities = {e.id: e for e in scenes[-1].entities}
    assert {"floor", "thigh", "shank", "desired/shank"} <= set(entities)
    assert entities["shank"].frame_id == "shank" and entities["shank"].frame_locked
    assert len(entities["thigh"].cylinders) == 1 and len(entities["shank"].spheres) == 1

    description = deserialize_message(received["/robot_description"][-1][1], String).data
    assert ElementTree.fromstring(description).get("name") == "hopper_sim"
    assert all(p.proc.poll() is None for p in processes), [p.output() for p in processes]


def test_a_client_without_the_foxglove_subprotocol_is_refused(viewer):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    port, _ = viewer
    with pytest.raises(InvalidStatus):
        with connect(f"ws://127.0.0.1:{port}", open_timeout=10):
            pass


@pytest.mark.parametrize("argument, named", [("port:=70000", "port"), ("scene_period_s:=0.0", "scene_period_s"),
                                             ("robot:=moon", "robot"), ("rate_hz:=100.0", "rate_hz")])
def test_bad_parameter_is_a_one_line_config_error(argument, named):
    result = subprocess.run(ros2_run("hopper_viz", "foxglove_view", "-p", argument),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert lines[-1].startswith("foxglove_view: cannot start:") and named in lines[-1]
    assert "Traceback" not in result.stderr


def test_yaml_equals_the_declared_defaults():
    from hopper_common.node_parameters import declared_defaults
    from hopper_viz.foxglove_view import NODE_NAME, ViewSettings

    config = Path(__file__).resolve().parents[1] / "config" / "foxglove_view.yaml"
    assert yaml.safe_load(config.read_text())[NODE_NAME]["ros__parameters"] == declared_defaults(ViewSettings)


def call_foxglove_estop(port: int) -> tuple[dict, list[dict], dict]:
    """As the Foxglove app's Service Call panel does: (serverInfo, advertised services, answer)."""
    from websockets.sync.client import connect

    from hopper_viz.estop_service import parse_service_call_response, service_call_request

    with connect(f"ws://127.0.0.1:{port}", subprotocols=FOXGLOVE_SUBPROTOCOLS, open_timeout=10) as ws:
        server_info = json.loads(ws.recv(timeout=10))
        services: list[dict] = []
        deadline = time.monotonic() + 30
        while not services:
            assert time.monotonic() < deadline, "no advertiseServices from the viewer"
            message = ws.recv(timeout=10)
            if isinstance(message, str) and json.loads(message)["op"] == "advertiseServices":
                services = json.loads(message)["services"]
        ws.send(service_call_request(services[0]["id"], call_id=7))
        while True:
            message = ws.recv(timeout=10)
            if isinstance(message, bytes) and message[0] == 0x03:
                service_id, call_id, encoding, payload = parse_service_call_response(message)
                assert (service_id, call_id, encoding) == (services[0]["id"], 7, "json")
                return server_info, services, json.loads(payload)
            if isinstance(message, str) and json.loads(message)["op"] == "serviceCallFailure":
                return server_info, services, json.loads(message)


def test_foxglove_client_can_estop_and_nothing_else(viewer):
    """Runs last in this module: it leaves policy_node e-stopped."""
    port, processes = viewer
    policy = processes[1]
    server_info, services, answer = call_foxglove_estop(port)
    assert server_info["capabilities"] == ["services"]  # no clientPublish, no parameters
    assert [s["name"] for s in services] == ["/hopper/estop/trigger"]
    assert answer["success"] is True, answer
    assert "policy_node reports: estop: e-stop topic /hopper/estop" in answer["message"]  # the controller's own word
    deadline = time.monotonic() + 20
    while "-> estop: e-stop topic /hopper/estop" not in policy.output():
        assert time.monotonic() < deadline, policy.output()[-2000:]
        time.sleep(0.05)
