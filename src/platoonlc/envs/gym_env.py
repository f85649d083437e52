"""The Gymnasium environment ``platoonlc/PlatoonLaneChange-v0``: one agent decides the
platoon's coordination (who changes lanes, who facilitates, when) while the MPC planners
drive (:mod:`platoonlc.envs.core` has the decisions, the observation and the reward).

    import gymnasium as gym
    import platoonlc.envs  # registers the environment
    env = gym.make("platoonlc/PlatoonLaneChange-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(2)  # facilitator:1 from now on

Action: ``Discrete(2 + n)``: 0 wait, 1 passive, 1 + K facilitator:K. ``reset(seed=...)``
draws the scene with the environment's generator; ``options={"scene": i}`` picks one.
Deterministic: the same seed and actions give the same episode.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from platoonlc.config import Config
from platoonlc.envs.core import OBS_BOUND, CoordinationTask, RewardParams
from platoonlc.scenarios.scene import Scene


class PlatoonLaneChangeEnv(gym.Env):
    """See the module docstring; the arguments are :class:`CoordinationTask`'s."""

    metadata = {"render_modes": []}

    def __init__(self, scenes: list[Scene] | None = None, config: Config | None = None,
                 decision_period: float = 0.5, max_npcs: int = 8,
                 reward: RewardParams | None = None):
        self.task = CoordinationTask(scenes, config, decision_period, max_npcs, reward)
        self.action_space = spaces.Discrete(len(self.task.choices))
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (self.task.obs_size,),
                                            np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "scene" in options:
            index = int(options["scene"])
        else:
            index = int(self.np_random.integers(len(self.task.scenes)))
        obs = self.task.reset(index)
        return obs, self.task.info()

    def step(self, action):
        return self.task.step(int(action))
