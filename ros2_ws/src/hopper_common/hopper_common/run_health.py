"""What the nodes of a run reported about its health, from their /diagnostics counters (pure Python).

Each node keeps running totals in its diagnostic values (the names below are the one place they
are spelled: sim_node writes :data:`SIM_COMMAND_PREFIX` + reason and the real-time keys, policy_node
``faults``/``watchdog_trips``/``states_rejected``, driver_node ``stale_commands``/``answer_timeouts``).
Log lines are throttled (one a second per kind), so a summary counted from them under-reports;
the counters do not. :func:`summarize` turns the last report of every node into the counts and
sentences a run summary shows, and says when the simulated time ran slower than the wall clock.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

SIM_COMMAND_PREFIX = "commands_"  # sim_node: commands_<reason> for every CommandArbiter decision
SIM_OVERRUNS = "realtime_overruns"  # realtime clock: ticks a whole period late (the grid restarted)
SIM_TIME = "sim_time_s"
SIM_WALL_TIME = "wall_time_s"
SIM_REAL_TIME_FACTOR = "real_time_factor"  # simulated / wall seconds since the clock started
# Decisions of sim_node's command arbiter that cost torque (zero torque for that step).
SIM_BAD_COMMANDS = {"stale": "stale commands", "missing": "missing commands", "timeout": "command timeouts",
                    "ahead": "commands ahead of their state", "non-finite": "non-finite commands"}
# Counters of policy_node and driver_node (value key -> what it counts).
CONTROLLER_COUNTERS = {"faults": "controller faults", "watchdog_trips": "watchdog trips",
                       "states_rejected": "rejected states"}
DRIVER_COUNTERS = {"stale_commands": "driver stale commands", "answer_timeouts": "driver answer timeouts"}
SAFE_MODE = "safe"  # driver_node's mode value when it holds the motors off
SLOWER_THAN_REAL_TIME = 0.98  # a realtime run below this factor fell behind the wall clock


@dataclass
class RunHealth:
    """The counts (name -> total), one sentence per problem, and the real-time figures."""

    counts: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    real_time_factor: float | None = None
    slower_than_real_time: bool = False
    nodes: list[str] = field(default_factory=list)


def _count(values: Mapping[str, str], key: str) -> int:
    try:
        return int(values.get(key, "0"))
    except ValueError:
        return 0


def _add(health: RunHealth, node: str, label: str, n: int) -> None:
    if n > 0:
        health.counts[label] = health.counts.get(label, 0) + n
        health.warnings.append(f"{node}: {n} {label}")


def summarize(reports: Mapping[str, Mapping[str, str]]) -> RunHealth:
    """``reports``: the last diagnostic values of each node, by status name."""
    health = RunHealth(nodes=sorted(reports))
    for node in health.nodes:
        values = reports[node]
        for reason, label in SIM_BAD_COMMANDS.items():
            _add(health, node, label, _count(values, SIM_COMMAND_PREFIX + reason))
        for key, label in {**CONTROLLER_COUNTERS, **DRIVER_COUNTERS}.items():
            _add(health, node, label, _count(values, key))
        _add(health, node, "real-time overruns", _count(values, SIM_OVERRUNS))
        if values.get("mode") == SAFE_MODE:
            health.counts["safe mode"] = health.counts.get("safe mode", 0) + 1
            health.warnings.append(f"{node}: in safe mode ({values.get('reason', '')})")
        if SIM_REAL_TIME_FACTOR in values:
            factor = float(values[SIM_REAL_TIME_FACTOR])
            health.real_time_factor = factor
            if factor < SLOWER_THAN_REAL_TIME:
                health.slower_than_real_time = True
                health.warnings.append(
                    f"{node}: slower than real time: {values.get(SIM_TIME, '?')} s simulated in "
                    f"{values.get(SIM_WALL_TIME, '?')} s of wall time (factor {factor:.3f})")
    return health
