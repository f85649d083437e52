"""Reinforcement-learning environments: an agent decides the platoon's coordination while
the MPC planners drive. Importing this package registers the Gymnasium environment
``platoonlc/PlatoonLaneChange-v0`` (:mod:`.gym_env`); :mod:`.pz_env` has the PettingZoo
``ParallelEnv`` with one agent per CAV. Both need the ``rl`` extra
(``pip install 'platoonlc[rl]'``)."""

from __future__ import annotations

from platoonlc.envs.core import CoordinationTask, RewardParams

ENV_ID = "platoonlc/PlatoonLaneChange-v0"

try:
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point="platoonlc.envs.gym_env:PlatoonLaneChangeEnv")
except ImportError:  # the rl extra is not installed: the core still imports
    pass

__all__ = ["ENV_ID", "CoordinationTask", "RewardParams"]
