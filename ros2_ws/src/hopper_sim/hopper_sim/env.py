"""Gymnasium environment of the hopper, with the paper's PPO reward and termination as an option.

"Comparison with Proximal Policy Optimization": reward

    r_t = -(phi_h - 1.3)^2 - (phi_k - 2.3)^2 + max(0, h_dot)^2,

the first two terms zeroed while h_dot > 0.2 m/s; the episode terminates when the hip is less than
0.1 m above the floor or is truncated after T = 100 steps; at termination at step t the penalty
-(T - t) is added; resets alternate between x0^1 and x0^2. ``reward="phvs"`` instead rewards
max(0, h_dot)^2 (the PHVS metric, ``eq:policy_perf_metric``).

Both modes terminate on the simulator's first failure: the hip below 0.1 m (the paper's rule), or
the knee or the hip touching the floor. The simulator latches only its first failure, so a rule
"terminate on ``fall`` only" never fired after a knee graze: from x0^2 with +1.3 N m on the hip the
knee touches at step 21 and the hip then sinks to 0.049 m in an episode that runs all 100 steps.
PPO trained that way learnt to land on its knee (a failure for :mod:`hopper_learning.evaluation`).

Actions are clipped to +-``torque_limit``, by default the robot's nominal limit (90 % of the max
torque, :attr:`hopper_common.robot.RobotParameters.nominal_torque_limit`): the limit every other
policy's noise-free command obeys, so PPO does not hop on torque the nets may not use.

Registered as ``HopperRail-v0``: ``gymnasium.make("hopper_sim.env:HopperRail-v0")``.
"""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hopper_common.state import CONTACT, H_DOT, PHI_H, PHI_K, STATE_DIM, initial_state

from .geometry import FloatArray
from .simulator import HopperSimulator, SimConfig

ENV_ID = "HopperRail-v0"
RewardMode = Literal["ppo", "phvs"]

PPO_TARGET_HIP = 1.3
PPO_TARGET_KNEE = 2.3
PPO_POSE_TERMS_OFF_ABOVE_H_DOT = 0.2


def ppo_reward(state: FloatArray) -> float:
    """The PPO comparison's reward r_t for the state reached after a step."""
    up = max(0.0, float(state[H_DOT]))
    if state[H_DOT] > PPO_POSE_TERMS_OFF_ABOVE_H_DOT:
        return up**2
    return -((state[PHI_H] - PPO_TARGET_HIP) ** 2) - (state[PHI_K] - PPO_TARGET_KNEE) ** 2 + up**2


class HopperEnv(gym.Env[np.ndarray, np.ndarray]):
    """Observation: the 7-D state x (float64). Action: (hip, knee) torques in +-torque_limit.

    ``reset(options={"initial_state": 1 | 2 | array, "terrain": (floor_height, slope)})`` picks
    the start (default: x0^1, x0^2 alternating) and the floor (default flat at 0, kept across
    resets once set). ``reset(seed=s)`` reseeds the action noise and restarts the alternation.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(
        self,
        robot: str = "sim",
        reward: RewardMode = "ppo",
        horizon: int = 100,
        sim_config: SimConfig | None = None,
        torque_limit: float | None = None,
    ) -> None:
        if reward not in ("ppo", "phvs"):
            raise ValueError(f"reward must be 'ppo' or 'phvs', got {reward!r}")
        if not (isinstance(horizon, int) and horizon > 0):
            raise ValueError(f"horizon must be a positive int, got {horizon!r}")
        config = sim_config if sim_config is not None else SimConfig(robot=robot)
        self.sim = HopperSimulator(config)
        self.reward_mode: RewardMode = reward
        self.horizon = horizon
        robot = self.sim.robot
        limit = robot.nominal_torque_limit if torque_limit is None else float(torque_limit)
        if not (np.isfinite(limit) and 0.0 < limit <= robot.max_torque):
            raise ValueError(f"torque_limit must be in (0, {robot.max_torque}] N m, got {torque_limit!r}")
        self.torque_limit = limit
        self.action_space = spaces.Box(-np.float32(limit), np.float32(limit), shape=(2,), dtype=np.float32)
        low = np.full(STATE_DIM, -np.inf)
        high = np.full(STATE_DIM, np.inf)
        low[CONTACT], high[CONTACT] = 0.0, 1.0
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._resets = 0
        self._t = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:  # a seed restarts the whole episode sequence, alternation included
            self.sim.seed(seed)
            self._resets = 0
        options = dict(options or {})
        unknown = set(options) - {"initial_state", "terrain"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; known: initial_state, terrain")
        if "terrain" in options:
            height, slope = options["terrain"]
            self.sim.set_terrain(float(height), float(slope))
        start = options.get("initial_state")
        if start is None:
            start = 1 + self._resets % 2
        x0 = initial_state(start) if isinstance(start, (int, np.integer)) else np.asarray(start, dtype=float)
        self._resets += 1
        self._t = 0
        obs = self.sim.reset(x0)
        return obs, self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs = self.sim.step(np.clip(np.asarray(action, dtype=float), -self.torque_limit, self.torque_limit))
        self._t += 1
        terminated = self.sim.failure is not None
        reward = ppo_reward(obs) if self.reward_mode == "ppo" else max(0.0, float(obs[H_DOT])) ** 2
        if terminated:
            reward -= float(self.horizon - self._t)
        truncated = (not terminated) and self._t >= self.horizon
        return obs, float(reward), bool(terminated), bool(truncated), self._info()

    def _info(self) -> dict[str, Any]:
        return {
            "failure": self.sim.failure,
            "foot_force": self.sim.foot_force,
            "time": self.sim.time,
            "applied_torque": self.sim.applied_torque.copy(),
            "torque_clamped": self.sim.torque_clamped.copy(),
        }

    def close(self) -> None:
        self.sim.close()


def register() -> None:
    """Register ``HopperRail-v0`` once (importing this module does it)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="hopper_sim.env:HopperEnv")


register()
