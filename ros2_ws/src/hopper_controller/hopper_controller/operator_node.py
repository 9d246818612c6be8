"""operator: the operator's console, a terminal UI that stays connected to the running stack.

``ros2 run hopper_controller operator`` discovers the graph once, at start, then every key acts at
once (see :mod:`hopper_controller.console` for the keys and the screen). The e-stop key publishes
True on /hopper/estop (policy_node and driver_node latch on it) and policy_node's next
/diagnostics report (sent on every transition) confirms it on screen; the other keys call
policy_node's std_srvs/Trigger services. A one-shot ``ros2 service call`` pays its start-up and
discovery on every call, seconds on a loaded machine; this console pays them once.

The ROS side spins in a thread of its own; curses runs in the main thread.
"""

from __future__ import annotations

import curses
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import rclpy
import rclpy.executors
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from hopper_common import topics
from hopper_common.node_parameters import ParameterError, param
from hopper_common.node_parameters_ros import EXIT_CONFIG_ERROR, declare_node_parameters
from hopper_msgs.msg import HopperState

from .console import ConsoleModel, request_for_key
from .policy_node import raise_priority

NODE_NAME = "hopper_operator"
SERVICES = {
    "reset": topics.ESTOP_RESET_SERVICE, "arm": topics.ARM_SERVICE,
    "start": topics.START_SERVICE, "disarm": topics.DISARM_SERVICE,
}
EXIT_NO_TERMINAL = 2


@dataclass(frozen=True)
class OperatorSettings:
    """The console's parameters (``config/operator.yaml`` writes out these defaults)."""

    realtime_priority: int = param(0, "> 0: SCHED_FIFO priority of the console's threads (needs the right), so that "
                                      "a loaded machine delays the e-stop key less", minimum=0, maximum=99)


class OperatorNode(Node):
    def __init__(self, model: ConsoleModel) -> None:
        super().__init__(NODE_NAME)
        (self.settings,) = declare_node_parameters(self, OperatorSettings)
        self.model = model
        self.lock = threading.Lock()
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.estop_pub = self.create_publisher(Bool, topics.ESTOP, reliable)
        self.clients_by_request = {request: self.create_client(Trigger, name) for request, name in SERVICES.items()}
        self.create_subscription(HopperState, topics.STATE, self._on_state, qos_profile_sensor_data)
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, reliable)

    def _on_state(self, msg: HopperState) -> None:
        x = (msg.h, msg.h_dot, msg.phi_h, msg.phi_h_dot, msg.phi_k, msg.phi_k_dot, 1.0 if msg.contact else 0.0)
        with self.lock:
            self.model.on_state(x, time.monotonic())

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        with self.lock:
            for status in msg.status:
                level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
                self.model.on_report(status.name, level, status.message,
                                     {kv.key: kv.value for kv in status.values}, now)

    def discovered(self) -> bool:
        """policy_node's e-stop subscription and every service are matched."""
        return self.estop_pub.get_subscription_count() > 0 and all(
            c.service_is_ready() for c in self.clients_by_request.values())

    def estop(self) -> None:
        """The fast path: the matched topic, no round trip. policy_node's report confirms it on
        screen; the trigger service is not called as well, because that second request could
        arrive after the operator's reset and latch again."""
        self.estop_pub.publish(Bool(data=True))
        with self.lock:
            self.model.on_estop_sent(self.estop_pub.get_subscription_count(), time.monotonic())

    def request(self, request: str) -> None:
        client = self.clients_by_request[request]
        if not client.service_is_ready():
            with self.lock:
                self.model.note(f"{request}: {SERVICES[request]} not available (is policy_node running?)")
            return
        sent = time.monotonic()
        future = client.call_async(Trigger.Request())
        future.add_done_callback(lambda f: self._answered(request, sent, f))

    def _answered(self, request: str, sent: float, future: Any) -> None:
        elapsed = time.monotonic() - sent
        with self.lock:
            if future.exception() is not None:
                self.model.note(f"{request}: failed: {future.exception()}")
            else:
                result = future.result()
                self.model.on_answer(request, result.success, result.message, elapsed)


def draw(screen: Any, lines: Sequence[str]) -> None:
    height, width = screen.getmaxyx()
    screen.erase()
    for row, text in enumerate(lines[: height - 1]):
        attr = curses.A_BOLD if text.startswith("MODE:") else curses.A_NORMAL
        screen.addnstr(row, 0, text, width - 1, attr)
    screen.refresh()


def run_console(screen: Any, node: OperatorNode, refresh_s: float = 0.1) -> None:
    """Read keys and redraw until ``q``; a key acts the moment getch returns it."""
    curses.curs_set(0)
    screen.timeout(int(refresh_s * 1000))  # getch returns at once on a key, else after refresh_s
    actions: dict[str, Callable[[], None]] = {"estop": node.estop}
    while True:
        key = screen.getch()
        if key != -1 and key < 256:
            request = request_for_key(chr(key))
            if request == "quit":
                return
            if request is not None:
                actions.get(request, lambda r=request: node.request(r))()
        try:
            with node.lock:
                if not node.model.connected and node.discovered():
                    node.model.connected = True
                    node.model.note("connected to policy_node (e-stop topic subscriber and services matched)")
                lines = node.model.screen(time.monotonic())
            draw(screen, lines)
        except Exception as exc:  # a display problem must never take the e-stop key away
            screen.erase()
            screen.addnstr(0, 0, f"display error ({type(exc).__name__}: {exc}); keys still work: [space/e] E-STOP",
                           screen.getmaxyx()[1] - 1)
            screen.refresh()


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv if argv is None else argv)
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        print("operator: needs a terminal (run it in a shell, tmux or a pty); for scripts use "
              f"`ros2 service call {topics.ESTOP_SERVICE} std_srvs/srv/Trigger`", file=sys.stderr)
        return EXIT_NO_TERMINAL
    rclpy.init(args=args)
    try:
        node = OperatorNode(ConsoleModel())
    except ParameterError as exc:
        print(f"operator: cannot start: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return EXIT_CONFIG_ERROR
    # The key's thread takes the GIL back from the ROS thread within 0.5 ms instead of 5 ms.
    sys.setswitchinterval(5e-4)
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, name="operator_ros", daemon=True)
    spinner.start()
    problem = raise_priority(node.settings.realtime_priority)  # after the ROS threads exist: all of them
    if problem:
        node.model.note(problem)
    try:
        curses.wrapper(lambda screen: run_console(screen, node))
    except KeyboardInterrupt:
        pass
    finally:
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)  # before the node goes: a spinning thread at exit aborts the process
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
