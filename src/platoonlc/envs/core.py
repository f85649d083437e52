"""What the RL environments share: a run of the closed loop in which an agent decides the
coordination while the MPC planners drive (:class:`CoordinationTask`).

**Decisions.** Every ``decision_period`` seconds the agent chooses, until it has
committed, between waiting (every CAV keeps its lane and drives on) and committing to a
coordination from now on: ``passive`` (the whole platoon at once, when it can) or
``facilitator:K`` (CAV K changes lanes first and opens the gap for the others). Once
committed, the strategy runs the platoon to the end; later choices change nothing.

**Observation** (float32, SI units, relative to the platoon's centre, the mean s of the
CAVs): per CAV in platoon order (s - centre, e_y, v, mode: 0 LK, 1 LC, 2 GR); per NPC
slot, the ``max_npcs`` NPCs nearest to the centre in order of s (s - centre, e_y, v,
1; an empty slot is 0, 0, 0, 0); then the time over the run's duration, and 1 once the
agent has committed.

**Reward** (:class:`RewardParams`, each term a weight, 0 turns it off): per decision,
- ``time`` x the seconds passed while the platoon has not completed,
- ``delay`` x the NPCs' delay against free flow added [veh s],
- ``jerk`` x the CAVs' mean |jerk| over the period [m/s^3],
and once: + ``completion`` when the platoon completes, - ``collision`` x each new
colliding pair. An episode terminates when the platoon completes or a collision ends the
run, and is truncated at the run's duration.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from platoonlc.config import Config, preset_config
from platoonlc.coordination.strategies.agent import AgentStrategy
from platoonlc.scenarios.scene import Scene
from platoonlc.scenarios.synthetic import synthetic_scenes
from platoonlc.simulation.simulator import Simulation

#: Modes as the observation numbers them.
MODE_CODES = {"LK": 0.0, "LC": 1.0, "GR": 2.0}
#: Features per vehicle in the observation.
FEATURES = 4
#: The observation's bounds: wider than any position [m], speed [m/s] or code it holds.
OBS_BOUND = 1e4


@dataclass(frozen=True)
class RewardParams:
    """Weights of the reward (module docstring).

    Attributes:
        time: per second before completion [1/s] (a cost).
        completion: once, when the platoon completes [-].
        collision: per colliding pair [-] (a cost).
        delay: per vehicle-second of NPC delay [1/(veh s)] (a cost).
        jerk: per m/s^3 of the CAVs' mean |jerk| over a decision period [s^3/m] (a cost).
    """

    time: float = 0.05
    completion: float = 1.0
    collision: float = 5.0
    delay: float = 0.01
    jerk: float = 0.0


class CoordinationTask:
    """The closed loop of one scene at a time, with the agent's choices (module docstring).

    Args:
        scenes: the scenes an episode draws from (default: 20 synthetic scenes of seed 0).
        config: parameters (default: the default preset); a run ends at the platoon's
            completion (``simulation.stop_when_complete_s`` = 0 unless set).
        decision_period: seconds between decisions (a multiple of ``simulation.dt``).
        max_npcs: NPC slots in the observation.
        reward: the reward's weights (default: :class:`RewardParams`' own).
    """

    def __init__(self, scenes: list[Scene] | None = None, config: Config | None = None,
                 decision_period: float = 0.5, max_npcs: int = 8,
                 reward: RewardParams | None = None):
        cfg = config or preset_config()
        if cfg.simulation.stop_when_complete_s < 0:
            cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation,
                                                             stop_when_complete_s=0.0))
        self.cfg = cfg
        self.scenes = scenes if scenes is not None else synthetic_scenes(
            20, 0, n_cavs=cfg.coordination.n_cavs)
        if not self.scenes:
            raise ValueError("no scenes")
        sizes = {len(sc.cavs) for sc in self.scenes}
        if len(sizes) != 1:
            raise ValueError(f"the scenes have platoons of {sorted(sizes)} CAVs: one size")
        self.n_cavs = sizes.pop()
        steps = decision_period / cfg.simulation.dt
        if not decision_period > 0 or abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"decision_period must be a positive multiple of "
                             f"simulation.dt ({cfg.simulation.dt} s), got {decision_period!r}")
        self.steps_per_decision = int(round(steps))
        self.max_npcs = max_npcs
        self.reward_params = reward or RewardParams()
        #: the choices: 0 wait, 1 passive, 1 + K facilitator:K
        self.choices = ["wait", "passive"] + [f"facilitator:{k}"
                                              for k in range(1, self.n_cavs + 1)]
        self.obs_size = FEATURES * (self.n_cavs + max_npcs) + 2
        self.run: Simulation | None = None
        self.scene_index = -1

    # ---------------------------------------------------------------- episode
    def reset(self, scene_index: int) -> np.ndarray:
        self.scene_index = int(scene_index)
        self.run = Simulation(self.scenes[self.scene_index], AgentStrategy(), self.cfg)
        self._collisions = 0
        self._delay = 0.0
        self.committed: str | None = None
        return self.observation()

    def _live(self) -> Simulation:
        """The episode's run (reset() starts one)."""
        if self.run is None:
            raise RuntimeError("reset() first")
        return self.run

    @property
    def policy(self) -> AgentStrategy:
        policy = self._live().coord.policy
        assert isinstance(policy, AgentStrategy)  # the environment's runs are built with one
        return policy

    def step(self, choice: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        run, rp = self.run, self.reward_params
        if run is None:
            raise RuntimeError("reset() first")
        if not 0 <= int(choice) < len(self.choices):
            raise ValueError(f"choice {choice!r} is not in 0..{len(self.choices) - 1}")
        if self.committed is None and int(choice) > 0:
            self.committed = self.choices[int(choice)]
            self.policy.commit(run.coord, self.committed)
        t0, was_complete = run.t, self.complete
        n0 = len(run.cav_u)
        for _ in range(self.steps_per_decision):
            if run.done:
                break
            run.step()
        reward = 0.0
        if not was_complete:
            reward -= rp.time * (run.t - t0)
        delay = run.npc_delay - self._delay
        self._delay = run.npc_delay
        reward -= rp.delay * delay
        if rp.jerk:
            a = np.array(run.cav_u[max(n0 - 1, 0):])[:, :, 0]
            if a.shape[0] > 1:
                reward -= rp.jerk * float(np.mean(np.abs(np.diff(a, axis=0)))) / run.dt
        new = len(run.collided) - self._collisions
        self._collisions = len(run.collided)
        reward -= rp.collision * new
        if self.complete and not was_complete:
            reward += rp.completion
        collided = run.first_collision is not None
        terminated = self.complete or (collided and self.cfg.simulation.stop_at_collision)
        truncated = run.done and not terminated
        return self.observation(), float(reward), bool(terminated), bool(truncated), \
            self.info()

    @property
    def complete(self) -> bool:
        return all(a.completed_at is not None for a in self._live().coord.agents)

    def info(self) -> dict:
        run = self._live()
        done = [a.completed_at for a in run.coord.agents]
        return {"scene": run.scene.id, "t": round(run.t, 6), "committed": self.committed,
                "completed": self.complete,
                "completion_time_s": (max(c for c in done if c is not None)
                                      if self.complete else None),
                "collisions": len(run.collided)}

    # ------------------------------------------------------------ observation
    def observation(self) -> np.ndarray:
        run = self._live()
        st = run.state
        obs = np.zeros(self.obs_size, np.float32)
        cav_rows = run.cav_rows
        centre = float(np.mean(st.s[cav_rows]))
        k = 0
        for r in cav_rows:
            obs[k:k + FEATURES] = (st.s[r] - centre, st.e_y[r], st.v[r],
                                   MODE_CODES.get(str(st.modes[r]), 0.0))
            k += FEATURES
        npc = np.flatnonzero(~st.is_cav)
        near = npc[np.argsort(np.abs(st.s[npc] - centre), kind="stable")][:self.max_npcs]
        for r in near[np.argsort(st.s[near], kind="stable")]:
            obs[k:k + FEATURES] = (st.s[r] - centre, st.e_y[r], st.v[r], 1.0)
            k += FEATURES
        k = FEATURES * (self.n_cavs + self.max_npcs)
        obs[k] = run.t / self.cfg.simulation.duration
        obs[k + 1] = 0.0 if self.committed is None else 1.0
        return obs
