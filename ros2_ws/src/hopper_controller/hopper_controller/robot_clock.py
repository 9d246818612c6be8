"""The clock policy_node's safety rules run on: the guarded robot's own (pure Python, no rclpy).

A simulated or emulated robot publishes its time on ``/clock`` (sim_node; driver_node's stepped
emulation, whose time waits for each command); under host load that time runs slower than the
wall's, and a watchdog on wall time then faults a robot that missed nothing. The real robot
publishes no ``/clock``: its time is the wall's. So the node tells :class:`RobotClock` whether the
graph has a ``/clock`` publisher and hands it every ``/clock`` reading; :meth:`RobotClock.now` is
then the robot's time.

``now()`` is continuous and never goes back, whatever the source does: a switch of source, or a
simulator whose clock restarts at 0 after a reset, continues from the value it had (the reset
costs no watchdog period and fakes none). It advances only by the robot's own steps, so when the
robot's clock stops, ``now()`` stops: the wall-clock backstop of
:class:`~hopper_controller.safety.SafetySupervisor` covers that case.
"""

from __future__ import annotations

import time
from typing import Callable

WALL = "wall"
GRAPH = "/clock"


class RobotClock:
    """Seconds of the robot's time, from ``wall`` (monotonic) or from the graph's ``/clock``."""

    def __init__(self, wall: Callable[[], float] = time.monotonic) -> None:
        self._wall = wall
        self.source = WALL
        self._elapsed = 0.0  # now() at the anchor
        self._anchor_wall = wall()
        self._graph_s: float | None = None  # newest /clock reading

    def now(self) -> float:
        if self.source == WALL:
            return self._elapsed + (self._wall() - self._anchor_wall)
        return self._elapsed

    def wall(self) -> float:
        return self._wall()

    def on_graph_time(self, t_s: float) -> None:
        """One ``/clock`` reading [s]. Only forward steps advance the robot's time."""
        previous, self._graph_s = self._graph_s, float(t_s)
        if self.source == GRAPH and previous is not None and t_s > previous:
            self._elapsed += t_s - previous

    def choose(self, graph_clock_published: bool, ambiguous: bool = False) -> str | None:
        """Follow the graph: ``/clock`` once it has a publisher and a reading came, else the wall.
        ``ambiguous``: more than one node publishes ``/clock`` (a second robot on the domain), so its
        readings interleave two times and none of them is the robot's: the wall clock.
        Returns a line saying so when the source changed, None otherwise."""
        wanted = GRAPH if graph_clock_published and not ambiguous and self._graph_s is not None else WALL
        if wanted == self.source:
            return None
        self._elapsed = self.now()
        self._anchor_wall = self._wall()
        self.source = wanted
        if wanted == GRAPH:
            return "safety clock: the graph's /clock (a simulated or emulated robot publishes it)"
        self._graph_s = None  # a later /clock publisher starts from its own first reading
        if ambiguous:
            return "safety clock: the wall clock (several /clock publishers: whose time is the robot's is unknown)"
        return "safety clock: the wall clock (no /clock publisher in the graph)"
