"""The paper's iteration on the robot: rollouts on a live ROS graph, learning from their bags only.

:class:`GraphRolloutSource` is a :class:`hopper_learning.loop.sample_sources.RolloutSource` for
:func:`hopper_learning.loop.optimize.optimize`: each iteration it writes the current time-varying
linear-Gaussian policy (``eq:ilqr_policy``) as a ``tvlg`` policy file, serves it to ``policy_node``
with the policy's own exploration noise (``beta`` = Sigma_t = sigma I), runs every sample from x0
on the robot (:mod:`hopper_learning.graph_run`: ``driver_node`` and the CAN-level emulated
robot, fresh per run, which is the emulator's reset), records each as a bag with
``/hopper/state``, ``/hopper/command`` and ``/hopper/policy_output``, and hands the loop what it reads
back from those bags: the states the driver reported and the torques policy_node commanded. The
dynamics fit (``eq:dynamics``, GMM prior, ridge) and the iLQR update see nothing else; the
noise-free evaluation of each ``eval_every`` iteration is one more run on the robot.

A run's failure (the horizon rule's "the leg collapsed") is judged from the reported states, as
on hardware, by :class:`hopper_learning.evaluation.FailureJudge`.

:func:`next_policy_from_bags` is the same update as one offline step: given bags recorded anywhere
(``ros2 bag record`` on a robot: they need ``/hopper/state``, ``/hopper/command`` and, to be cut
into runs, ``/hopper/policy_output``) and the policy file that produced them, it writes the next
policy. The loop's state travels in the policy's metadata (horizon, eta, the trust region's
multiplier; provenance ``loop`` of a policy file); the GMM prior is refitted from the bags given (``prior_bags``: the earlier
iterations' bags, up to the prior's buffer).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hopper_common.policy.tvlg import TvlgPolicy
from hopper_common.state import ACTION_DIM, CONTROL_PERIOD_S
from hopper_learning.loop.sample_sources import RolloutBatch, RolloutData, checked_batch

LOG = logging.getLogger("hopper_learning.loop.on_robot")
POLICY_FILE = "policy.policy.safetensors"


def policy_noise_variance(policy: TvlgPolicy, steps: int) -> float:
    """beta of Sigma_t = beta I over the first ``steps`` steps: what policy_node's ``beta`` samples.

    ValueError for a covariance policy_node cannot reproduce (not isotropic, or changing in time).
    """
    sigma = np.asarray(policy.sigma[:steps], dtype=float)
    beta = float(sigma[0, 0, 0])
    if not np.allclose(sigma, beta * np.eye(ACTION_DIM), rtol=1e-9, atol=1e-12):
        raise ValueError("policy_node samples Sigma = beta I: this policy's Sigma_t is not one constant beta I "
                         f"over its first {steps} steps")
    return beta


def judge_failure(states: np.ndarray, robot: str) -> str | None:
    """The first failure of a run on flat ground, judged from its states (FailureJudge's rule)."""
    from hopper_common.robot import robot_parameters
    from hopper_learning.evaluation import FailureJudge, Scenario
    from hopper_sim.geometry import Terrain
    from hopper_sim.model import CollisionGeometry

    rule = FailureJudge(Scenario(duration_s=max(len(states) - 1, 1) * CONTROL_PERIOD_S), robot_parameters(robot),
                        CollisionGeometry())
    flat = Terrain(0.0, 0.0)
    for x in states:
        failure = rule(x, flat)
        if failure is not None:
            return failure
    return None


def rollout_from_bag(bag: Path, steps: int, robot: str, start_stamp_ns: int | None = None) -> RolloutData:
    """The first ``steps`` control steps of the run recorded in ``bag`` (BagError if it has fewer).

    ``start_stamp_ns``: the run must start at the state with this stamp (a graph run's first, 0),
    answered from there on; None: at the first answered state."""
    from hopper_controller.episode import episode_from_bag

    return _rollout(episode_from_bag(bag, start_stamp_ns=start_stamp_ns, duration_s=steps * CONTROL_PERIOD_S),
                    steps, robot)


def _rollout(episode: Any, steps: int, robot: str) -> RolloutData:
    """The first ``steps`` steps of an episode (fewer when it is shorter: the caller checks)."""
    for warning in episode.warnings:
        LOG.info("%s: %s", episode.path, warning)
    states = episode.states[: steps + 1]
    means = None if episode.u_mean is None else episode.u_mean[:steps]
    return RolloutData(states=states, actions=episode.commands[:steps], failure=judge_failure(states, robot),
                       source=str(episode.path), means=means)


class GraphRolloutSource:
    """Rollouts on the emulated robot over ROS, each a bag under ``root/<tag>/rollout_<i>``.

    ``node``/``probe`` come from :func:`hopper_learning.graph_run.ros_session`. Each run's
    policy-noise and emulator seeds are drawn from the loop's generator, so a run is reproducible.
    """

    def __init__(self, node: Any, probe: Any, root: str | Path, robot: str = "real", min_valid: int = 2,
                 start_timeout_s: float = 90.0) -> None:
        self.node, self.probe = node, probe
        self.root = Path(root)
        self.robot = robot
        self.min_valid = min_valid
        self.start_timeout_s = start_timeout_s
        self.runs = 0  # rollouts run on the robot (samples and evaluations)
        self.robot_time_s = 0.0

    def _policy_file(self, policy: TvlgPolicy, folder: Path) -> Path:
        from hopper_common.policy.file import make_provenance, save_policy

        folder.mkdir(parents=True, exist_ok=True)
        return save_policy(folder / POLICY_FILE, policy,
                           make_provenance(None, (), producer="hopper_learning.loop.on_robot", loop=dict(policy.metadata)))

    def _run(self, policy_file: Path, folder: Path, x0: np.ndarray, steps: int, beta: float, seed: int) -> RolloutData:
        from hopper_learning.graph_run import GraphRun, run_on_graph

        bag = run_on_graph(self.node, self.probe, GraphRun(
            policy_file=policy_file, policy_kind="tvlg", steps=steps, folder=folder, robot=self.robot,
            emulator_seed=seed, beta=beta, policy_seed=seed, initial_state=tuple(float(v) for v in x0[:6]),
            start_timeout_s=self.start_timeout_s))
        self.runs += 1
        self.robot_time_s += steps * CONTROL_PERIOD_S
        rollout = rollout_from_bag(bag, steps, self.robot, start_stamp_ns=0)  # from x0, the run's first state
        return rollout

    def collect(self, policy: TvlgPolicy, x0: np.ndarray, n: int, steps: int, rng: np.random.Generator,
                tag: str = "") -> RolloutBatch:
        from hopper_common.bag.read import BagError
        from hopper_learning.graph_run import OperatorStopped

        folder = self.root / tag
        policy_file = self._policy_file(policy, folder)
        beta = policy_noise_variance(policy, steps)
        results: list[tuple[Path, RolloutData | Exception]] = []
        for i in range(n):
            seed = int(rng.integers(2**31 - 1))
            run_folder = folder / f"rollout_{i}"
            try:
                results.append((run_folder / "bag", self._run(policy_file, run_folder, x0, steps, beta, seed)))
            except OperatorStopped:
                raise
            except (BagError, RuntimeError, OSError) as err:  # a run that did not happen or left no usable bag
                results.append((run_folder / "bag", err))
        return checked_batch(results, steps, self.min_valid)

    def evaluate(self, policy: TvlgPolicy, x0: np.ndarray, steps: int) -> RolloutData:
        """One noise-free run of the mean policy on the robot (a bag under ``root/eval_<n>``)."""
        folder = self.root / f"eval_{self.runs:05d}"
        return self._run(self._policy_file(policy, folder), folder, x0, steps, 0.0, 0)


class RobotRolloutSource(GraphRolloutSource):
    """Rollouts on the robot itself: its running driver_node, the operator's reset before each run.

    Each run (``graph_rollout.run_on_robot``) has the driver hold x0's joint angles (its
    ``hold_angles``, checked against x0 here), asks ``confirm`` once the operator has brought the base
    to x0's height, releases and starts policy_node and records; the run is cut from the first state
    policy_node answered running (its policy's step 0).
    """

    def __init__(self, node: Any, probe: Any, root: str | Path, x0: np.ndarray, confirm: Any, robot: str = "real",
                 min_valid: int = 2, start_timeout_s: float = 90.0) -> None:
        from hopper_common.state import PHI_H, PHI_K
        from hopper_learning.graph_run import driver_hold_angles

        super().__init__(node, probe, root, robot, min_valid, start_timeout_s)
        self.confirm = confirm
        held = driver_hold_angles(node, start_timeout_s)
        wanted = (float(x0[PHI_H]), float(x0[PHI_K]))
        self.hold_angles = wanted
        if not np.allclose(held, wanted, rtol=0.0, atol=1e-6):
            raise RuntimeError(f"driver_node holds hip {held[0]:g}, knee {held[1]:g} rad between runs, the runs start at "
                               f"{wanted[0]:g}, {wanted[1]:g}: start it with -p hold_angles:=[{wanted[0]:g}, {wanted[1]:g}]")

    def _run(self, policy_file: Path, folder: Path, x0: np.ndarray, steps: int, beta: float, seed: int) -> RolloutData:
        from hopper_common.state import H
        from hopper_learning.graph_run import GraphRun, first_driven_stamp, run_on_robot

        bag, first = run_on_robot(self.node, self.probe, GraphRun(
            policy_file=policy_file, policy_kind="tvlg", steps=steps, folder=folder, robot=self.robot, beta=beta,
            policy_seed=seed, start_timeout_s=self.start_timeout_s), self.confirm, float(x0[H]), self.hold_angles)
        self.runs += 1
        self.robot_time_s += steps * CONTROL_PERIOD_S
        return rollout_from_bag(bag, steps, self.robot, start_stamp_ns=first_driven_stamp(bag, first))


# --------------------------------------------------------------------------------------------
# The offline step
# --------------------------------------------------------------------------------------------


def rollouts_from_bags(bags: Sequence[str | Path], steps: int | None, robot: str,
                       max_steps: int | None = None) -> list[RolloutData]:
    """Every run in ``bags`` (one per bag, each read once), cut to ``steps`` (None: the shortest
    run's length, at most ``max_steps``); BagError naming a run shorter than ``steps``."""
    from hopper_common.bag.read import BagError
    from hopper_controller.episode import episode_from_bag

    if not bags:
        raise ValueError("no bags given")
    episodes = [episode_from_bag(b) for b in bags]
    if steps is None:
        steps = min(e.num_steps for e in episodes)
        steps = steps if max_steps is None else min(steps, max_steps)
    short = [f"{e.path} ({e.num_steps})" for e in episodes if e.num_steps < steps]
    if short:
        raise BagError(f"runs shorter than the {steps} steps needed: {', '.join(short)}")
    return [_rollout(e, steps, robot) for e in episodes]


def next_policy_from_bags(policy: TvlgPolicy, bags: Sequence[str | Path], config: Any,
                          prior_bags: Sequence[str | Path] = ()) -> tuple[TvlgPolicy, dict[str, Any]]:
    """The iLQR update of ``policy`` from the runs in ``bags`` (it produced them): the policy and the metrics row.

    ``config`` is an :class:`hopper_learning.loop.optimize.OptimizeConfig` (x0, cost, fit, trust region).
    The loop's state comes from the policy's metadata (:func:`hopper_learning.loop.iteration.loop_metadata`);
    the runs are cut to the horizon the loop ran them for (``rollout_horizon``; else the shortest
    run, at most the policy's). The GMM prior is fitted on ``prior_bags`` (earlier iterations,
    oldest first, one update per folder) and then ``bags``. With the bags and policies of an
    in-process run this reproduces the run's next policy exactly (tested).
    """
    from hopper_learning.dynamics.linear_gaussian import shifted_transitions
    from hopper_learning.loop.iteration import iterate, loop_metadata, loop_state_from_metadata
    from hopper_learning.loop.optimize import gmm_prior, loop_settings

    robot = config.simulator.robot
    # The horizon the loop ran this policy's samples for; else the runs' (at most the policy's).
    horizon = int(policy.metadata["rollout_horizon"]) if "rollout_horizon" in policy.metadata else None
    rollouts = rollouts_from_bags(bags, horizon, robot, max_steps=policy.horizon)
    steps = rollouts[0].actions.shape[0]
    rng = np.random.default_rng(config.run.seed)
    prior = gmm_prior(config, rng)
    if config.dynamics.use_gmm_prior:
        for batch in _batches(prior_bags):  # one prior update per iteration, as the loop made them
            old = rollouts_from_bags(batch, None, robot)
            prior.update(shifted_transitions(np.stack([r.states for r in old]), np.stack([r.actions for r in old])))
    state = loop_state_from_metadata(policy, prior, rng)
    state.horizon = steps
    settings = loop_settings(config, samples=len(rollouts), learned_dynamics=True)
    iteration = int(policy.metadata.get("iteration", "0")) + 1
    step = iterate(state, settings, _GivenRollouts(rollouts), None, iteration, evaluate=False)
    new = state.policy
    new.metadata.update(loop_metadata(iteration, steps, state))
    return new, step.row


def _batches(bags: Sequence[str | Path]) -> list[list[Path]]:
    """Bags grouped by their folder (an iteration's), in the order given."""
    groups: dict[Path, list[Path]] = {}
    for b in bags:
        groups.setdefault(Path(b).parent, []).append(Path(b))
    return list(groups.values())


class _GivenRollouts:
    """A RolloutSource that answers with runs already recorded (the offline step)."""

    def __init__(self, rollouts: list[RolloutData]) -> None:
        self.rollouts = rollouts

    def collect(self, policy: TvlgPolicy, x0: np.ndarray, n: int, steps: int, rng: np.random.Generator,
                tag: str = "") -> RolloutBatch:
        return RolloutBatch(self.rollouts)

    def evaluate(self, policy: TvlgPolicy, x0: np.ndarray, steps: int) -> RolloutData:
        raise RuntimeError("the offline step has no robot to evaluate on")

