"""DDS stays on the loopback interface: every socket of a running sim_node and of its
peer is bound to 127.0.0.1 or the discovery multicast group (joined on lo), and scripts/env.sh
gives every shell that environment."""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("hopper_msgs")
pytestmark = pytest.mark.ros
import rclpy  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from hopper_common import dds, topics  # noqa: E402
from hopper_common.testing import wait_until  # noqa: E402
from hopper_msgs.msg import HopperState  # noqa: E402

REPO = Path(__file__).resolve().parents[4]
LOOPBACK = "127.0.0.1"
DISCOVERY_MULTICAST = "239.255.0.1"  # Fast DDS's; the profile lets it join on lo only


def socket_inodes(pid: int) -> set[str]:
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:["):-1])
    return inodes


def bound_addresses(pid: int) -> list[tuple[str, str, int]]:
    """(protocol, local address, port) of every IP socket of ``pid``, from /proc/net."""
    inodes = socket_inodes(pid)
    found = []
    for protocol in ("udp", "udp6", "tcp", "tcp6"):
        with open(f"/proc/net/{protocol}", encoding="ascii") as table:
            next(table)
            for line in table:
                fields = line.split()
                if fields[9] not in inodes:
                    continue
                address, port = fields[1].split(":")
                if protocol.endswith("6"):
                    host = socket.inet_ntop(socket.AF_INET6, bytes.fromhex(address))
                else:
                    host = socket.inet_ntoa(struct.pack("<I", int(address, 16)))
                found.append((protocol, host, int(port, 16)))
    return found


def test_env_sh_makes_every_shell_loopback_only():
    shell = subprocess.run(
        ["bash", "-c", f"source {REPO / 'scripts' / 'env.sh'} >/dev/null && env"], capture_output=True, text=True,
        env={k: v for k, v in os.environ.items() if k not in (dds.PROFILE_VARIABLE, dds.DISCOVERY_RANGE_VARIABLE)},
    )
    assert shell.returncode == 0, shell.stderr
    values = dict(line.split("=", 1) for line in shell.stdout.splitlines() if "=" in line)
    assert values[dds.DISCOVERY_RANGE_VARIABLE] == "SYSTEM_DEFAULT"
    # The source tree's copy (env.sh works before a build) of the installed profile.
    assert Path(values[dds.PROFILE_VARIABLE]).read_bytes() == dds.LOOPBACK_PROFILE.read_bytes()


@pytest.mark.multiprocess
def test_every_dds_socket_of_sim_node_and_its_peer_is_on_loopback(processes):
    process = processes([sys.executable, "-m", "hopper_sim.sim_node_entry"], "sim_node")
    rclpy.init()
    node = rclpy.create_node(f"loopback_probe_{os.getpid()}")
    states: list[HopperState] = []
    node.create_subscription(HopperState, topics.STATE, states.append,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    try:
        # discovered and streaming
        wait_until(lambda: len(states) >= 20, 30.0, lambda t: rclpy.spin_once(node, timeout_sec=t),
                   "states from sim_node over the loopback-only transports", alive={"sim_node": process})
        for pid, who in ((process.pid, "sim_node"), (os.getpid(), "the probe")):
            addresses = bound_addresses(pid)
            assert addresses, f"{who} has no DDS sockets"
            outside = [a for a in addresses if a[0] != "udp" or a[1] not in (LOOPBACK, DISCOVERY_MULTICAST)]
            assert not outside, f"{who} has sockets beyond loopback: {outside}"
    finally:
        node.destroy_node()
        rclpy.shutdown()
