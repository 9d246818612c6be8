"""The e-stop as a Foxglove WebSocket service: the one thing a Foxglove client may ask of the robot.

foxglove_view advertises a single service, :data:`SERVICE_NAME` (the name of policy_node's ROS
service, so the Foxglove app's "Service Call" panel shows the name an operator knows), with the
``services`` capability and JSON encoding. A call publishes True on /hopper/estop, which
policy_node and driver_node latch on, waits for policy_node to report the latch on /diagnostics,
and answers like std_srvs/Trigger (``{"success", "message"}``) with that report.
Nothing else is accepted from clients (no client-publish, no parameters), and the server stays on
127.0.0.1. No rclpy here: the node hands in how to publish and how to count subscribers.

The frame helpers speak the service-call messages of the Foxglove WebSocket protocol (client
opcode 0x02, server opcode 0x03: opcode, service id, call id, encoding length, encoding, payload;
little-endian) for clients of our own: the tests and ``benchmarks/bench_estop.py``.
"""

from __future__ import annotations

import json
import struct
from typing import Callable

import foxglove
from foxglove.websocket import MessageSchema, Service, ServiceRequest, ServiceSchema

from hopper_common import topics

SERVICE_NAME = topics.ESTOP_SERVICE
ENCODING = "json"
SERVICE_CALL_REQUEST = 0x02
SERVICE_CALL_RESPONSE = 0x03
_REQUEST_SCHEMA = {"type": "object", "title": "std_srvs/srv/Trigger_Request", "properties": {}}
_RESPONSE_SCHEMA = {"type": "object", "title": "std_srvs/srv/Trigger_Response",
                    "properties": {"success": {"type": "boolean"}, "message": {"type": "string"}}}


def _schema(name: str, schema: dict) -> MessageSchema:
    return MessageSchema(encoding=ENCODING, schema=foxglove.Schema(name=name, encoding="jsonschema",
                                                                   data=json.dumps(schema).encode()))


def estop_service(trigger_estop: Callable[[], tuple[bool, str]]) -> Service:
    """The service; ``trigger_estop()`` puts the e-stop on the graph and returns (confirmed, message).
    Unconfirmed, the call fails with that message, so the operator knows the e-stop may not have
    reached the robot."""

    def handle(request: ServiceRequest) -> bytes:
        confirmed, message = trigger_estop()
        if not confirmed:
            raise RuntimeError(message)
        return json.dumps({"success": True, "message": message}).encode()

    schema = ServiceSchema(name="std_srvs/srv/Trigger", request=_schema("std_srvs/srv/Trigger_Request", _REQUEST_SCHEMA),
                           response=_schema("std_srvs/srv/Trigger_Response", _RESPONSE_SCHEMA))
    return Service(SERVICE_NAME, schema=schema, handler=handle)


def service_call_request(service_id: int, call_id: int, payload: bytes = b"{}") -> bytes:
    """A client's binary service-call request frame."""
    encoding = ENCODING.encode()
    return struct.pack("<BIII", SERVICE_CALL_REQUEST, service_id, call_id, len(encoding)) + encoding + payload


def parse_service_call_response(frame: bytes) -> tuple[int, int, str, bytes]:
    """(service id, call id, encoding, payload) of a server's binary service-call response frame."""
    if len(frame) < 13 or frame[0] != SERVICE_CALL_RESPONSE:
        raise ValueError(f"not a service call response frame (opcode {frame[:1].hex() or 'none'})")
    _, service_id, call_id, length = struct.unpack_from("<BIII", frame)
    return service_id, call_id, frame[13:13 + length].decode(), frame[13 + length:]
