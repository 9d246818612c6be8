"""policy_node: compute per step, state -> command latency between processes, 1 kHz, CPU use.

  * compute: PolicyController.step (safety checks + feedback network in numpy + noise + clamp) and
    the whole state callback of PolicyNode (message in, command and policy output out), in this
    process, p50/p99 over --steps states of a hop (target p99 <= 100 us); beside it a machine
    reference, numpy calls as long as the step's p50 timed the same way, whose tail is the machine's.
  * latency: policy_node in another process, this process publishes /hopper/state at 100 Hz for
    --duration seconds and times each /hopper/command back (stamp lookup); p50/p99 (target p99
    <= 2 ms on an idle machine) and the CPU use of policy_node meanwhile (% of one core).
  * 1 kHz: states every 1 ms for --fast-duration seconds; share answered before the next state is
    published (target >= 99.9 %).
  * viewer cost: the 100 Hz latency (states and joint states published) with and without
    hopper_viz's foxglove_view running with a Foxglove WebSocket client subscribed to every channel
    (a process of its own, as the app would be), --viewer-duration seconds each, in alternating
    halves so that load changes on the shared machine hit both alike; p50/p99 of both and their ratio.

The policy is the bundled feedback policy when it is installed, else a feedback network of the
paper's architecture (7-10-10-10-23, ELU) with random weights: the same arithmetic. The load
average is printed with each figure: the machine is shared, numbers taken under load say so.

    source scripts/env.sh && python benchmarks/bench_controller.py [--duration 60] [--fast-duration 10] [--viewer-duration 60]
"""

from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("hopper_common", "hopper_controller", "hopper_sim", "hopper_viz"):
    sys.path.insert(0, str(ROOT / "ros2_ws" / "src" / pkg))
from hopper_common.testing.domains import claim_domain_id, isolate  # noqa: E402

_DOMAIN = claim_domain_id()  # a ROS domain id of the tests' range, held for this process's life
isolate(os.environ, _DOMAIN)  # DDS on 127.0.0.1 only (the profile scripts/env.sh sets)

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from hopper_common import topics  # noqa: E402
from hopper_common.policies import FeedbackNetPolicy, PdHopPolicy  # noqa: E402
from hopper_common.policy_file import load_policy, save_policy  # noqa: E402
from hopper_common.robot import SIM  # noqa: E402
from hopper_common.state import X0_1, X0_2  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def load() -> str:
    return f"load avg {os.getloadavg()[0]:.2f}"


def pct(values, q) -> float:
    return float(np.percentile(np.asarray(values), q))


def spread(values, unit: str, scale: float = 1.0) -> str:
    """p50 / p90 / p99 / max of ``values`` (times ``scale``) with their unit."""
    v = np.asarray(values, dtype=float) * scale
    return f"p50 {pct(v, 50):.3f}  p90 {pct(v, 90):.3f}  p99 {pct(v, 99):.3f}  max {v.max():.3f} {unit}"


class BusyLoops:
    """``count`` processes spinning in a Python loop ("busy loops"): a stated background load."""

    def __init__(self, count: int) -> None:
        self.count = count
        self.procs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]

    def __str__(self) -> str:
        return f"{self.count} busy loop(s)" if self.count else "no busy loops"

    def stop(self) -> None:
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            p.wait(10)


def policy_file(tmp: Path) -> tuple[Path, str]:
    try:
        from hopper_controller.policy_source import default_policy_path

        bundled = default_policy_path()
        if bundled.is_file():
            return bundled, "bundled feedback policy"
    except Exception:
        pass
    rng = np.random.default_rng(0)
    sizes = [7, 10, 10, 10, 23]
    net = FeedbackNetPolicy([rng.normal(scale=0.3, size=(sizes[i + 1], sizes[i])) for i in range(4)],
                            [rng.normal(scale=0.1, size=sizes[i + 1]) for i in range(4)],
                            X0_1, np.ones(7))
    return save_policy(tmp / "random_feedback.policy.safetensors", net), "random 7-10-10-10-23 ELU feedback net"


def hop_states(n: int) -> np.ndarray:
    """Realistic inputs: a pd_hop closed loop in the simulator (flight and stance)."""
    from hopper_sim.simulator import HopperSimulator, SimConfig

    sim = HopperSimulator(SimConfig())
    policy = PdHopPolicy.for_robot(SIM)
    states = [sim.reset(X0_2[:6])]
    for _ in range(min(n, 500) - 1):
        states.append(sim.step(policy.output(states[-1]).u))
    sim.close()
    x = np.array(states)
    return np.resize(x, (n, 7)) if n > len(x) else x


def pause(i: int) -> None:
    """A rest every 1000 steps (~50 ms of work): under SCHED_FIFO a loop that never sleeps is
    throttled by the kernel for 50 ms each second (sched_rt_runtime_us), which is not the node's cost."""
    if i % 1000 == 999:
        time.sleep(0.06)


def bench_compute(path: Path, steps: int) -> None:
    import rclpy

    from hopper_controller.controller import PolicyController
    from hopper_controller.policy_node import PolicyNode, settle_garbage_collector
    from hopper_controller.safety import SafetyConfig, SafetySupervisor
    from hopper_msgs.msg import HopperState

    states = hop_states(steps)
    controller = PolicyController(load_policy(path), SafetySupervisor(SafetyConfig(SIM.max_torque)), beta=0.01,
                                  rng=np.random.default_rng(0))
    times = np.empty(steps)
    gc.collect()
    gc.freeze()  # as policy_node's main does before it spins
    for i, x in enumerate(states):
        pause(i)
        t0 = time.perf_counter_ns()
        controller.step(x, 1_000_000_000 + i * 10_000_000, i * 0.01)
        times[i] = time.perf_counter_ns() - t0
    core = times[100:] / 1e3  # after warm-up
    print(f"compute  PolicyController.step: {spread(core, 'us')}  "
          f"target ratio p99/100us {pct(core, 99) / 100:.2f}  ({len(core)} steps, {load()})")
    reference = machine_reference(steps, pct(core, 50))
    print(f"compute  machine reference    : {spread(reference, 'us')}  (numpy calls as long as the step's p50, "
          f"timed the same way; p99 - p50: reference {pct(reference, 99) - pct(reference, 50):.1f} us, "
          f"step {pct(core, 99) - pct(core, 50):.1f} us)")

    rclpy.init(args=["bench", "--ros-args", "-p", f"policy_file:={path}", "--log-level", "warn"])
    node = PolicyNode()
    settle_garbage_collector()  # as policy_node's main does before it spins
    msgs = []
    for i, x in enumerate(states):
        m = HopperState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(1_000_000_000 + i * 10_000_000, 1_000_000_000)
        m.h, m.h_dot, m.phi_h, m.phi_h_dot, m.phi_k, m.phi_k_dot = (float(v) for v in x[:6])
        m.contact = bool(x[6] > 0.5)
        msgs.append(m)
    for i, m in enumerate(msgs):
        pause(i)
        t0 = time.perf_counter_ns()
        node._on_state(m)  # the subscription callback: convert, step, build and publish both messages
        times[i] = time.perf_counter_ns() - t0
    callback = times[100:] / 1e3
    print(f"compute  whole state callback : {spread(callback, 'us')}  "
          f"(incl. publishing, no subscriber; {load()})")
    node.destroy_node()
    rclpy.shutdown()


def machine_reference(steps: int, target_us: float) -> np.ndarray:
    """Times [us] of a workload with no data, branches or allocation, ``target_us`` long: numpy
    ufunc calls on 10-vectors, timed like the step (same pauses), so its spread is the machine's."""
    a, b = np.ones(10), np.ones(10)

    def work(calls: int) -> None:
        for _ in range(calls):
            np.add(a, b, a)

    t0 = time.perf_counter_ns()
    work(1000)
    calls = max(1, round(target_us / ((time.perf_counter_ns() - t0) / 1e3 / 1000)))
    times = np.empty(steps)
    for i in range(steps):
        pause(i)
        t0 = time.perf_counter_ns()
        work(calls)
        times[i] = time.perf_counter_ns() - t0
    return times[100:] / 1e3


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


class Driver:
    """Publishes states on a fixed period and notes when each command comes back."""

    def __init__(self, joint_states: bool = False) -> None:
        import rclpy
        from rclpy.node import Node
        from sensor_msgs.msg import JointState

        from hopper_msgs.msg import HopperState, TorqueCommand

        self.rclpy = rclpy
        self.node = Node("controller_bench_driver")
        self.pub = self.node.create_publisher(HopperState, topics.STATE, 10)
        # As sim_node and driver_node do: what a viewer poses the leg from.
        self.joint_pub = self.node.create_publisher(JointState, topics.JOINT_STATES, 10) if joint_states else None
        self.joint_msg = JointState(name=["rail", "hip", "knee"])
        self.received: dict[int, int] = {}
        self.node.create_subscription(TorqueCommand, topics.COMMAND, self._on_command, 100)
        # The C++ EventsExecutor keeps this driver's own overhead per command small at 1 kHz.
        from rclpy.experimental import EventsExecutor

        self.executor = EventsExecutor()
        self.executor.add_node(self.node)
        self.msg = HopperState()
        self.rng = np.random.default_rng(1)
        self.states = hop_states(500)

    def _on_command(self, m) -> None:
        self.received[m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec] = time.perf_counter_ns()

    def wait_for_controller(self, process: subprocess.Popen, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while self.pub.get_subscription_count() < 1 or self.node.count_publishers(topics.COMMAND) < 1:
            if process.poll() is not None:  # it refused its parameters, say why
                raise RuntimeError(f"policy_node exited with {process.returncode}: {process.stderr.read().strip()}")
            if time.monotonic() > deadline:
                raise RuntimeError("policy_node did not appear")
            self.executor.spin_once(timeout_sec=0.05)
        # Both directions matched: a first answered state.
        self.run(0.01, 50, progress=False)

    def run(self, period_s: float, count: int, progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Publish ``count`` states; returns send times and (answer time - send time) per state (NaN: none)."""
        period_ns = int(period_s * 1e9)
        # The driver's own garbage collections (this process holds the simulator and rclpy: a full
        # one takes ~20 ms) would show up as late answers of policy_node: none while timing.
        gc.collect()
        gc.disable()
        try:
            return self._run(period_ns, count, progress)
        finally:
            gc.enable()

    def _run(self, period_ns: int, count: int, progress: bool) -> tuple[np.ndarray, np.ndarray]:
        sent = np.empty(count, dtype=np.int64)
        base_stamp = 10_000_000_000 + max(self.received, default=0)
        start = time.perf_counter_ns() + 10_000_000
        on_time = np.zeros(count, dtype=bool)
        for k in tqdm(range(count), disable=not progress, mininterval=1.0, leave=False):
            deadline = start + k * period_ns
            while True:  # spin (take commands) until this state's send time
                now = time.perf_counter_ns()
                if now >= deadline:
                    break
                self.executor.spin_once(timeout_sec=min((deadline - now) / 1e9, 0.01))
            if k > 0:
                on_time[k - 1] = base_stamp + (k - 1) * period_ns in self.received
            x = self.states[k % len(self.states)]
            m = self.msg
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(base_stamp + k * period_ns, 1_000_000_000)
            m.h, m.h_dot, m.phi_h, m.phi_h_dot, m.phi_k, m.phi_k_dot = (float(v) for v in x[:6])
            m.contact = bool(x[6] > 0.5)
            sent[k] = time.perf_counter_ns()
            self.pub.publish(m)
            if self.joint_pub is not None:
                self.joint_msg.header = m.header
                self.joint_msg.position = [m.h, m.phi_h, m.phi_k]
                self.joint_msg.velocity = [m.h_dot, m.phi_h_dot, m.phi_k_dot]
                self.joint_pub.publish(self.joint_msg)
        end = time.perf_counter_ns() + 200_000_000
        while time.perf_counter_ns() < end:
            self.executor.spin_once(timeout_sec=0.01)
        on_time[-1] = base_stamp + (count - 1) * period_ns in self.received
        latency = np.array([self.received.get(base_stamp + k * period_ns, -1) for k in range(count)], dtype=float)
        latency = np.where(latency < 0, np.nan, (latency - sent) / 1e6)
        self.on_time = on_time
        return sent, latency


def bench_over_dds(path: Path, duration: float, fast_duration: float, executor: str, priority: int) -> None:
    import rclpy

    rclpy.init()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    # The generous watchdog only keeps the start-up quiet; it never fires while states flow.
    node = subprocess.Popen([sys.executable, "-m", "hopper_controller.policy_node", "--ros-args",
                             "-p", f"policy_file:={path}", "-p", "watchdog_periods:=200.0", "-p", f"executor:={executor}",
                             "-p", f"realtime_priority:={priority}", "--log-level", "error"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    driver = Driver()
    try:
        driver.wait_for_controller(node)
        time.sleep(1.0)  # let start-up work (imports, discovery) finish before counting CPU
        idle_cpu0, idle_t0 = cpu_seconds(node.pid), time.monotonic()
        time.sleep(2.0)
        idle_cpu = (cpu_seconds(node.pid) - idle_cpu0) / (time.monotonic() - idle_t0)

        count = int(round(duration * 100))
        cpu0, t0 = cpu_seconds(node.pid), time.monotonic()
        _, latency = driver.run(0.01, count)
        cpu = (cpu_seconds(node.pid) - cpu0) / (time.monotonic() - t0)
        answered = np.isfinite(latency)
        lat = latency[answered]
        print(f"latency  100 Hz, {duration:.0f} s: {spread(lat, 'ms')}  answered {answered.mean() * 100:.2f} %, "
              f"before the next state {driver.on_time.mean() * 100:.2f} %  target ratio p99/2ms "
              f"{pct(lat, 99) / 2.0:.2f}  ({load()})")
        print(f"cpu      policy_node at 100 Hz: {cpu * 100:.1f} % of one core (idle, no states: {idle_cpu * 100:.1f} %)")

        count = int(round(fast_duration * 1000))
        # No progress bar here: its writes made this driver late for its own next state.
        sent, latency = driver.run(0.001, count, progress=False)
        share = driver.on_time.mean()
        lat = latency[np.isfinite(latency)]
        # The driver itself is sometimes late to publish (its own process, ~every 100 ms): then the
        # next state follows sooner. "Within a period" counts answers that took < 1 ms from their state.
        behind = (sent - sent[0]) / 1e6 - np.arange(count)
        print(f"1 kHz    {fast_duration:.0f} s: answered before the next state {share * 100:.3f} %  "
              f"(target >= 99.9 %, ratio {share / 0.999:.4f}), within a period of its state "
              f"{np.mean(np.nan_to_num(latency, nan=np.inf) < 1.0) * 100:.3f} %, at all {np.isfinite(latency).mean() * 100:.2f} %; "
              f"latency {spread(lat, 'ms')}; driver > 0.3 ms late to publish {np.sum(behind > 0.3)} times  ({load()})")
    finally:
        node.terminate()
        node.wait(10)
        driver.node.destroy_node()
        rclpy.shutdown()


def foxglove_client(port: int, seconds: float) -> int:
    """A Foxglove app stand-in: subscribe to every advertised channel and take all messages."""
    import json
    import signal

    from websockets.sync.client import connect

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))  # stopped: still say what arrived
    channels: dict[int, str] = {}
    received = 0
    try:
        with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"]) as ws:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                try:
                    message = ws.recv(timeout=max(0.01, end - time.monotonic()))
                except TimeoutError:
                    break
                if isinstance(message, bytes):
                    received += 1
                elif json.loads(message)["op"] == "advertise":
                    new = [c for c in json.loads(message)["channels"] if c["id"] not in channels]
                    channels.update({c["id"]: c["topic"] for c in new})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": c["id"], "channelId": c["id"]} for c in new]}))
    finally:
        print(f"{received} messages on {len(channels)} channels", flush=True)
    return 0


class Viewer:
    """foxglove_view and a subscribed WebSocket client, each in a process of its own."""

    def __init__(self, env: dict[str, str], seconds: float) -> None:
        import re

        self.view = subprocess.Popen([sys.executable, "-m", "hopper_viz.foxglove_view", "--ros-args", "-p", "port:=0"],
                                     env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        port = None
        for line in self.view.stdout:  # the node logs where it serves
            found = re.search(r"ws://127\.0\.0\.1:(\d+)", line)
            if found:
                port = int(found.group(1))
                break
        if port is None:
            raise RuntimeError(f"foxglove_view did not start (exit {self.view.wait()})")
        self.client = subprocess.Popen([sys.executable, __file__, "--foxglove-client", str(port), str(seconds + 5.0)],
                                       env=env, stdout=subprocess.PIPE, text=True)

    def stop(self) -> str:
        self.client.terminate()
        received = self.client.communicate(timeout=10)[0].strip()
        self.view.send_signal(2)
        self.view.wait(10)
        return received


def bench_viewer_cost(path: Path, duration: float, rounds: int = 2) -> None:
    import rclpy

    rclpy.init()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    node = subprocess.Popen([sys.executable, "-m", "hopper_controller.policy_node", "--ros-args",
                             "-p", f"policy_file:={path}", "-p", "watchdog_periods:=200.0", "--log-level", "error"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    driver = Driver(joint_states=True)
    latencies: dict[bool, list[np.ndarray]] = {False: [], True: []}
    viewer_cpu, received = [], []
    try:
        driver.wait_for_controller(node)
        time.sleep(1.0)
        half = int(round(duration * 100 / rounds))
        for _ in range(rounds):
            latencies[False].append(driver.run(0.01, half)[1])
            viewer = Viewer(env, duration / rounds + 10.0)
            try:
                time.sleep(3.0)  # discovery and the client's subscription settle before timing
                cpu0, t0 = cpu_seconds(viewer.view.pid), time.monotonic()
                latencies[True].append(driver.run(0.01, half)[1])
                viewer_cpu.append((cpu_seconds(viewer.view.pid) - cpu0) / (time.monotonic() - t0))
            finally:
                received.append(viewer.stop())
        figures = {}
        for with_viewer, parts in latencies.items():
            latency = np.concatenate(parts)
            lat = latency[np.isfinite(latency)]
            figures[with_viewer] = (pct(lat, 50), pct(lat, 99), np.isfinite(latency).mean() * 100)
        (p50a, p99a, ansa), (p50b, p99b, ansb) = figures[False], figures[True]
        print(f"viewer   100 Hz latency without / with foxglove_view + a subscribed client, {duration:.0f} s each: "
              f"p50 {p50a:.3f} / {p50b:.3f} ms  p99 {p99a:.3f} / {p99b:.3f} ms (ratio {p99b / p99a:.2f})  "
              f"answered {ansa:.2f} / {ansb:.2f} %  viewer CPU {np.mean(viewer_cpu) * 100:.1f} % of one core  "
              f"client got {'; '.join(received)}  ({load()})")
    finally:
        node.terminate()
        node.wait(10)
        driver.node.destroy_node()
        rclpy.shutdown()


def main() -> int:
    if sys.argv[1:2] == ["--foxglove-client"]:
        return foxglove_client(int(sys.argv[2]), float(sys.argv[3]))
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of the 100 Hz latency run")
    parser.add_argument("--fast-duration", type=float, default=10.0, help="seconds of the 1 kHz run")
    parser.add_argument("--steps", type=int, default=20000, help="states of the compute benchmark")
    parser.add_argument("--executor", default="events", choices=["events", "single_threaded"],
                        help="policy_node's executor parameter")
    parser.add_argument("--viewer-duration", type=float, default=60.0,
                        help="seconds of the 100 Hz run with and (as many) without the viewer; 0 skips it")
    parser.add_argument("--only-viewer", action="store_true", help="run only the viewer-cost comparison")
    parser.add_argument("--skip-compute", action="store_true")
    parser.add_argument("--busy", type=int, default=0,
                        help="background load: this many busy-loop processes run during the measurements")
    parser.add_argument("--realtime-priority", type=int, default=0,
                        help="SCHED_FIFO priority for policy_node and the driver (0: normal scheduling)")
    args = parser.parse_args()
    busy = BusyLoops(args.busy)
    try:
        return run(args, busy)
    finally:
        busy.stop()


def run(args: argparse.Namespace, busy: BusyLoops) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        path, what = policy_file(Path(tmp))
        print(f"policy: {what} ({path.name}); policy_node executor: {args.executor}; background: {busy}, "
              f"{'SCHED_FIFO ' + str(args.realtime_priority) if args.realtime_priority else 'normal scheduling'}; "
              f"{os.uname().nodename}, {load()}")
        if args.realtime_priority > 0:  # before any thread exists: DDS threads inherit it
            from hopper_controller.policy_node import raise_priority

            problem = raise_priority(args.realtime_priority)
            print(problem or f"SCHED_FIFO priority {args.realtime_priority} for this process and policy_node")
        if not (args.skip_compute or args.only_viewer):
            bench_compute(path, args.steps)
        if not args.only_viewer:
            bench_over_dds(path, args.duration, args.fast_duration, args.executor, args.realtime_priority)
        if args.viewer_duration > 0:
            bench_viewer_cost(path, args.viewer_duration)
    return 0


if __name__ == "__main__":
    sys.exit(main())
