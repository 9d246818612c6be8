"""A scripted crouch-and-extend hop: the reference motion for tests, demos and the GIF.

Not a learned policy: proportional joint control to a crouch (hip 1.4 rad, knee 2.8 rad) until the
hopper has landed and settled, then the knee is pushed straight at the full torque limit, then the
leg is folded back to the paper's landing pose of ``ell_land`` (``eq:cost_hopper_jump``: hip 1.3,
knee 2.3) for the flight. Proportional control alone is stable at 100 Hz because the joint damping
dominates the light leg's dynamics (rate kp/d, well below 2/dt for kp = 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hopper_common.robot import RobotParameters
from hopper_common.state import CONTACT, PHI_H, PHI_K

from .geometry import FloatArray
from .simulator import HopperSimulator


@dataclass
class ScriptedHop:
    """State machine crouch -> push -> fold, one torque per call."""

    robot: RobotParameters
    crouch: tuple[float, float] = (1.4, 2.8)
    landing_pose: tuple[float, float] = (1.3, 2.3)
    kp: float = 2.0
    settle_s: float = 0.4
    push_until_knee: float = 0.6  # stop pushing when the knee is this straight [rad]
    phase: str = "crouch"
    _grounded_s: float = 0.0

    def _pd(self, state: FloatArray, target: tuple[float, float]) -> FloatArray:
        error = np.array([target[0] - state[PHI_H], target[1] - state[PHI_K]])
        return np.clip(self.kp * error, -self.robot.max_torque, self.robot.max_torque)

    def __call__(self, state: FloatArray, dt: float) -> FloatArray:
        if self.phase == "crouch":
            self._grounded_s = self._grounded_s + dt if state[CONTACT] > 0.5 else 0.0
            if self._grounded_s >= self.settle_s:
                self.phase = "push"
        if self.phase == "push":
            if state[PHI_K] > self.push_until_knee and state[CONTACT] > 0.5:
                hip = self._pd(state, self.crouch)[0]
                return np.array([hip, -self.robot.max_torque])
            self.phase = "fold"
        if self.phase == "fold":
            return self._pd(state, self.landing_pose)
        return self._pd(state, self.crouch)


def run_scripted_hop(
    sim: HopperSimulator, duration_s: float = 1.5, initial_state: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Reset ``sim`` and run the scripted hop; returns states (T+1, 7) and actions (T, 2)."""
    steps = int(round(duration_s / 0.01))
    policy = ScriptedHop(sim.robot)
    states = np.empty((steps + 1, 7))
    actions = np.empty((steps, 2))
    states[0] = sim.reset(initial_state)
    for t in range(steps):
        actions[t] = policy(states[t], 0.01)
        states[t + 1] = sim.step(actions[t])
    return states, actions
