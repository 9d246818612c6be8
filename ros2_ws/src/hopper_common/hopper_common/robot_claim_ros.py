"""A node's claim to its robot on ``/hopper/claims``: the ROS side of :mod:`hopper_common.robot_claim`.

:class:`RobotClaimGuard` publishes the node's claim and listens to everyone's. :meth:`settle` is
called while the node is built, before it acts on the robot: it spins the node for
:data:`~hopper_common.robot_claim.SETTLE_S` and raises :class:`ClaimRefused` when an older live
claim holds the robot. An older claim that arrives later (two graphs joining) sets
:attr:`refusal`: :meth:`RobotClaimGuard.spin`, the node's spin loop, returns it, and the node says so
(:func:`say_stopping`) and stops with exit status 2.
"""

from __future__ import annotations

import os
import socket
import sys
import time
import uuid
from typing import Any, Sized

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from hopper_msgs.msg import RobotClaim

from . import topics
from .robot_claim import LEASE_S, SETTLE_S, Claim, ClaimRefused, refusal

# Transient local with depth 1: a claimant's writer hands its claim to every reader that appears while
# it lives, and only then (a dead process sends nothing). Automatic liveliness with a short lease: the
# middleware declares a claimant's writer lost within a lease of its process dying.
CLAIM_QOS = QoSProfile(
    depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL, liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=LEASE_S),
)
# The reader keeps every claim that arrives between two spins: with a depth of 1, a node's own claim
# (or a third node's) arriving in the same instant replaced the older claimant's before it was read.
CLAIM_READER_QOS = QoSProfile(
    depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL, liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=LEASE_S),
)


def say_stopping(node_name: str, why: str) -> None:
    """The one line a node prints on stderr as it gives way to an older claimant of its robot."""
    print(f"{node_name}: stopping: {why}", file=sys.stderr, flush=True)


def _claim_of(msg: Any) -> Claim:
    return Claim(msg.robot_id, msg.role, msg.node, int(msg.pid), msg.host, int(msg.start_ns), msg.uuid)


class RobotClaimGuard:
    """Claims ``robot_id`` for ``role`` on behalf of ``node``."""

    def __init__(self, node: Node, robot_id: str, role: str) -> None:
        self._node = node
        self.claim = Claim(robot_id, role, node.get_fully_qualified_name(), os.getpid(), socket.gethostname(),
                           time.time_ns(), uuid.uuid4().hex)
        self.refusal: str | None = None
        self._pub = node.create_publisher(RobotClaim, topics.CLAIMS, CLAIM_QOS)
        node.create_subscription(RobotClaim, topics.CLAIMS, self._on_claim, CLAIM_READER_QOS)
        c = self.claim
        self._pub.publish(RobotClaim(robot_id=c.robot_id, role=c.role, node=c.node, pid=c.pid, host=c.host,
                                     start_ns=c.start_ns, uuid=c.uuid))

    def _on_claim(self, msg: RobotClaim) -> None:
        why = refusal(self.claim, _claim_of(msg))
        if why is not None and self.refusal is None:
            self.refusal = why  # the node says it, in one line, as it stops

    def settle(self, seconds: float = SETTLE_S) -> None:
        """Listen for older claims before acting on the robot (the node is in no executor yet)."""
        deadline = time.monotonic() + seconds
        while self.refusal is None and time.monotonic() < deadline:
            rclpy.spin_once(self._node, timeout_sec=max(0.0, min(0.05, deadline - time.monotonic())))
        if self.refusal is not None:
            raise ClaimRefused(self.refusal)

    def spin(self, executor: Any, stop: Sized = ()) -> str | None:
        """Spin ``executor`` while the claim holds; the refusal when an older claimant of the robot
        appeared (two graphs joined one domain), None when ROS shut down or ``stop`` (the signals a
        node's own handlers recorded) is no longer empty."""
        while not stop and rclpy.ok() and self.refusal is None:
            executor.spin_once(timeout_sec=0.1)
        return self.refusal
