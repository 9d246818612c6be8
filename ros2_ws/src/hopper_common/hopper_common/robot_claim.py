"""One robot per graph: the rules of the claims nodes make on a robot (pure Python, no rclpy).

Every policy_node (role ``controller``) and every sim_node or driver_node (role ``robot``) claims
its ``robot_id`` for its role when it starts. At most one live claimant per robot and role may run:
a node that sees an older live claim for its own robot and role refuses to run (one line, exit 2),
whenever it sees it (at start-up or later, when two graphs join). Age is the claim's start time,
ties broken by the claim's uuid, so two claimants always agree on which of them is the newer.

A claim counts only while its node lives: the claims travel as transient-local samples sent by the
claimant's own writer (a dead process sends nothing, so a node killed with SIGKILL does not block
its restart) under automatic liveliness with a short lease (:data:`LEASE_S`).

The robot id also names the robot's services: ``/<robot_id>/arm``, ``/<robot_id>/reset``, ...
(:func:`robot_service`); the default id ``hopper`` gives the stack's usual names.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

DEFAULT_ROBOT_ID = "hopper"
CONTROLLER = "controller"  # policy_node
ROBOT = "robot"  # sim_node, driver_node: what publishes the robot's states and takes its commands
ROLES = (CONTROLLER, ROBOT)
LEASE_S = 1.0  # the claim writer's liveliness lease
# A new claimant listens this long for older claims before it acts on the robot: one lease, and
# about what discovery between two processes on this machine takes. Later claims are still obeyed.
SETTLE_S = 1.0
_NAMESPACE = "/hopper"  # the prefix of topics.*_SERVICE that the robot id replaces

_ROBOT_ID = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


class ClaimRefused(ValueError):
    """This node may not run: an older live claimant holds its robot and role."""


def check_robot_id(robot_id: str) -> str:
    """A robot id is one ROS name token (it names the robot's service namespace)."""
    if not _ROBOT_ID.match(robot_id):
        raise ValueError(f"parameter robot_id {robot_id!r}: must start with a letter and hold only letters, "
                         "digits and '_' (it names the robot's services, /<robot_id>/arm)")
    return robot_id


def robot_service(name: str, robot_id: str) -> str:
    """The service ``name`` (one of ``hopper_common.topics.*_SERVICE``) of robot ``robot_id``."""
    if not name.startswith(_NAMESPACE + "/"):
        raise ValueError(f"{name!r} is not a robot service (expected {_NAMESPACE}/...)")
    return f"/{robot_id}{name[len(_NAMESPACE):]}"


@dataclass(frozen=True)
class Claim:
    """The fields of ``hopper_msgs/RobotClaim``."""

    robot_id: str
    role: str
    node: str
    pid: int
    host: str
    start_ns: int
    uuid: str

    def older_than(self, other: Claim) -> bool:
        return (self.start_ns, self.uuid) < (other.start_ns, other.uuid)

    def describe(self) -> str:
        started = time.strftime("%H:%M:%S", time.gmtime(self.start_ns / 1e9))
        return f"{self.node} (pid {self.pid} on {self.host}, since {started} UTC)"


def refusal(own: Claim, seen: Claim) -> str | None:
    """Why ``own`` must give way to ``seen`` (an older live claim of the same robot and role), or None."""
    if seen.uuid == own.uuid or seen.robot_id != own.robot_id or seen.role != own.role:
        return None
    if not seen.older_than(own):
        return None  # the newer one is ``seen``: it gives way by the same rule
    return (f"robot {own.robot_id!r} already has a live {own.role}: {seen.describe()}; stop it first, "
            f"or give this node another robot_id")
