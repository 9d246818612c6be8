"""policy_node as a process over DDS: it answers states, refuses bad input and bad files, obeys the
operator. A peer node in this process plays the robot (states in, commands out)."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import node_command

from hopper_common import topics
from hopper_common.policies import FeedbackNetPolicy, PdHopPolicy, TorqueNetPolicy
from hopper_common.policy_file import load_policy, save_policy
from hopper_common.robot import REAL, SIM
from hopper_common.state import X0_1, X0_2
from hopper_common.testing import wait_until

pytestmark = [pytest.mark.ros, pytest.mark.multiprocess]

PERIOD_NS = 10_000_000
SIM_YAML = Path(__file__).resolve().parents[1] / "config" / "policy_node.yaml"
DEFAULT_REAL = Path(__file__).resolve().parents[1] / "policies" / "default_feedback_real.policy.safetensors"


class RobotPeer:
    """Publishes HopperState, collects TorqueCommand / PolicyOutput / diagnostics, calls services."""

    def __init__(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from std_msgs.msg import Bool
        from std_srvs.srv import Trigger

        from hopper_msgs.msg import HopperState, PolicyOutput, TorqueCommand

        self.rclpy = rclpy
        self.HopperState = HopperState
        self.node = Node(f"robot_peer_{time.monotonic_ns()}")
        self.state_pub = self.node.create_publisher(HopperState, topics.STATE, 10)
        self.estop_pub = self.node.create_publisher(Bool, topics.ESTOP, 10)
        self.commands: dict[int, TorqueCommand] = {}
        self.outputs: dict[int, PolicyOutput] = {}
        self.diagnostics: list = []
        self.command_sub = self.node.create_subscription(
            TorqueCommand, topics.COMMAND, lambda m: self.commands.__setitem__(self._ns(m), m), 100)
        self.output_sub = self.node.create_subscription(
            PolicyOutput, topics.POLICY_OUTPUT, lambda m: self.outputs.__setitem__(self._ns(m), m), 100)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                      lambda m: self.diagnostics.extend(m.status), 100)
        self.clients = {name: self.node.create_client(Trigger, name) for name in (
            topics.ARM_SERVICE, topics.START_SERVICE, topics.DISARM_SERVICE, topics.ESTOP_SERVICE,
            topics.ESTOP_RESET_SERVICE)}
        self.Trigger = Trigger
        self.Bool = Bool
        self.stamp = 1_000_000_000

    @staticmethod
    def _ns(m) -> int:
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    def spin(self, seconds: float) -> None:
        self.rclpy.spin_once(self.node, timeout_sec=seconds)

    def wait_for_controller(self, timeout: float = 30.0) -> None:
        wait_until(lambda: self.state_pub.get_subscription_count() > 0
                   and self.command_sub.get_publisher_count() > 0 and self.output_sub.get_publisher_count() > 0,
                   timeout, self.spin, "policy_node")
        # DDS matches each end separately: the node's writers may not have matched our readers yet.
        # A round trip proves they have: valid states (new stamps) until one is answered, each well
        # inside every test's watchdog.
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.send(X0_2, timeout=0.2)
                return
            except AssertionError:
                if time.monotonic() > deadline:
                    raise

    def send(self, x, stamp: int | None = None, timeout: float = 5.0):
        """Publish one state and wait for its command and policy output."""
        if stamp is None:
            self.stamp += PERIOD_NS
            stamp = self.stamp
        msg = self.HopperState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot = (float(v) for v in x[:6])
        msg.contact = bool(x[6] > 0.5)
        self.commands.pop(stamp, None)
        self.outputs.pop(stamp, None)
        self.state_pub.publish(msg)
        wait_until(lambda: stamp in self.commands and stamp in self.outputs, timeout, self.spin,
                   f"the answer to the state stamped {stamp}")
        c = self.commands[stamp]
        return np.array([c.hip, c.knee]), self.outputs[stamp]

    def call(self, service: str, timeout: float = 10.0):
        client = self.clients[service]
        wait_until(client.service_is_ready, timeout, self.spin, f"service {service}")
        future = client.call_async(self.Trigger.Request())
        wait_until(future.done, timeout, self.spin, f"the answer of {service}")
        return future.result()

    def last_status(self, predicate=lambda s: True, timeout: float = 5.0):
        found: list = []

        def ready() -> bool:
            found[:] = [s for s in self.diagnostics if "policy_node" in s.name and predicate(s)]
            return bool(found)

        wait_until(ready, timeout, self.spin, "a matching /diagnostics status")
        return found[-1]

    def close(self) -> None:
        self.node.destroy_node()


@pytest.fixture
def peer(rclpy_context):
    p = RobotPeer()
    yield p
    p.close()


def values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def test_answers_every_state_with_the_policy_terms_and_clamped_torque(peer, processes, tmp_path: Path):
    rng = np.random.default_rng(0)
    sizes = [7, 10, 10, 10, 23]
    # Unit-variance weights saturate the real robot's clamp; twice that reached 1e6 N m, which the loader refuses.
    policy = FeedbackNetPolicy([rng.normal(scale=1.0, size=(sizes[i + 1], sizes[i])) for i in range(4)],
                               [rng.normal(size=sizes[i + 1]) for i in range(4)], X0_1, np.ones(7))
    path = save_policy(tmp_path / "fb.policy.safetensors", policy)
    # The simulator's YAML (all defaults written out) must load as it is.
    node = processes(node_command("policy_node", "--params-file", str(SIM_YAML), "-p", f"policy_file:={path}",
                                  "-p", "robot:=real"))
    peer.wait_for_controller()
    saturated = 0
    for i in range(30):
        x = (X0_1 if i % 2 else X0_2) + 0.01 * rng.normal(size=7)
        x[6] = float(i % 3 == 0)
        u, out = peer.send(x)
        ref = policy.output(x)
        np.testing.assert_allclose(out.k, ref.k, atol=1e-12)
        np.testing.assert_allclose(np.asarray(out.gains).reshape(2, 7), ref.K, atol=1e-12)
        np.testing.assert_allclose(out.x_desired, ref.x_desired, atol=1e-12)
        np.testing.assert_allclose(out.u, ref.u, atol=1e-12)
        np.testing.assert_allclose(u, np.clip(ref.u, -REAL.max_torque, REAL.max_torque), atol=1e-12)
        saturated += int(np.any(np.abs(ref.u) > REAL.max_torque))
        assert out.policy == "feedback_net:fb.policy.safetensors"
    assert saturated > 0  # the clamp was exercised
    # The network runs in numpy: no torch library in the control process.
    maps = Path(f"/proc/{node.pid}/maps").read_text()
    assert "libtorch" not in maps and "numpy" in maps
    assert node.stop(signal.SIGINT) == 0, node.output()


def test_invalid_states_get_zero_torque_and_a_named_reason(peer, processes):
    # A generous watchdog: this peer answers slower than 100 Hz.
    processes(node_command("policy_node", "-p", "policy_kind:=pd_hop", "-p", "diagnostics_period_s:=0.2",
                           "-p", "watchdog_periods:=200.0"))
    peer.wait_for_controller()
    u, _ = peer.send(X0_2)
    assert np.any(u != 0.0)  # autostart: running
    nan = X0_2.copy()
    nan[3] = np.nan
    u, out = peer.send(nan)
    assert np.all(u == 0.0) and np.all(np.asarray(out.u) == 0.0)
    status = peer.last_status(lambda s: "phi_h_dot is nan" in s.message)
    assert status.level == b"\x02" and values(status)["mode"] == "fault"
    far = X0_2.copy()
    far[0] = 9.0
    u, _ = peer.send(far)
    assert np.all(u == 0.0)
    peer.last_status(lambda s: "h = 9 outside" in s.message)
    u, _ = peer.send(X0_2, stamp=peer.stamp)  # duplicate stamp
    assert np.all(u == 0.0)
    peer.last_status(lambda s: "duplicate" in s.message)
    peer.diagnostics.clear()
    u, _ = peer.send(X0_2)  # the simulator default: recover on the next valid state
    np.testing.assert_allclose(u, PdHopPolicy.for_robot(SIM).output(X0_2).u)
    status = peer.last_status(lambda s: values(s)["mode"] == "running")
    assert int(values(status)["states_rejected"]) == 3


def test_watchdog_fires_when_the_state_stream_stops(peer, processes):
    # 50 periods (0.5 s): long enough for this peer's service calls under load, short for a test.
    processes(node_command("policy_node", "-p", "policy_kind:=pd_hop", "-p", "auto_recover:=false",
                           "-p", "watchdog_periods:=50.0"))
    peer.wait_for_controller()
    t_sent = time.monotonic()
    u, _ = peer.send(X0_2)
    assert np.any(u != 0.0)
    status = peer.last_status(lambda s: "watchdog" in s.message)
    assert time.monotonic() - t_sent >= 0.5  # not before 50 periods of 10 ms
    assert status.level == b"\x02" and values(status)["mode"] == "fault"
    u, _ = peer.send(X0_2)  # latched: the operator has to re-arm
    assert np.all(u == 0.0)
    assert not peer.call(topics.START_SERVICE).success
    assert peer.call(topics.ARM_SERVICE).success
    peer.send(X0_2)
    assert peer.call(topics.START_SERVICE).success
    u, _ = peer.send(X0_2)
    assert np.any(u != 0.0)


REAL_YAML = Path(__file__).resolve().parents[1] / "config" / "policy_node_real.yaml"


def test_arming_and_estop_latch(peer, processes):
    # The real robot's configuration: no autostart, the measured robot's torque limit.
    node = processes(node_command("policy_node", "--params-file", str(REAL_YAML), "-p", "policy_kind:=pd_hop",
                                  "-p", "watchdog_periods:=200.0"))
    peer.wait_for_controller()
    u, _ = peer.send(X0_2)
    assert np.all(u == 0.0)  # idle until armed and started
    status = peer.last_status()
    assert values(status)["robot"] == "real" and float(values(status)["torque_limit"]) == REAL.max_torque
    refused = peer.call(topics.START_SERVICE)
    assert not refused.success and "arm first" in refused.message
    assert peer.call(topics.ARM_SERVICE).success
    peer.send(X0_2)
    assert peer.call(topics.START_SERVICE).success
    u, _ = peer.send(X0_2)
    assert np.any(u != 0.0)

    peer.estop_pub.publish(peer.Bool(data=True))
    wait_until(lambda: bool(peer.diagnostics) and values(peer.diagnostics[-1])["mode"] == "estop", 5.0, peer.spin,
               "the e-stop")
    for _ in range(3):
        u, _ = peer.send(X0_2)
        assert np.all(u == 0.0)
    peer.estop_pub.publish(peer.Bool(data=False))  # does not release it
    assert not peer.call(topics.DISARM_SERVICE).success
    assert not peer.call(topics.ARM_SERVICE).success
    u, _ = peer.send(X0_2)
    assert np.all(u == 0.0)
    reset = peer.call(topics.ESTOP_RESET_SERVICE)
    assert reset.success and "idle" in reset.message
    u, _ = peer.send(X0_2)
    assert np.all(u == 0.0)  # idle after the reset
    assert peer.call(topics.ESTOP_SERVICE).success  # the service latches too
    assert not peer.call(topics.ARM_SERVICE).success
    assert node.stop(signal.SIGTERM) == 0, node.output()


def _start_and_fail(*ros_args: str) -> str:
    proc = subprocess.run(node_command("policy_node", *ros_args), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    return proc.stderr


def test_bad_policy_files_stop_the_node_with_a_clear_message(tmp_path: Path):
    rng = np.random.default_rng(0)
    torque = TorqueNetPolicy([rng.normal(size=(10, 7)), rng.normal(size=(2, 10))], [np.zeros(10), np.zeros(2)],
                             np.zeros(7), np.ones(7))
    path = save_policy(tmp_path / "tn.policy.safetensors", torque)
    err = _start_and_fail("-p", f"policy_file:={path}")
    assert "cannot start" in err and "holds a torque_net policy, but policy_kind is feedback_net" in err
    broken = tmp_path / "broken.policy.safetensors"
    broken.write_bytes(path.read_bytes()[:200])
    err = _start_and_fail("-p", "policy_kind:=torque_net", "-p", f"policy_file:={broken}")
    assert str(broken) in err and "not a readable safetensors file" in err
    err = _start_and_fail("-p", f"policy_file:={tmp_path / 'missing.policy.safetensors'}")
    assert "missing.policy.safetensors: no such policy file" in err
    feedback = load_policy(DEFAULT_REAL)  # finite weights x 1e100: every output overflows
    absurd = FeedbackNetPolicy([w * 1e100 for w in feedback.weights], feedback.biases, feedback.input_mean,
                               feedback.input_std, activation=feedback.activation, robot="real",
                               torque_limit=feedback.torque_limit)
    path = save_policy(tmp_path / "absurd.policy.safetensors", absurd)
    err = _start_and_fail("-p", f"policy_file:={path}", "-p", "robot:=real")
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and "cannot start" in lines[0] and "refused" in lines[0] and "non-finite" in lines[0], err


def test_misspelt_and_mistyped_parameters_stop_the_node():
    err = _start_and_fail("-p", "policy_kind:=pd_hop", "-p", "auto_start:=false")
    assert "unknown parameter(s) auto_start; policy_node has policy_kind" in err
    err = _start_and_fail("-p", "policy_kind:=pd_hop", "-p", "autostart:=3")
    assert "parameter autostart is 3 (int), expected bool" in err
    err = _start_and_fail("-p", "policy_kind:=pd_hop", "-p", "robot:=real", "-p", "torque_limit:=1.0")
    assert "torque_limit 1.0 must be in (0, 0.675]" in err
