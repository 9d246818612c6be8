"""Dynamics randomisation of the distillation rollouts (ours, not the paper's; off by default).

The real robot's joint damping and its motors' torque-constant error are unknown to the learning
side (``hopper_common.robot.REAL.damping_source``). Dynamics randomisation (Peng et al. 2018, "Sim-to-Real
Transfer of Robotic Control with Dynamics Randomization") trains one policy over draws from the
plausible ranges instead of on one guess: here each noisy teacher rollout of the data set is
recorded on a robot whose hip and knee damping (each drawn on its own, uniformly) and torque scale
(uniformly) come from :class:`DynamicsRange`, so the net, which sees only the 7-D state, learns
from all of them. The teachers are optimised on the nominal robot; they run, and label their own
states, on the drawn one. The optimiser's own samples can be drawn the same way
(``optimize: {simulator: {domain: ...}}``, :class:`SampleRobots`): the paper's loop fits its dynamics
from whatever robot its rollouts ran on, so a teacher whose samples span the range is optimised for
the spread of robots rather than for one guess.

A rollout's draw comes from ``default_rng([*noise keys, DOMAIN_STREAM])`` only: the same whichever
worker records it, and the rollout's action noise is the one it has without randomisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from hopper_common.robot import RobotParameters

DOMAIN_STREAM = 0xD0A1  # generator key of the dynamics draws


@dataclass(frozen=True)
class RobotDraw:
    """One rollout's robot: its true (hip, knee) damping [N m s/rad] and torque scale."""

    joint_damping: tuple[float, float]
    torque_scale: float

    def simulator(self, nominal: RobotParameters, **settings: Any) -> Any:
        """A new simulator of ``nominal`` with this draw's damping and torque scale (the caller closes it);
        ``settings``: make_simulator's other keywords."""
        from hopper_learning.simulator import make_simulator

        return make_simulator(robot=replace(nominal, joint_damping=self.joint_damping), torque_scale=self.torque_scale,
                              **settings)


def _bounds(values: Sequence[float] | None, name: str, low: float, high: float) -> None:
    if values is None:
        return
    if len(values) != 2 or not all(math.isfinite(v) for v in values) or not (low <= values[0] <= values[1] <= high):
        raise ValueError(f"domain.{name} must be [low, high] with {low:g} <= low <= high <= {high:g}, got {list(values)}")


@dataclass(frozen=True)
class DynamicsRange:
    """The ranges the rollouts' robots are drawn from; None: that parameter stays the robot's own."""

    joint_damping: tuple[float, ...] | None = None  # [low, high] N m s/rad, hip and knee drawn independently
    torque_scale: tuple[float, ...] | None = None  # [low, high], the motors' true k_t over the assumed one

    def __post_init__(self) -> None:
        _bounds(self.joint_damping, "joint_damping", 0.0, 1.0)
        _bounds(self.torque_scale, "torque_scale", 0.5, 2.0)
        if self.joint_damping is None and self.torque_scale is None:
            raise ValueError("domain: give joint_damping and/or torque_scale ranges (or domain: null for none)")

    def draw(self, keys: Sequence[int], base: RobotParameters, stratum: tuple[int, int] | None = None) -> RobotDraw:
        """The robot of the rollout whose noise keys are ``keys`` (deterministic in them).

        ``stratum=(i, n)`` draws each joint's damping within the i-th of n equal slices of its range
        (stratified sampling), so that n rollouts drawn together span the whole range.
        """
        rng = np.random.default_rng([*keys, DOMAIN_STREAM])
        damping = base.joint_damping
        if self.joint_damping is not None:
            low, high = self.joint_damping
            if stratum is None:
                damping = tuple(float(v) for v in rng.uniform(low, high, size=2))
            else:
                i, n = stratum
                damping = tuple(float(v) for v in low + (high - low) * (i + rng.uniform(size=2)) / n)
        scale = 1.0
        if self.torque_scale is not None:
            scale = float(rng.uniform(*self.torque_scale))
        return RobotDraw((float(damping[0]), float(damping[1])), scale)


class SampleRobots:
    """The robots an optimisation's noisy samples run on, one simulator per rollout.

    The j-th call, for rollout i of n (``simulator(i, n)``), runs on ``domain.draw([*keys, j], nominal,
    stratum=(i, n))``: a run's draws are fixed by its keys (its seed and start), and each iteration's n samples span the
    damping range. A drawn robot is met once, so its simulator is made for the rollout and closed after
    (about 50 ms). ``settings`` are the simulator's other settings (``make_simulator``'s keywords).
    """

    def __init__(self, domain: DynamicsRange, nominal: RobotParameters, keys: Sequence[int], **settings: Any) -> None:
        self.domain = domain
        self.nominal = nominal
        self.keys = tuple(int(k) for k in keys)
        self.settings = settings
        self.calls = 0
        self.last: RobotDraw | None = None

    def simulator(self, i: int, n: int) -> Any:
        """A new simulator of rollout i of n's drawn robot (the caller closes it); ``last`` names the robot."""
        self.last = self.domain.draw([*self.keys, self.calls], self.nominal, stratum=(i, n))
        self.calls += 1
        return self.last.simulator(self.nominal, **self.settings)
