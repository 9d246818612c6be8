"""When a fresh participant has seen the whole graph (pure Python: no rclpy, so ``main`` stays fast).

The CLI has no daemon: each verb discovers the graph itself. A fixed wait either cost every call its
full length or, on a loaded machine, returned a partial graph: peers answer a new participant one by
one, a node's endpoints arrive before its name, its services after it, and a sample lost to a starved
process waits for the next announcement. Three rules, each from a miss seen on the 2-core VM:

* **Quiet**: the graph (nodes, topics, services and their types) has not changed for :data:`SETTLE_S`.
  With one core busy at load average 38, 16 fresh participants saw the stack's two nodes complete
  after 0.02-2.4 s, with quiet gaps of up to 1.3 s between two arrivals (0.5 and 1.0 s of quiet
  missed a node in 2-3 of 10 tries).
* **One announcement period and a margin**: no listing before :data:`ANNOUNCEMENT_S`, Fast DDS's
  participant announcement period (3 s) plus 1 s. A fresh participant often sees a peer only at the
  peer's next periodic announcement: with one core busy, the first of the stack's two nodes arrived
  0.02-2.97 s after the CLI's node was created (10 tries), and a quiet graph without it looked
  complete (a whole node missing in 1 of 10 tries; with a 3-s floor, still in 3 of 3 runs of 10).
* **Visibly complete**: what the graph itself shows is missing, the caller reports as ``gaps``
  (endpoints whose node's name has not arrived, a node with none of the services every rclpy node
  offers). A graph with gaps needs :data:`GAP_EXTRA_S` more quiet (a node may really offer no
  services), which covered the settled listings that missed all of one node's services.

:data:`DISCOVERY_CAP_S` bounds it all.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Hashable

SETTLE_S = 2.0
ANNOUNCEMENT_S = 4.0
GAP_EXTRA_S = 3.0
DISCOVERY_CAP_S = 10.0


@dataclass
class Settle:
    """Feed it what the graph shows at monotonic times; :meth:`settled` says when to stop looking."""

    start_s: float
    cap_s: float = DISCOVERY_CAP_S
    settle_s: float = SETTLE_S
    announcement_s: float = ANNOUNCEMENT_S
    gap_extra_s: float = GAP_EXTRA_S
    _snapshot: Hashable = field(default=None, init=False)
    _changed_s: float = field(default=0.0, init=False)
    _gaps: str | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if not (self.cap_s > 0 and self.settle_s >= 0 and self.announcement_s >= 0 and self.gap_extra_s >= 0):
            raise ValueError(f"discovery waits must be positive: cap {self.cap_s}, settle {self.settle_s}, "
                             f"announcement {self.announcement_s}, gap extra {self.gap_extra_s}")
        self._changed_s = self.start_s

    def observe(self, snapshot: Hashable, now_s: float, gaps: str | None = None) -> None:
        """What the graph shows at ``now_s``; ``gaps``: what it visibly lacks (None: nothing)."""
        if snapshot != self._snapshot:
            self._snapshot, self._changed_s = snapshot, now_s
        self._gaps = gaps

    @property
    def gaps(self) -> str | None:
        """What the last observed graph visibly lacked."""
        return self._gaps

    def quiet_for(self, now_s: float) -> float:
        return now_s - self._changed_s

    def timed_out(self, now_s: float) -> bool:
        return now_s - self.start_s >= self.cap_s

    def settled(self, now_s: float) -> bool:
        needed = self.settle_s + (self.gap_extra_s if self._gaps else 0.0)
        waited = now_s - self.start_s >= min(self.announcement_s, self.cap_s)
        return self.quiet_for(now_s) >= needed and waited
