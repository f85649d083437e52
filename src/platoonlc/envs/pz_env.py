"""The PettingZoo ``ParallelEnv`` of the coordination: one agent per CAV (``cav_1`` ...).

Each agent chooses every decision period between waiting (0) and asking to change lanes
now (1). While nobody has committed: if every CAV asks, the platoon commits to
``passive`` (all at once, when it can); if exactly one CAV K asks, to ``facilitator:K``
(it changes first and opens the gap); otherwise everyone waits. The observation of each
agent is the shared one of :mod:`platoonlc.envs.core` followed by its one-hot CAV index;
the reward is the team's, the same for all.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from platoonlc.config import Config
from platoonlc.envs.core import OBS_BOUND, CoordinationTask, RewardParams
from platoonlc.scenarios.scene import Scene


class PlatoonParallelEnv(ParallelEnv):
    """See the module docstring; the arguments are :class:`CoordinationTask`'s."""

    metadata = {"name": "platoonlc_coordination_v0", "render_modes": []}

    def __init__(self, scenes: list[Scene] | None = None, config: Config | None = None,
                 decision_period: float = 0.5, max_npcs: int = 8,
                 reward: RewardParams | None = None):
        self.task = CoordinationTask(scenes, config, decision_period, max_npcs, reward)
        self.possible_agents = [f"cav_{k}" for k in range(1, self.task.n_cavs + 1)]
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        # one space object per agent, the same object at every call
        size = self.task.obs_size + self.task.n_cavs
        self._obs_spaces = {a: spaces.Box(-OBS_BOUND, OBS_BOUND, (size,), np.float32)
                            for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(2) for a in self.possible_agents}

    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    def _observations(self, shared: np.ndarray) -> dict:
        out = {}
        for k, name in enumerate(self.possible_agents):
            me = np.zeros(self.task.n_cavs, np.float32)
            me[k] = 1.0
            out[name] = np.concatenate((shared, me))
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        index = int(options["scene"]) if options and "scene" in options else int(
            self._rng.integers(len(self.task.scenes)))
        self.agents = list(self.possible_agents)
        shared = self.task.reset(index)
        info = self.task.info()
        return self._observations(shared), {a: dict(info) for a in self.agents}

    def step(self, actions: dict):
        asks = [k for k, name in enumerate(self.possible_agents, start=1)
                if int(actions.get(name, 0)) == 1]
        if len(asks) == self.task.n_cavs:
            choice = 1  # passive
        elif len(asks) == 1:
            choice = 1 + asks[0]  # facilitator:K
        else:
            choice = 0
        shared, reward, term, trunc, info = self.task.step(choice)
        obs = self._observations(shared)
        agents = list(self.agents)
        if term or trunc:
            self.agents = []
        return (obs, {a: reward for a in agents}, {a: term for a in agents},
                {a: trunc for a in agents}, {a: dict(info) for a in agents})
