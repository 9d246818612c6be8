"""The listings see the whole graph on a loaded machine: `ros2 node list`, `topic list` and
`service list` against the stack (sim_node, policy_node) with one core kept busy, 10 tries each,
and `topic echo --once` of a published topic without the "not published" warning.

What the whole graph is comes from an observer in this process that watched it for seconds.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from typing import Iterator

import pytest

from hopper_common.testing import Launcher, ros2_run

ROS2 = shutil.which("ros2")
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow,
              pytest.mark.skipif(ROS2 is None, reason="no ros2 on PATH: source scripts/env.sh")]
TRIES = 10
STACK = ("/hopper_sim", "/policy_node")


def stack_env() -> dict[str, str]:
    env = os.environ.copy()
    # Loopback-only on the domain id the test harness claimed for this process (hopper_common.testing).
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT" if env.get("FASTRTPS_DEFAULT_PROFILES_FILE") else "LOCALHOST"
    return env


def whole_graph(env: dict[str, str], quiet_s: float = 3.0, timeout_s: float = 90.0) -> dict[str, set[str]]:
    """Nodes, topics and services once the stack is up and nothing changed for ``quiet_s``."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    import rclpy

    rclpy.init()
    node = rclpy.create_node("graph_observer")
    try:
        graph: dict[str, set[str]] = {}
        changed = deadline = time.monotonic()
        deadline += timeout_s
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            now = {
                "nodes": {f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()},
                "topics": {name for name, _ in node.get_topic_names_and_types()},
                "services": {name for name, _ in node.get_service_names_and_types()},
            }
            now = {kind: {n for n in names if "/_" not in n} for kind, names in now.items()}  # hidden: CLI's own
            if now != graph:
                graph, changed = now, time.monotonic()
            elif set(STACK) <= graph["nodes"] and "/hopper/arm" in graph["services"] and time.monotonic() - changed > quiet_s:
                return graph
        raise AssertionError(f"the stack's graph did not settle: {graph}")
    finally:
        node.destroy_node()
        rclpy.shutdown()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@pytest.fixture(scope="module")
def stack(tmp_path_factory) -> Iterator[tuple[dict[str, str], dict[str, set[str]]]]:
    env = stack_env()
    processes = Launcher(tmp_path_factory.mktemp("graph"), env)  # the harness's, for the module's tests
    for pkg, exe in (("hopper_sim", "sim_node"), ("hopper_controller", "policy_node")):
        processes(ros2_run(pkg, exe), exe)
    busy = processes([sys.executable, "-c", "while True: pass"], "busy")  # one core kept busy
    try:
        graph = whole_graph(env)
        graph["nodes"].discard("/graph_observer")  # gone now
        graph["services"] = {s for s in graph["services"] if not s.startswith("/graph_observer/")}
        yield env, graph
    finally:
        busy.stop(signal.SIGKILL)
        processes.stop_all()


def ros2(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([ROS2, *args], env=env, capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(("verb", "kind"), [
    ("node", "nodes"), ("topic", "topics"), ("service", "services"),
])
def test_a_listing_is_complete_in_every_try_with_a_busy_core(stack, verb, kind):
    env, graph = stack
    assert graph[kind], graph
    missing = []
    for _ in range(TRIES):
        result = ros2(env, verb, "list")
        assert result.returncode == 0, result.stderr
        missing.append(sorted(graph[kind] - set(result.stdout.split())))
    assert missing == [[]] * TRIES, f"{verb} list missed {missing}"


def test_echo_once_of_a_published_topic_does_not_warn(stack):
    env, _ = stack
    for _ in range(3):
        result = ros2(env, "topic", "echo", "/robot_description", "--once")  # latched: a message at once
        assert result.returncode == 0 and "<robot" in result.stdout, result.stderr
        assert "WARNING" not in result.stderr, result.stderr
