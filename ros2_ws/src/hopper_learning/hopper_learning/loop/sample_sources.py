"""Rollouts of a TVLG policy on the simulator, and the bag round trip the fitting reads from.

:class:`RolloutSource` is the seam between the optimiser and where its data come from. The product
path is :class:`BagRolloutSource`: every rollout is written as a rosbag2 MCAP bag
(``hopper_common.bag.rollout``: HopperState, TorqueCommand, PolicyOutput with k, K, x_hat, u) and the
fitting sees only what is read back from the bags. A bag that cannot be read or fails the checks
is rejected with a message naming the bag and the problem; the iteration goes on with the others
as long as ``min_valid`` remain. :class:`SimulatorRolloutSource` (in memory) serves the benchmark
of the bag overhead and the ground-truth reference.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Protocol, Sequence

import numpy as np
from numpy.typing import NDArray

from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.robot import RobotParameters
from hopper_common.state import ACTION_DIM, CONTROL_PERIOD_S, STATE_DIM

if TYPE_CHECKING:
    from hopper_learning.distill.domain import SampleRobots

FloatArray = NDArray[np.float64]
LOG = logging.getLogger(__name__)


@dataclass
class RolloutData:
    """One episode: states (T+1, 7), applied torques (T, 2), and where it came from."""

    states: FloatArray
    actions: FloatArray
    failure: str | None = None
    source: str = ""
    means: FloatArray | None = None  # (T, 2) policy mean actions, when known


@dataclass
class RolloutBatch:
    rollouts: list[RolloutData]
    rejected: list[str] = field(default_factory=list)  # one message per rejected rollout

    @property
    def states(self) -> FloatArray:
        return np.stack([r.states for r in self.rollouts])

    @property
    def actions(self) -> FloatArray:
        return np.stack([r.actions for r in self.rollouts])

    @property
    def failed(self) -> bool:
        return any(r.failure for r in self.rollouts)


class RolloutSource(Protocol):
    """Where the loop's rollouts come from: ``collect`` the noisy samples of an iteration,
    ``evaluate`` one noise-free run of the mean policy (the ``*_eval`` metrics)."""

    def collect(
        self, policy: TvlgPolicy, x0: FloatArray, n: int, steps: int, rng: np.random.Generator, tag: str
    ) -> RolloutBatch: ...

    def evaluate(self, policy: TvlgPolicy, x0: FloatArray, steps: int) -> RolloutData: ...


class Simulator(Protocol):
    """What the rollouts need of ``hopper_sim.simulator.HopperSimulator``."""

    def reset(self, state: FloatArray) -> FloatArray: ...
    def step(self, torque: FloatArray) -> FloatArray: ...
    @property
    def failure(self) -> str | None: ...
    applied_torque: FloatArray
    robot: RobotParameters


def run_policy(
    sim: Simulator,
    policy: TvlgPolicy,
    x0: FloatArray,
    steps: int,
    rng: np.random.Generator | None,
    mean_limit: float | None = None,
    after_step: Callable[[int, FloatArray, FloatArray], None] | None = None,
) -> RolloutData:
    """One rollout of ``steps`` control steps; ``rng=None`` runs the noise-free mean.

    ``after_step(t + 1, x_t, x_t+1)`` runs after every step, before the next action (it may change the
    simulator's ground, as the distillation rollouts on changing ground do).

    ``mean_limit`` clips the mean action before the noise is added: "we allow a maximum torque 90 %
    of the maximum torque. The remaining 10 % are then available for sampling" (Section II-C), so
    the optimiser passes its nominal torque limit for every rollout it learns from.
    """
    if steps > policy.horizon:
        raise ValueError(f"rollout of {steps} steps is longer than the policy horizon {policy.horizon}")
    states = np.empty((steps + 1, STATE_DIM))
    actions = np.empty((steps, ACTION_DIM))
    means = np.empty((steps, ACTION_DIM))
    states[0] = sim.reset(np.asarray(x0, dtype=float))
    failure = None
    for t in range(steps):
        means[t] = policy.mean(t, states[t])
        if mean_limit is not None:
            means[t] = np.clip(means[t], -mean_limit, mean_limit)
        u = means[t] if rng is None else means[t] + policy.noise(t, rng)
        states[t + 1] = sim.step(u)
        actions[t] = sim.applied_torque  # what the motors got (clamped at max torque)
        failure = failure or sim.failure
        if after_step is not None:
            after_step(t + 1, states[t], states[t + 1])
    return RolloutData(states=states, actions=actions, failure=failure, means=means)


def sample(source: "SimulatorRolloutSource | BagRolloutSource", policy: TvlgPolicy, x0: FloatArray, steps: int,
           rng: np.random.Generator, i: int, n: int) -> tuple[RolloutData, dict[str, Any]]:
    """Noisy rollout i of an iteration's n, on the source's simulator or, with ``robots``, on a drawn
    robot of its own; with the bag metadata naming that robot."""
    if source.robots is None:
        return run_policy(source.sim, policy, x0, steps, rng, source.mean_limit), {}
    with source.robots.simulator(i, n) as sim:
        rollout = run_policy(sim, policy, x0, steps, rng, source.mean_limit)
    draw = source.robots.last
    return rollout, {"robot_draw": {"joint_damping": list(draw.joint_damping), "torque_scale": draw.torque_scale}}


class SimulatorRolloutSource:
    """Rollouts straight from the simulator, kept in memory; ``mean_limit`` as in :func:`run_policy`;
    ``robots``: each noisy sample on a drawn robot (the noise-free evaluation stays on ``sim``)."""

    def __init__(self, sim: Simulator, mean_limit: float | None = None, robots: SampleRobots | None = None) -> None:
        self.sim = sim
        self.mean_limit = mean_limit
        self.robots = robots

    def collect(self, policy, x0, n, steps, rng, tag="") -> RolloutBatch:
        return RolloutBatch([sample(self, policy, x0, steps, rng, i, n)[0] for i in range(n)])

    def evaluate(self, policy: TvlgPolicy, x0: FloatArray, steps: int) -> RolloutData:
        return run_policy(self.sim, policy, x0, steps, None)


class BagRolloutSource:
    """Simulate, write each rollout as a rosbag2 bag under ``root/<tag>/rollout_<i>``, read back.

    With ``workers >= 1`` the bags are written and read back in worker processes while the
    simulator runs the next rollout (bag I/O is pure Python and as slow as the simulation); the
    fit still sees only what was read from the bags.
    """

    def __init__(
        self, sim: Simulator, root: str | Path, min_valid: int = 2, msg_dir: str | Path | None = None, workers: int = 0,
        mean_limit: float | None = None, robots: SampleRobots | None = None,
    ) -> None:
        from hopper_common.bag import rollout as bag  # imported here: the core modules stay free of bag I/O

        self._bag = bag
        self.sim = sim
        self.mean_limit = mean_limit
        self.robots = robots
        self.root = Path(root)
        self.min_valid = min_valid
        self.msg_dir = msg_dir
        self._pool = None
        if workers > 0:
            from hopper_learning.workers import process_pool

            self._pool = process_pool(workers, ["hopper_common.bag.rollout", "hopper_learning.loop.sample_sources"])

    def close(self, wait: bool = True) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=wait)
            self._pool = None

    def __del__(self) -> None:
        self.close(wait=False)

    def write(self, rollout: RolloutData, policy: TvlgPolicy, path: Path, metadata: dict) -> Path:
        return _write_bag(path, rollout, _policy_terms(policy, rollout), metadata, self.msg_dir)

    def read(self, path: Path) -> RolloutData:
        return _read_bag(path)

    def evaluate(self, policy: TvlgPolicy, x0: FloatArray, steps: int) -> RolloutData:
        return run_policy(self.sim, policy, x0, steps, None)

    def collect(self, policy, x0, n, steps, rng, tag="") -> RolloutBatch:
        folder = self.root / tag
        folder.mkdir(parents=True, exist_ok=True)
        if self._pool is None:
            paths = []
            for i in range(n):
                rollout, drawn = sample(self, policy, x0, steps, rng, i, n)
                meta = {"tag": tag, "index": i, "failure": rollout.failure or "", "policy": f"tvlg:{tag}", **drawn}
                paths.append(self.write(rollout, policy, folder / f"rollout_{i}", meta))
            return self.read_batch(paths, expected_steps=steps)
        futures = []
        for i in range(n):
            rollout, drawn = sample(self, policy, x0, steps, rng, i, n)
            meta = {"tag": tag, "index": i, "failure": rollout.failure or "", "policy": f"tvlg:{tag}", **drawn}
            futures.append((folder / f"rollout_{i}", self._pool.submit(
                _write_then_read, folder / f"rollout_{i}", rollout, _policy_terms(policy, rollout), meta, self.msg_dir)))
        results = []
        for path, future in futures:
            try:
                results.append((path, future.result()))
            except self._bag.BagError as err:  # writing failed: reported like an unreadable bag
                results.append((path, err))
        return self._check(results, steps)

    def read_batch(self, paths: Sequence[Path], expected_steps: int) -> RolloutBatch:
        """Read bags, rejecting (with a message naming the bag) those unusable for the fit."""
        results: list[tuple[Path, RolloutData | Exception]] = []
        for path in paths:
            try:
                results.append((Path(path), self.read(Path(path))))
            except (self._bag.BagError, OSError, ValueError) as err:
                results.append((Path(path), err))
        return self._check(results, expected_steps)

    def _check(self, results: Sequence[tuple[Path, RolloutData | Exception]], expected_steps: int) -> RolloutBatch:
        return checked_batch(results, expected_steps, self.min_valid)


def checked_batch(results: Sequence[tuple[Path, RolloutData | Exception]], expected_steps: int,
                  min_valid: int) -> RolloutBatch:
    """The usable rollouts of ``results`` (an exception: the bag could not be read or the run did not
    happen); each other one is rejected with a message naming its bag; RuntimeError below ``min_valid``."""
    good, rejected = [], []
    for path, rollout in results:
        if isinstance(rollout, Exception):
            rejected.append(f"rejected bag {path}: {rollout}")
            continue
        problem = rollout_problem(rollout, expected_steps)
        if problem:
            rejected.append(f"rejected bag {path}: {problem}")
            continue
        good.append(rollout)
    for message in rejected:
        LOG.warning(message)
    if len(good) < min_valid:
        raise RuntimeError(
            f"only {len(good)} of {len(results)} rollout bags usable (need {min_valid}): " + "; ".join(rejected)
        )
    return RolloutBatch(good, rejected)


def _policy_terms(policy: TvlgPolicy, rollout: RolloutData) -> dict[str, FloatArray]:
    steps = rollout.actions.shape[0]
    terms = {"k": policy.k[:steps], "K": policy.K[:steps], "x_desired": policy.x_hat[:steps]}
    if rollout.means is not None:
        terms["u_mean"] = rollout.means
    return terms


def _write_bag(path: Path, rollout: RolloutData, terms: dict, metadata: dict, msg_dir) -> Path:
    from hopper_common.bag import rollout as bag

    steps = rollout.actions.shape[0]
    stamps = np.arange(steps + 1, dtype=np.int64) * int(round(CONTROL_PERIOD_S * 1e9))
    return bag.write_rollout_bag(
        path, rollout.states, rollout.actions, stamps, policy_terms=terms,
        policy_name=str(metadata.get("policy", "tvlg")), metadata=metadata, msg_dir=msg_dir,
    )


def read_rollout(path: str | Path) -> Any:
    """A rollout bag (``hopper_common.bag.rollout.Rollout``); a truncated bag is refused, never recovered."""
    from hopper_common.bag import rollout as bag

    return bag.read_rollout_bag(path, allow_recovery=False)


def _read_bag(path: Path) -> RolloutData:
    r = read_rollout(path)
    failure = r.metadata.get("failure") if isinstance(r.metadata, dict) else None
    return RolloutData(states=r.states, actions=r.commands, failure=failure or None, source=str(path), means=r.u_mean)


def _write_then_read(path: Path, rollout: RolloutData, terms: dict, metadata: dict, msg_dir) -> RolloutData | Exception:
    """Worker-process task; read errors come back as values so one bad bag does not stop the batch."""
    from hopper_common.bag import rollout as bag

    _write_bag(path, rollout, terms, metadata, msg_dir)
    try:
        return _read_bag(path)
    except (bag.BagError, OSError, ValueError) as err:
        return err


def rollout_problem(rollout: RolloutData, expected_steps: int) -> str:
    """Why a rollout cannot enter the dynamics fit, or '' if it can."""
    if rollout.actions.shape != (expected_steps, ACTION_DIM):
        return f"{rollout.actions.shape[0]} commands, expected {expected_steps}"
    if rollout.states.shape != (expected_steps + 1, STATE_DIM):
        return f"{rollout.states.shape[0]} states, expected {expected_steps + 1}"
    if not (np.all(np.isfinite(rollout.states)) and np.all(np.isfinite(rollout.actions))):
        return "non-finite states or commands"
    return ""
