"""When a fresh participant has seen the whole graph (pure Python: no rclpy, so ``main`` stays fast).

The CLI has no daemon: each verb discovers the graph itself. A fixed wait either cost every call its
full length or, on a loaded machine, returned a partial graph: peers answer a new participant one by
one, a node's endpoints arrive before its name, and a sample lost to a starved process waits for the
next heartbeat. Discovery has *settled* when the graph (nodes, topics, services and their types) has
not changed for :data:`SETTLE_S`. Measured with one core busy at load average 38 (2 cores): 16
fresh participants saw the stack's two nodes complete after 0.02-2.4 s, with quiet gaps of up to
1.3 s between two arrivals (0.5 and 1.0 s of quiet missed a node in 2-3 of 10 tries). Until a node
other than our own appears an empty graph looks stable too, so that case waits :data:`EMPTY_WAIT_S`,
Fast DDS's announcement period (a peer that missed our first announcements answers its next one);
:data:`DISCOVERY_CAP_S` bounds it all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Hashable

SETTLE_S = 2.0
EMPTY_WAIT_S = 3.0
DISCOVERY_CAP_S = 10.0


@dataclass
class Settle:
    """Feed it what the graph shows at monotonic times; :meth:`settled` says when to stop looking."""

    start_s: float
    cap_s: float = DISCOVERY_CAP_S
    settle_s: float = SETTLE_S
    empty_wait_s: float = EMPTY_WAIT_S
    _snapshot: Hashable = field(default=None, init=False)
    _changed_s: float = field(default=0.0, init=False)
    _foreign: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        if not (self.cap_s > 0 and self.settle_s >= 0 and self.empty_wait_s >= 0):
            raise ValueError(f"discovery waits must be positive: cap {self.cap_s}, settle {self.settle_s}, "
                             f"empty {self.empty_wait_s}")
        self._changed_s = self.start_s

    def observe(self, snapshot: Hashable, foreign: bool, now_s: float) -> None:
        """What the graph shows at ``now_s``; ``foreign``: it holds a node other than our own."""
        if snapshot != self._snapshot:
            self._snapshot, self._changed_s = snapshot, now_s
        self._foreign = foreign

    def timed_out(self, now_s: float) -> bool:
        return now_s - self.start_s >= self.cap_s

    def settled(self, now_s: float) -> bool:
        quiet = now_s - self._changed_s >= self.settle_s
        waited = self._foreign or now_s - self.start_s >= min(self.empty_wait_s, self.cap_s)
        return quiet and waited
