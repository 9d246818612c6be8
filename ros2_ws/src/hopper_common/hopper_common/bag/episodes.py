"""Episodes out of the messages of a rollout bag or of a recording of the running stack.

Commands and policy outputs are matched to states by header stamp (the stack stamps a command with
the stamp of the state it answers). Step t of an episode is the transition from state t to state
t+1 under command t, and is only kept when it is known to be one control step:

* state t has a recorded command (and a policy output, when the bag has any: distillation needs
  k, K, x_hat; policy_node answers without one while it is not running);
* the stamp of state t+1 follows within ``STEP_GAP_FACTOR`` times the recording's typical stamp
  step (the median). sim_node's ``/hopper/reset`` skips one control period before publishing the
  reset state, and a state the recorder lost leaves the same hole: either way the transition is
  not a step of the robot, so a new episode starts there;
* the stamps increase: a stamp going backwards is a restarted stack (a new run; its commands are
  told apart from the old run's by log time, since their stamps may repeat).

Everything that is in no episode is dropped and counted in one warning: commands/outputs from
before the first recorded state (the recorder subscribed mid-stream) or after the last one, those
answering an unrecorded state, and those "in no episode": answering a state that starts no kept
step (the last state of a live recording, the one before a reset, one whose policy output was not
recorded), like the states that start or end nothing.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from .. import topics
from ..state import ACTION_DIM, STATE_DIM, STATE_FIELDS
from .read import BagContents, BagError, BagMessage

# A stamp step beyond this many typical steps is not one control step (a reset, a lost state).
STEP_GAP_FACTOR = 1.5

FloatArray = NDArray[np.float64]


@dataclass
class Rollout:
    """One episode read from a rollout bag; arrays follow ``hopper_common.state`` order.

    ``states[t]`` is answered by ``commands[t]`` (and the policy terms at t); ``states[T]`` is the
    state the last command led to. The policy arrays are None when the bag has no policy output.
    """

    path: Path
    states: FloatArray  # (T+1, 7)
    commands: FloatArray  # (T, 2) the applied torques (hip, knee)
    stamps_ns: NDArray[np.int64]  # (T+1,) header stamps of the states
    foot_force: FloatArray  # (T+1,) measured foot normal force [N] (NaN if not measured)
    k: FloatArray | None = None  # (T, 2)
    K: FloatArray | None = None  # (T, 2, 7)
    x_desired: FloatArray | None = None  # (T, 7)
    u_mean: FloatArray | None = None  # (T, 2)
    policy: str | None = None  # PolicyOutput.policy of the first step
    metadata: dict[str, Any] = field(default_factory=dict)
    recovered: bool = False
    warnings: list[str] = field(default_factory=list)
    episode: int = 0  # index within its bag, in recording order

    @property
    def num_steps(self) -> int:
        return int(self.commands.shape[0])

    @property
    def has_policy_terms(self) -> bool:
        return self.k is not None


@dataclass
class RolloutRecording:
    """The episodes of one bag, in recording order."""

    path: Path
    episodes: list[Rollout]
    warnings: list[str]  # also on the first episode, so a data set built from episodes keeps them
    recovered: bool


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def _index_by_stamp(bag: Path, messages: Sequence[BagMessage], what: str) -> dict[int, Any]:
    index: dict[int, Any] = {}
    for m in messages:
        stamp = _stamp_ns(m.message)
        if stamp in index:
            raise BagError(f"{bag}: two {what} messages carry header stamp {stamp} ns")
        index[stamp] = m.message
    return index


def _runs(bag: Path, states: Sequence[BagMessage]) -> list[list[BagMessage]]:
    """States in log order, cut where the stamp goes backwards (a restarted stack)."""
    runs: list[list[BagMessage]] = [[states[0]]]
    for m in states[1:]:
        stamp, last = _stamp_ns(m.message), _stamp_ns(runs[-1][-1].message)
        if stamp == last:
            raise BagError(f"{bag}: two {topics.STATE} messages carry header stamp {stamp} ns")
        if stamp < last:
            runs.append([m])
        else:
            runs[-1].append(m)
    return runs


def _by_run(messages: Sequence[BagMessage], run_starts: list[int]) -> list[list[BagMessage]]:
    buckets: list[list[BagMessage]] = [[] for _ in run_starts]
    for m in messages:
        buckets[max(bisect_right(run_starts, m.log_time_ns) - 1, 0)].append(m)
    return buckets


def _true_spans(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) of every maximal run of True in ``mask``."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def _check_finite(bag: Path, what: str, arr: FloatArray, stamps: NDArray[np.int64], names: Sequence[str]) -> None:
    bad = np.argwhere(~np.isfinite(arr.reshape(len(arr), -1)))
    if bad.size:
        i, j = bad[0]
        name = names[j] if len(names) > 1 else names[0]
        raise BagError(f"{bag}: {what} at stamp {stamps[i]} ns has {name} = {arr.reshape(len(arr), -1)[i, j]}")


def _episode(bag: Path, kept: list[Any], stamps: NDArray[np.int64], commands: dict[int, Any],
             outputs: dict[int, Any] | None) -> Rollout:
    """The Rollout of states ``kept`` (T+1) whose first T are answered."""
    steps = len(kept) - 1
    x = np.array([[m.h, m.h_dot, m.phi_h, m.phi_h_dot, m.phi_k, m.phi_k_dot, float(bool(m.contact))]
                  for m in kept], dtype=float)
    _check_finite(bag, "state", x, stamps, STATE_FIELDS)
    u = np.array([[commands[s].hip, commands[s].knee] for s in stamps[:steps]], dtype=float)
    _check_finite(bag, "command", u, stamps, ("hip", "knee"))
    rollout = Rollout(path=bag, states=x, commands=u, stamps_ns=stamps.copy(),
                      foot_force=np.array([m.foot_force for m in kept], dtype=float))
    if outputs is not None:
        out = [outputs[s] for s in stamps[:steps]]
        rollout.k = np.array([o.k for o in out], dtype=float).reshape(steps, ACTION_DIM)
        rollout.K = np.array([o.gains for o in out], dtype=float).reshape(steps, ACTION_DIM, STATE_DIM)
        rollout.x_desired = np.array([o.x_desired for o in out], dtype=float).reshape(steps, STATE_DIM)
        rollout.u_mean = np.array([o.u for o in out], dtype=float).reshape(steps, ACTION_DIM)
        rollout.policy = out[0].policy
        for name in ("k", "K", "x_desired", "u_mean"):
            _check_finite(bag, "policy output", getattr(rollout, name), stamps, (name,))
    return rollout


def episodes_from_contents(contents: BagContents, *, min_steps: int = 1) -> RolloutRecording:
    """Cut the rollout topics of ``contents`` into episodes (see the module docstring)."""
    if isinstance(min_steps, bool) or not isinstance(min_steps, int) or min_steps < 1:
        raise BagError(f"min_steps must be an int >= 1, got {min_steps!r}")
    bag = contents.path
    states = contents.by_topic(topics.STATE)
    if not states:
        raise BagError(f"{bag}: no {topics.STATE} messages (topics: {sorted(contents.topics)})")
    has_terms = bool(contents.by_topic(topics.POLICY_OUTPUT))
    runs = _runs(bag, states)
    starts = [run[0].log_time_ns for run in runs]
    dropped: Counter[str] = Counter()
    breaks: Counter[str] = Counter()
    episodes: list[Rollout] = []
    for run, run_commands, run_outputs in zip(runs, _by_run(contents.by_topic(topics.COMMAND), starts),
                                              _by_run(contents.by_topic(topics.POLICY_OUTPUT), starts)):
        stamps = np.array([_stamp_ns(m.message) for m in run], dtype=np.int64)
        commands = _index_by_stamp(bag, run_commands, topics.COMMAND)
        outputs = _index_by_stamp(bag, run_outputs, topics.POLICY_OUTPUT)
        recorded = set(stamps.tolist())
        for what, index in ((topics.COMMAND, commands), (topics.POLICY_OUTPUT, outputs)):
            orphans = np.array(sorted(set(index) - recorded), dtype=np.int64)
            dropped[f"{what} message(s) from before the first recorded state"] += int(np.sum(orphans < stamps[0]))
            dropped[f"{what} message(s) from after the last recorded state"] += int(np.sum(orphans > stamps[-1]))
            dropped[f"{what} message(s) answering an unrecorded state"] += int(
                np.sum((orphans > stamps[0]) & (orphans < stamps[-1])))
        answered = np.array([s in commands and (not has_terms or s in outputs) for s in stamps.tolist()])
        gaps = np.diff(stamps)
        regular = gaps <= STEP_GAP_FACTOR * float(np.median(gaps)) if gaps.size else gaps.astype(bool)
        steps = answered[:-1] & regular
        spans = _true_spans(steps)
        if spans:  # what cut the run between its first and last step (not its ragged edges)
            inside = slice(spans[0][0], spans[-1][1])
            breaks["stamp jump(s) (a reset or a lost state)"] += int(np.sum(~regular[inside]))
            breaks["state(s) without a recorded command or policy output"] += int(
                np.sum(~answered[:-1][inside] & regular[inside]))
        used = np.zeros(len(stamps), dtype=bool)  # states that start a kept step
        in_episodes = 0
        for a, b in spans:
            if b - a < min_steps:
                dropped[f"episode(s) shorter than {min_steps} steps"] += 1
                continue
            kept = [m.message for m in run[a:b + 1]]
            episodes.append(_episode(bag, kept, stamps[a:b + 1], commands, outputs if has_terms else None))
            used[a:b] = True
            in_episodes += b + 1 - a
        dropped[f"{topics.STATE} message(s) in no episode"] += len(run) - in_episodes
        for what, index in ((topics.COMMAND, commands), (topics.POLICY_OUTPUT, outputs)):
            dropped[f"{what} message(s) in no episode"] += sum(s in index for s in stamps[~used].tolist())
    breaks["restart(s) of the stamps"] = len(runs) - 1

    if not episodes:
        raise BagError(f"{bag}: no complete step ({len(states)} states, "
                       f"{len(contents.by_topic(topics.COMMAND))} commands; a step needs a state, its command"
                       f"{' and policy output' if has_terms else ''} and the next state one stamp step later)")
    for i, episode in enumerate(episodes):
        episode.episode = i
        episode.recovered = contents.recovered
    warnings = list(contents.warnings)
    lost = [f"{n} {what}" for what, n in dropped.items() if n]
    if lost or len(episodes) > 1:
        cuts = [f"{n} {what}" for what, n in breaks.items() if n]
        warnings.append(f"{bag}: read {len(episodes)} episode(s) of {sum(e.num_steps for e in episodes)} steps"
                        + (f" (split at {', '.join(cuts)})" if len(episodes) > 1 and cuts else "")
                        + (f"; dropped {', '.join(lost)}" if lost else ""))
    episodes[0].warnings = warnings
    return RolloutRecording(bag, episodes, warnings, contents.recovered)


__all__ = ["Rollout", "RolloutRecording", "STEP_GAP_FACTOR", "episodes_from_contents"]
