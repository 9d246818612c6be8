"""An episode cut out of a live recording (sim_node + policy_node + recorder).

A live bag is not a clean rollout: the simulator publishes states before the controller is
connected, a reset (``/hopper/reset``) starts the episode mid-bag, and the processes stop in some
order. :func:`episode_from_bag` finds the episode: it starts at a given stamp, or at the last
recorded state equal to a paper initial state x0^i (what a reset to x0^i publishes), or at the
first answered state; it runs over consecutive states each answered by a command (and a policy
output when the bag has them) and ends with the state the last command led to.

The arrays follow ``hopper_common.state`` order; ``commands[t]`` and the policy terms answer
``states[t]``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hopper_common import topics
from hopper_common.bag.read import BagError, read_bag
from hopper_common.state import ACTION_DIM, CONTROL_PERIOD_S, STATE_DIM, initial_state

FloatArray = NDArray[np.float64]
INITIAL_STATE_TOLERANCE = 1e-9


@dataclass
class Episode:
    path: Path
    stamps_ns: NDArray[np.int64]  # (T+1,)
    states: FloatArray  # (T+1, 7)
    commands: FloatArray  # (T, 2) torques sent
    k: FloatArray | None  # (T, 2)
    K: FloatArray | None  # (T, 2, 7)
    x_desired: FloatArray | None  # (T, 7)
    u_mean: FloatArray | None  # (T, 2)
    terrain: FloatArray  # (T+1, 2) floor height, slope in force at each state
    policy: str | None
    warnings: list[str] = field(default_factory=list)

    @property
    def num_steps(self) -> int:
        return int(self.commands.shape[0])

    @property
    def times_s(self) -> FloatArray:
        return (self.stamps_ns - self.stamps_ns[0]) * 1e-9

    @property
    def has_policy_terms(self) -> bool:
        return self.K is not None

    @classmethod
    def from_rollout(cls, rollout: Any) -> "Episode":
        """From a ``hopper_common.bag.rollout.Rollout`` (``read_rollout_bag``): flat floor assumed."""
        return cls(Path(rollout.path), np.asarray(rollout.stamps_ns, dtype=np.int64), rollout.states,
                   rollout.commands, rollout.k, rollout.K, rollout.x_desired, rollout.u_mean,
                   np.zeros((len(rollout.states), 2)), rollout.policy, list(rollout.warnings))


def _stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _state_row(m: Any) -> list[float]:
    return [m.h, m.h_dot, m.phi_h, m.phi_h_dot, m.phi_k, m.phi_k_dot, 1.0 if m.contact else 0.0]


def episode_from_bag(
    path: str | os.PathLike[str],
    *,
    start_stamp_ns: int | None = None,
    from_initial_state: int | None = None,
    duration_s: float | None = None,
) -> Episode:
    """The episode in a live bag (see the module doc); :class:`BagError` if there is none."""
    if start_stamp_ns is not None and from_initial_state is not None:
        raise ValueError("give start_stamp_ns or from_initial_state, not both")
    bag = read_bag(path, [topics.STATE, topics.COMMAND, topics.POLICY_OUTPUT, topics.TERRAIN])
    where = Path(path)
    warnings = list(bag.warnings)

    states: dict[int, Any] = {}
    for m in bag.by_topic(topics.STATE):
        stamp = _stamp(m.message)
        if stamp in states:
            raise BagError(f"{where}: two {topics.STATE} messages carry stamp {stamp} ns")
        states[stamp] = m.message
    if not states:
        raise BagError(f"{where}: no {topics.STATE} messages (topics: {sorted(bag.topics)})")
    commands = {_stamp(m.message): m.message for m in bag.by_topic(topics.COMMAND)}
    outputs = {_stamp(m.message): m.message for m in bag.by_topic(topics.POLICY_OUTPUT)}
    order = sorted(states)

    start = _start_index(where, order, states, commands, start_stamp_ns, from_initial_state)

    need_terms = bool(outputs)
    max_steps = None if duration_s is None else int(round(duration_s / CONTROL_PERIOD_S))
    end = _end_index(order, start, commands, outputs if need_terms else None, max_steps)
    steps = end - start
    if steps < 1:
        raise BagError(f"{where}: the state at stamp {order[start]} ns starts no answered step")
    if max_steps is not None and steps < max_steps:
        warnings.append(f"episode has {steps} steps ({steps * CONTROL_PERIOD_S:.2f} s), "
                        f"shorter than the {duration_s} s asked for: state {end - start} of it is unanswered")
    gaps = np.diff(order[start:end + 1])
    if np.any(gaps != gaps[0]):
        warnings.append(f"state stamps are not evenly spaced (steps of {sorted(set(gaps.tolist()))} ns)")

    kept = order[start:end + 1]
    x = np.array([_state_row(states[s]) for s in kept], dtype=float)
    u = np.array([[commands[s].hip, commands[s].knee] for s in kept[:-1]], dtype=float)
    episode = Episode(where, np.asarray(kept, dtype=np.int64), x, u, None, None, None, None,
                      _terrain_at(bag, kept), None, warnings)
    if need_terms:
        out = [outputs[s] for s in kept[:-1]]
        episode.k = np.array([o.k for o in out], dtype=float).reshape(steps, ACTION_DIM)
        episode.K = np.array([o.gains for o in out], dtype=float).reshape(steps, ACTION_DIM, STATE_DIM)
        episode.x_desired = np.array([o.x_desired for o in out], dtype=float).reshape(steps, STATE_DIM)
        episode.u_mean = np.array([o.u for o in out], dtype=float).reshape(steps, ACTION_DIM)
        episode.policy = out[0].policy
    bad = np.argwhere(~np.isfinite(x))
    if bad.size:
        i, j = bad[0]
        raise BagError(f"{where}: state {i} of the episode (stamp {kept[i]} ns) is not finite")
    return episode


def _start_index(where: Path, order: list[int], states: dict[int, Any], commands: dict[int, Any],
                 start_stamp_ns: int | None, from_initial_state: int | None) -> int:
    """Index in ``order`` of the episode's first state: the stamp asked for, the last reset to
    x0^i, or else the first answered state."""
    if start_stamp_ns is not None:
        if start_stamp_ns not in states:
            raise BagError(f"{where}: no {topics.STATE} with stamp {start_stamp_ns} ns")
        return order.index(start_stamp_ns)
    if from_initial_state is not None:
        x0 = initial_state(from_initial_state)
        matches = [i for i, s in enumerate(order)
                   if np.max(np.abs(np.array(_state_row(states[s])[:6]) - x0[:6])) <= INITIAL_STATE_TOLERANCE]
        if not matches:
            raise BagError(f"{where}: no recorded state equals x0^{from_initial_state} = {x0[:6].tolist()} "
                           "(was the simulator reset to it while recording?)")
        return matches[-1]
    answered = [i for i, s in enumerate(order) if s in commands]
    if not answered:
        raise BagError(f"{where}: no {topics.STATE} is answered by a {topics.COMMAND}")
    return answered[0]


def _end_index(order: list[int], start: int, commands: dict[int, Any], outputs: dict[int, Any] | None,
               max_steps: int | None) -> int:
    """Index of the episode's last state: the run of answered states (with policy terms where the bag
    has them) from ``start``, at most ``max_steps`` long."""
    end = start
    while end < len(order) and order[end] in commands and (outputs is None or order[end] in outputs):
        if max_steps is not None and end - start >= max_steps:
            break
        end += 1
    if end == len(order):  # the last command's outcome was not recorded
        end -= 1
    return end


def _terrain_at(bag: Any, kept: list[int]) -> FloatArray:
    """Floor height and slope in force at each state: the last /hopper/terrain logged before it."""
    terrain = [(m.log_time_ns, m.message.floor_height, m.message.slope) for m in bag.by_topic(topics.TERRAIN)]
    state_log = {_stamp(m.message): m.log_time_ns for m in bag.by_topic(topics.STATE)}
    out = np.zeros((len(kept), 2))
    # Before the first message: the first one (latched, published when the simulator started).
    current = (terrain[0][1], terrain[0][2]) if terrain else (0.0, 0.0)
    j = 0
    for i, stamp in enumerate(kept):
        while j < len(terrain) and terrain[j][0] <= state_log[stamp]:
            current = (terrain[j][1], terrain[j][2])
            j += 1
        out[i] = current
    return out
