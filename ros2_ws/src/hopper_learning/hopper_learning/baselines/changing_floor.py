"""PPO's training episodes on a floor re-drawn at every apex (``ppo.yaml`` ``terrain``; off: the paper's flat floor).

The paper trains PPO on flat ground and reports that it survives the marathon (table:res_marathon,
10.0 s at 15 deg in every height row). Ours, trained the same way, hops far higher than every other
policy and lasts 1-8 s there (docs/learning.md, "The PPO baseline"). This option is the paper's own remedy for a policy that
has not seen a changed floor, and a departure from its comparison: each episode starts on the flat
floor and, at every apex, gets a new floor height ~ U[-max, max] (a fraction of the leg length) and
slope ~ U[-max slope, max slope], re-drawn while it would touch the robot: the marathon's rule
(:func:`hopper_learning.evaluation.resample_terrain`), on the floors' own generator stream.

The policy still observes only the 7-D state, as every other policy does: it is not told the floor.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from hopper_common.metrics import is_apex
from hopper_learning.evaluation import GroundRange, resample_terrain

FLOOR_STREAM = 0xF100  # generator key of the training floors


class ChangingFloor(gym.Wrapper):
    """A :class:`hopper_sim.env.HopperEnv` whose floor changes at every apex (module doc)."""

    def __init__(self, env: gym.Env, ground: GroundRange, seed: int) -> None:
        super().__init__(env)
        sim = env.unwrapped.sim
        self._sim = sim
        self._spec = ground.resampling(sim.robot.leg_length)
        self._rng = np.random.default_rng([int(seed), FLOOR_STREAM])
        self._previous = np.zeros(0)  # the last state seen; reset() sets it before any step

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), FLOOR_STREAM])
        options = {"terrain": (0.0, 0.0), **(options or {})}  # every episode starts on the flat floor
        obs, info = self.env.reset(seed=seed, options=options)
        self._previous = np.array(obs, dtype=float)
        return obs, info

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = self.env.step(action)
        current = np.asarray(obs, dtype=float)
        if not (terminated or truncated) and is_apex(self._previous, current):
            floor, _ = resample_terrain(self._rng, current, self._spec, self._sim.robot, self._sim.config.geometry)
            if floor is not None:
                self._sim.set_terrain(floor.floor_height, floor.slope)
        self._previous = current
        return obs, reward, terminated, truncated, info
