"""DAgger for the distillation: the nets' own states, labelled by the iLQR policies they imitate.

The paper trains the networks on the iLQR policies' rollouts only (Section IV, "Training
procedure"). A time-independent net run in closed loop drifts off those states (its push-off comes
a little early or weak, the next hop starts elsewhere) and meets states that no label covers: the
compounding error of behaviour cloning that DAgger (Ross, Gordon and Bagnell, AISTATS 2011) removes
by asking the expert about the learner's own states, and that guided policy search removes by
training on the learner's state distribution (Levine and Koltun 2013).

Each round runs every member of the ensemble from the start state of every teacher found in the
data (:func:`label_alignment.teacher_terms`: the rollouts of one time-indexed policy share its
terms), for the teacher's horizon, noise-free and under action noise Sigma = beta I. Each visited
state x_t gets the teacher's terms of its clock step t, (k_t, K_t, x_hat_t), exactly the label a
teacher rollout's state of step t has; the training set's phase alignment (``align_labels``) then
relabels it from the nearest nominal step, as it does every other state. A rollout is kept up to
its first failed state (a collapsed leg has no meaningful teacher label). The rollouts draw their
noise from a stream of their own (:data:`DAGGER_STREAM`), never the selection's or the evaluation's.

Ours, not the paper's: ``dagger.rounds: 0`` in ``config/train.yaml`` is the paper's recipe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from hopper_common.state import CONTROL_PERIOD_S
from hopper_learning.distill.data import DistillDataset
from hopper_learning.distill.label_alignment import TeacherTerms

# First key of every DAgger rollout's generator (selection.VALIDATION_STREAM and the evaluation's
# (x0, beta, rollout) keys differ from it).
DAGGER_STREAM = 0xDA6


@dataclass(frozen=True)
class DaggerConfig:
    """``rounds`` rounds, each followed by ``batches_per_round`` of the schedule's batches on the grown set."""

    rounds: int = 0  # 0: off (the paper)
    batches_per_round: int = 4000  # taken from the end of the net's batches, so the total stays the same
    betas: tuple[float, ...] = (0.0, 0.1)  # action noise Sigma = beta I of the members' rollouts
    rollouts: int = 2  # per teacher and noisy beta (beta 0 is deterministic: one rollout)

    def __post_init__(self) -> None:
        object.__setattr__(self, "betas", tuple(float(b) for b in self.betas))
        for name in ("rounds", "batches_per_round", "rollouts"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise ValueError(f"dagger.{name} must be a whole number >= 0, got {value!r}")
        if self.rounds and (self.batches_per_round == 0 or self.rollouts == 0 or not self.betas):
            raise ValueError("dagger with rounds > 0 needs batches_per_round, rollouts and betas")
        if not all(math.isfinite(b) and b >= 0.0 for b in self.betas):
            raise ValueError(f"dagger.betas must be non-negative variances, got {list(self.betas)}")

    def round_starts(self, batches: int) -> list[int]:
        """The batch numbers after which a round runs (empty when off); ValueError if they do not fit."""
        if not self.rounds:
            return []
        first = batches - self.rounds * self.batches_per_round
        if first < 1:
            raise ValueError(f"dagger: {self.rounds} rounds x {self.batches_per_round} batches do not fit in {batches} "
                             "batches (the rounds take their batches from the schedule's)")
        return [first + r * self.batches_per_round for r in range(self.rounds)]


def member_rollouts(policies: Sequence[Any], teachers: Sequence[TeacherTerms], config: DaggerConfig, seed: int,
                    round_index: int, robot: str = "sim") -> DistillDataset:
    """Every member's rollouts from every teacher's start, labelled with the teacher's clock-step terms."""
    from hopper_learning.evaluation import Scenario, rollout, rollout_rng, simulator_for

    if not teachers:
        raise ValueError("dagger: the data set has no teacher rollouts to take labels from")
    sim = simulator_for(robot)
    parts: dict[str, list[np.ndarray]] = {n: [] for n in ("states", "k", "K", "x_hat", "rollout")}
    sources: list[str] = []
    levels: list[float] = []
    for m, policy in enumerate(policies):
        for j, teacher in enumerate(teachers):
            horizon = len(teacher.k)
            for b, beta in enumerate(config.betas):
                scenario = Scenario(initial=tuple(teacher.start), duration_s=horizon * CONTROL_PERIOD_S, beta=beta)
                for r in range(config.rollouts if beta > 0.0 else 1):
                    result = rollout(policy, scenario, rollout_rng(seed, DAGGER_STREAM, round_index, m, j, b, r), sim)
                    steps = len(result.actions) if result.failure_step is None else min(result.failure_step,
                                                                                         len(result.actions))
                    if steps == 0:
                        continue
                    parts["states"].append(result.states[:steps])
                    parts["k"].append(teacher.k[:steps])
                    parts["K"].append(teacher.K[:steps])
                    parts["x_hat"].append(teacher.x_hat[:steps])
                    parts["rollout"].append(np.full(steps, len(sources), dtype=np.int64))
                    sources.append(f"dagger round {round_index} member {m} teacher {j} beta {beta:g} rollout {r}")
                    levels.append(beta)
    if not sources:
        raise ValueError(f"dagger round {round_index}: every member rollout failed at its first state")
    arrays = {n: np.concatenate(v) for n, v in parts.items()}
    g = arrays["k"] + np.einsum("nij,nj->ni", arrays["K"], arrays["states"] - arrays["x_hat"])
    return DistillDataset(arrays["states"], g, arrays["k"], arrays["K"], arrays["x_hat"], arrays["rollout"],
                          tuple(sources), (), tuple(levels))
