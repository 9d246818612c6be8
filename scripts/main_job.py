#!/usr/bin/env python3
"""The main job: the simulated hopper runs the learned policy over ROS, and the results are kept.

Starts the bag recorder, ``policy_node`` and ``sim_node`` as separate processes (as a user would with
``ros2 run``), lets the hopper run for ``--duration`` seconds of robot time from x0^1, stops them with
SIGINT, then reads the recorded bag back and writes into one output folder: ``summary.json`` and
``summary.md`` (PHVS, hops), ``hop.gif``, ``nominal_traj.png`` (the paper's fig:result_nominal_traj:
desired vs actual joint trajectories from x_hat and the gain-matrix diagonal), the bag itself and
``view.mcap`` (the bag as the Foxglove viewer serves it). It prints how to watch the run live in the
Foxglove app (``--view`` starts the viewer with the stack).
Orchestration only: every piece of logic lives in the packages it calls.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from hopper_common import topics
from hopper_common.graph_processes import ROS2_RUN, GraphProcesses
from hopper_common.run_health import summarize
from hopper_msgs.msg import HopperState

ROOT = Path(__file__).resolve().parent.parent
# Who listens to /hopper/state: sim_node holds t = 0 until all of them are matched.
SUBSCRIBERS = ("recorder", "policy_node", "main_job_monitor")
RECORDED_TOPICS = [topics.STATE, topics.COMMAND, topics.POLICY_OUTPUT, topics.JOINT_STATES, topics.TERRAIN,
                   topics.DIAGNOSTICS, topics.ROBOT_DESCRIPTION]
LAYOUT = ROOT / "ros2_ws/src/hopper_viz/layouts/hopper.json"
# The nodes whose /diagnostics counters the summary reports (status names); each must report once
# more after the run's end, so that the totals cover the whole run.
REPORTING = ("hopper_controller: policy_node", "hopper_sim: hopper_sim")


def log(message: str) -> None:
    print(f"[main job] {message}", flush=True)


class Reports:
    """The latest /diagnostics values of every node, and when each arrived (monotonic)."""

    def __init__(self) -> None:
        self.values: dict[str, dict[str, str]] = {}
        self.received: dict[str, float] = {}

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            self.values[status.name] = {kv.key: kv.value for kv in status.values}
            self.received[status.name] = time.monotonic()

    def reported_since(self, since: float) -> bool:
        return all(self.received.get(name, -1.0) >= since for name in REPORTING)


def run_stack(args: argparse.Namespace, out: Path, policy_file: str, reports: Reports) -> Path:
    bag = out / "bag"
    ros2 = list(ROS2_RUN)
    graph = GraphProcesses(out, log)
    rclpy.init()
    node = rclpy.create_node("main_job_monitor")
    last_stamp = [0.0]

    def on_state(msg: HopperState) -> None:
        last_stamp[0] = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec

    node.create_subscription(HopperState, topics.STATE, on_state, qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, reports.on_diagnostics,
                             QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    try:
        graph.start("recorder", ros2 + [
            "hopper_controller", "recorder_node", "--ros-args", "-p", f"output:={bag}",
            "-p", f"topics:=[{','.join(RECORDED_TOPICS)}]"])
        policy_args = ["hopper_controller", "policy_node", "--ros-args", "-p", f"robot:={args.robot}",
                       "-p", f"policy_kind:={args.policy_kind}"]
        if policy_file:
            policy_args += ["-p", f"policy_file:={policy_file}"]
        graph.start("policy_node", ros2 + policy_args)
        if args.view:  # its own process: the control loop never waits for the viewer
            graph.start("foxglove_view", ros2 + [
                "hopper_viz", "foxglove_view", "--ros-args", "-p", f"port:={args.view_port}", "-p", f"robot:={args.robot}"])
        if args.view:
            graph.wait_for(lambda: port_accepts(args.view_port), f"the viewer to accept on port {args.view_port}", 60.0, node)
        watch_live_hint(args)
        # Both must listen before the first state exists, or the bag misses the start of the hop.
        # The viewer listens too: counting it keeps the wait from ending before the recorder subscribed.
        listeners = len(SUBSCRIBERS) + int(args.view)
        graph.wait_for(lambda: node.count_subscribers(topics.STATE) >= listeners, "recorder and policy_node to subscribe",
                       60.0, node)
        graph.start("sim_node", ros2 + [
            "hopper_sim", "sim_node", "--ros-args", "-p", f"robot:={args.robot}",
            "-p", f"clock_mode:={args.clock}", "-p", f"wait_for_subscribers:={listeners}"])
        log(f"running {args.duration:.1f} s of robot time ({args.clock} clock) from x0^1")
        graph.wait_for(lambda: last_stamp[0] >= args.duration + 0.05, f"{args.duration} s of simulated time",
                       args.duration * 4 + 60.0, node)
        ended = time.monotonic()
        try:
            graph.wait_for(lambda: reports.reported_since(ended), "the nodes' final diagnostics", 10.0, node)
        except RuntimeError as error:  # the summary then says which totals are older
            log(f"{error}; the summary counts their last report")
    finally:
        graph.stop_all(("sim_node", "policy_node", "foxglove_view", "recorder"))  # the recorder last: it keeps the tail
        node.destroy_node()
        rclpy.shutdown()
    return bag


def port_accepts(port: int) -> bool:
    """A TCP connection to 127.0.0.1:``port`` is accepted (the viewer's server is up)."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def watch_live_hint(args: argparse.Namespace) -> None:
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    if args.view:
        log(f"watch it live: Foxglove app -> Open connection -> Foxglove WebSocket -> ws://127.0.0.1:{args.view_port}, "
            f"then Layouts -> Import from file -> {LAYOUT}")
    else:
        log(f"watch it live: in another terminal `source scripts/env.sh && ROS_DOMAIN_ID={domain} ros2 run hopper_viz "
            f"foxglove_view`, then Foxglove -> Open connection -> ws://127.0.0.1:8765 with the layout {LAYOUT} "
            f"(or rerun with ARGS=--view); ros2 commands need ROS_DOMAIN_ID={domain} too")


def write_view(out: Path, bag: Path, robot: str) -> None:
    """The Foxglove file of the run (3D leg, floor, x̂ leg, plots): the viewer's channels from the bag."""
    result = subprocess.run(["ros2", "run", "hopper_viz", "bag_view", str(bag), "-o", str(out / "view.mcap"),
                             "--robot", robot], capture_output=True, text=True)
    log(result.stdout.strip() if result.returncode == 0 else f"bag_view failed: {result.stderr.strip()}")


def analyze(args: argparse.Namespace, out: Path, bag: Path, reports: Reports) -> dict:
    from hopper_learning.experiments.nominal_traj_plot import analyze_bag

    summary = analyze_bag(bag, out, robot=args.robot, from_initial_state=1, duration_s=args.duration)
    summary["clock"] = args.clock
    health = summarize(reports.values)
    missing = [name for name in REPORTING if name not in reports.values]
    summary["node_warnings"] = health.warnings + [f"{name}: no /diagnostics report received" for name in missing]
    summary["node_counts"] = health.counts
    summary["nodes_reporting"] = health.nodes
    summary["real_time_factor"] = health.real_time_factor
    summary["slower_than_real_time"] = health.slower_than_real_time
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    warnings = summary["warnings"] + summary["node_warnings"]
    pace = ("n/a (lockstep clock)" if health.real_time_factor is None
            else f"{health.real_time_factor:.3f} x real time" + (" (SLOWER than real time)" if health.slower_than_real_time else ""))
    (out / "summary.md").write_text(
        "# Main job\n\n"
        f"- policy: `{summary['policy']}` on the `{args.robot}` robot, {args.clock} clock, from x0^1\n"
        f"- robot time: {summary['duration_s']:.2f} s ({summary['steps']} control steps)\n"
        f"- PHVS (eq:policy_perf_metric): {summary['phvs']:.4f} m^2/s^2\n"
        f"- hops (foot left the ground): {summary['hops']}; apexes: {summary['apex_count']}, "
        f"highest apex clearance {summary['apex_clearance_max_m']} m\n"
        f"- simulated time kept up with the wall clock: {pace}\n"
        f"- warnings and faults the nodes reported ({', '.join(health.nodes) or 'no node reported'}):"
        f"{' none' if not warnings else ''}\n" + "".join(f"  - {w}\n" for w in warnings) + "\n"
        "![hop](hop.gif)\n\n![nominal trajectory, first second](nominal_traj.png)\n\n"
        "![nominal trajectory, whole run](nominal_traj_full.png)\n"
    )
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=10.0, help="robot time to run [s]")
    parser.add_argument("--policy", default="", help="policy file (default: the bundled feedback policy)")
    parser.add_argument("--policy-kind", default="feedback_net", choices=["feedback_net", "torque_net", "tvlg", "pd_hop"])
    parser.add_argument("--train", action="store_true", help="learn the policy from nothing first (pipeline)")
    parser.add_argument("--robot", default="sim", choices=["sim", "real"])
    parser.add_argument("--clock", default="realtime", choices=["realtime", "lockstep"])
    parser.add_argument("--out", type=Path, default=None, help="output folder (default out/run-<time>)")
    parser.add_argument("--view", action="store_true", help="serve the run to the Foxglove app while it runs")
    parser.add_argument("--view-port", type=int, default=8765, help="the viewer's WebSocket port with --view")
    args = parser.parse_args()

    out = args.out or ROOT / "out" / dt.datetime.now().strftime("run-%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    latest = ROOT / "out" / "latest"
    if args.out is None:
        latest.unlink(missing_ok=True)
        latest.symlink_to(out.name)
    policy_file = args.policy
    started = time.monotonic()
    if args.train:
        training = out / "training"
        log(f"training the policy from nothing into {training}")
        subprocess.run(["ros2", "run", "hopper_learning", "pipeline", "--out", str(training)], check=True)
        policy_file = str(training / "feedback.policy.safetensors")
    reports = Reports()
    bag = run_stack(args, out, policy_file, reports)
    summary = analyze(args, out, bag, reports)
    write_view(out, bag, args.robot)
    log(f"PHVS {summary['phvs']:.4f}, {summary['hops']} hops in {summary['duration_s']:.2f} s "
        f"(wall time {time.monotonic() - started:.0f} s)")
    for name in ("summary.md", "summary.json", "hop.gif", "nominal_traj.png", "nominal_traj_full.png", "bag", "view.mcap"):
        log(f"wrote {out / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
