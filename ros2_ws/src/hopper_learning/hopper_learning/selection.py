"""Keep the ensemble member that hops best: closed-loop validation in the simulator.

Distillation's regression loss does not measure what decides a hop (the strength and timing of
a 20-40 ms push-off), so nets with nearly equal held-out losses behave very differently in closed
loop (``ensemble.py``). Each candidate runs from the training start states (x0^1, x0^2: the states
the iLQR policies were optimised from) for ``duration_s`` under action noise Sigma = beta I, and the
candidate with the highest mean PHVS (``eq:policy_perf_metric``) is kept.

The validation rollouts are longer than the 1 s evaluation of ``fig:result_noise`` (so a net must
keep hopping, not only push off once) and draw their noise from a stream of their own
(:data:`VALIDATION_STREAM`), never the evaluation's: the evaluation rollouts stay unseen. All
candidates see the same noise draws (common random numbers), so the comparison is between nets,
not between noise samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from hopper_common.state import initial_state

# First key of every validation rollout's generator: evaluation rollouts key on (x0, beta, rollout)
# without it, so the two never share a noise stream.
VALIDATION_STREAM = 0x5E1EC7


@dataclass(frozen=True)
class SelectionConfig:
    """Validation rollouts per candidate: every x0 x beta, ``rollouts`` each (one for beta = 0)."""

    x0: tuple[int, ...] = (1, 2)
    betas: tuple[float, ...] = (0.0, 0.1)
    rollouts: int = 2
    duration_s: float = 3.0

    def __post_init__(self) -> None:
        if not self.x0 or any(i not in (1, 2) for i in self.x0):
            raise ValueError(f"selection.x0 must list initial states 1 and/or 2, got {list(self.x0)}")
        if not self.betas or any(not (math.isfinite(b) and b >= 0.0) for b in self.betas):
            raise ValueError(f"selection.betas must be non-negative numbers, got {list(self.betas)}")
        if self.rollouts < 1 or not self.duration_s > 0.0:
            raise ValueError(f"selection needs rollouts >= 1 and duration_s > 0, got {self.rollouts}, {self.duration_s}")


def validate(policies: Sequence[Any], config: SelectionConfig, seed: int, robot: str = "sim") -> list[dict[str, Any]]:
    """Per candidate: ``score`` (mean PHVS over its validation rollouts), hops, falls, per-cell PHVS."""
    from .evaluate import Scenario, rollout, rollout_rng, simulator_for

    sim = simulator_for(robot)
    reports = []
    for policy in policies:
        cells: dict[str, float] = {}
        phvs, hops, falls = [], [], 0
        for x0 in config.x0:
            for b, beta in enumerate(config.betas):
                scenario = Scenario(initial=tuple(initial_state(x0)), duration_s=config.duration_s, beta=beta)
                values = []
                for r in range(config.rollouts if beta > 0.0 else 1):
                    result = rollout(policy, scenario, rollout_rng(seed, VALIDATION_STREAM, x0, b, r), sim)
                    values.append(result.phvs)
                    hops.append(result.hops)
                    falls += bool(result.failure)
                cells[f"x0^{x0} beta {beta:g}"] = float(np.mean(values))
                phvs.extend(values)
        reports.append({"score": float(np.mean(phvs)), "hops_mean": float(np.mean(hops)), "falls": falls,
                        "phvs": cells})
    return reports


def best(reports: Sequence[dict[str, Any]]) -> int:
    """Index of the highest score (the first of equals)."""
    return int(np.argmax([r["score"] for r in reports]))
