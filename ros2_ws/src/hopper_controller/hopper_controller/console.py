"""The operator console's model: keys, what the robot reports, and the screen's text (no rclpy).

``operator_node`` feeds it the node's /diagnostics reports, the /hopper/state stream and the answers
to the operator's requests, and draws :meth:`ConsoleModel.screen`. The keys (:data:`KEYS`) map to
the requests policy_node serves; the e-stop key is handled before anything else by the node (it
publishes on the already-discovered /hopper/estop topic, which every controller and driver
subscribes to, so it needs no service discovery at the moment of the press).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from hopper_common.metrics import phvs
from hopper_common.state import CONTROL_PERIOD_S, STATE_DIM

# key -> request; space and "e" both e-stop: the largest key on the board is the easiest to hit.
KEYS: Mapping[str, str] = {
    " ": "estop", "e": "estop", "r": "reset", "a": "arm", "s": "start", "d": "disarm", "q": "quit",
}
HELP = "[space/e] E-STOP  [r] reset e-stop  [a] arm  [s] start  [d] disarm  [q] quit"  # fits 80 columns
PHVS_WINDOW_S = 10.0  # PHVS over the last this many seconds of states


def request_for_key(key: str) -> str | None:
    """The request a key stands for (case-insensitive), None for any other key."""
    return KEYS.get(key.lower()) if len(key) == 1 else None


@dataclass
class NodeReport:
    """The latest /diagnostics status of one node."""

    name: str
    level: str
    message: str
    values: dict[str, str]
    received_s: float


LEVEL_NAMES = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


@dataclass
class ConsoleModel:
    """Everything the console shows; every update carries the monotonic time it happened at."""

    controller_name: str = "hopper_controller: policy_node"
    history: int = 8  # answers kept on screen
    reports: dict[str, NodeReport] = field(default_factory=dict)
    answers: deque[str] = field(default_factory=lambda: deque(maxlen=8))
    connected: bool = False
    connection_note: str = "discovering policy_node ..."
    states_seen: int = 0
    last_state_s: float | None = None
    estop_sent_s: float | None = None  # an e-stop published and not yet reported latched

    def __post_init__(self) -> None:
        window = int(round(PHVS_WINDOW_S / CONTROL_PERIOD_S))
        self._states = np.zeros((window, STATE_DIM))
        self._filled = 0
        self.answers = deque(maxlen=self.history)

    # -- updates -----------------------------------------------------------------------------

    def on_state(self, x: Sequence[float], now_s: float) -> None:
        """One /hopper/state (h, h_dot, phi_h, phi_h_dot, phi_k, phi_k_dot, c)."""
        self._states = np.roll(self._states, -1, axis=0)
        self._states[-1] = x
        self._filled = min(self._filled + 1, len(self._states))
        self.states_seen += 1
        self.last_state_s = now_s

    def on_report(self, name: str, level: int, message: str, values: Mapping[str, str], now_s: float) -> None:
        self.reports[name] = NodeReport(name, LEVEL_NAMES.get(level, str(level)), message, dict(values), now_s)
        if name == self.controller_name and self.estop_sent_s is not None and values.get("mode") == "estop":
            self.answers.append(f"estop: confirmed by policy_node: {message} "
                                f"({1e3 * (now_s - self.estop_sent_s):.0f} ms after the key)")
            self.estop_sent_s = None

    def on_estop_sent(self, subscribers: int, now_s: float) -> None:
        """The e-stop went out on the topic; policy_node's next report confirms it (see on_report)."""
        self.estop_sent_s = now_s
        self.answers.append(f"estop: published on /hopper/estop to {subscribers} subscriber(s)"
                            + ("" if subscribers else ": NOBODY LISTENS - is policy_node running?"))

    def on_answer(self, request: str, success: bool, message: str, elapsed_s: float) -> None:
        verdict = "ok" if success else "REFUSED"
        self.answers.append(f"{request}: {verdict}: {message} ({1e3 * elapsed_s:.0f} ms)")

    def note(self, text: str) -> None:
        self.answers.append(text)

    # -- reading -----------------------------------------------------------------------------

    def window_phvs(self) -> float | None:
        """PHVS (``eq:policy_perf_metric``) of the states of the last :data:`PHVS_WINDOW_S`; None
        before two states (x_0 and one step) have arrived."""
        if self._filled < 2:
            return None
        return float(phvs(self._states[-self._filled:]))

    def controller(self) -> NodeReport | None:
        return self.reports.get(self.controller_name)

    def mode(self) -> str:
        report = self.controller()
        return report.values.get("mode", "?") if report else "unknown"

    def screen(self, now_s: float) -> list[str]:
        """The console's lines, top to bottom."""
        report = self.controller()
        lines = [f"hopper operator console   {'ready' if self.connected else self.connection_note}", HELP, ""]
        lines.append(f"MODE: {self.mode().upper()}" + ("" if report else "   (no report from policy_node yet)"))
        if report is not None:
            v = report.values
            lines.append(f"  {report.level}: {report.message}")
            lines.append(f"  torque limit {v.get('torque_limit', '?')} N m   beta {v.get('beta', '?')}   "
                         f"robot {v.get('robot', '?')}   policy {v.get('policy', '?')}")
            lines.append(f"  faults {v.get('faults', '?')}   states answered {v.get('states_answered', '?')}   "
                         f"rejected {v.get('states_rejected', '?')}")
            lines.append(f"  last event: {v.get('last_event', '') or '-'}")
        value = self.window_phvs()
        age = "no state yet" if self.last_state_s is None else f"last {1e3 * (now_s - self.last_state_s):.0f} ms ago"
        lines.append(f"PHVS (last {PHVS_WINDOW_S:g} s): {'-' if value is None else f'{value:.4f}'} m^2/s^2   "
                     f"states {self.states_seen} ({age})")
        lines += ["", "nodes:"]
        for name in sorted(self.reports):
            r = self.reports[name]
            lines.append(f"  {r.level:<5} {name}: {r.message} ({now_s - r.received_s:.1f} s ago)")
        lines += ["", "answers:"] + [f"  {a}" for a in self.answers]
        return lines
