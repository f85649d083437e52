"""The closed loop: 20 Hz, two phases per step (every vehicle decides on the same snapshot,
then all move), collision detection on rectangular footprints, full logging.

:class:`Simulation` holds the loop; each part of a step is an object it calls, so that a
part is replaced without editing the loop: the fault injector
(:class:`~platoonlc.simulation.fault_injection.FaultInjector`: what the CAVs perceive, the
NPCs' hard braking), the coordinator (:class:`~platoonlc.coordination.coordinator.Coordinator`:
the CAVs' FSMs and planners), the emergency layer
(:class:`~platoonlc.simulation.safety.EmergencyLayer`), the traffic
(:class:`~platoonlc.traffic.model.TrafficModel`: idealised or human drivers, SUMO, NGSIM
replays), the log (:class:`~platoonlc.simulation.runlog.RunLog`), the vehicles' motion
(:class:`~platoonlc.models.plant.VehicleMotion`: the kinematic bicycle, the CAVs' tyre-model
plant) and the collisions (:class:`~platoonlc.simulation.collisions.CollisionMonitor`)."""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from platoonlc.config import Config, preset_config
from platoonlc.coordination.coordinator import Coordinator
from platoonlc.coordination.perception import Snapshot
from platoonlc.coordination.strategies import Strategy
from platoonlc.errors import ConfigError
from platoonlc.models.plant import Plant, VehicleMotion
from platoonlc.planning.mpc import Mode
from platoonlc.scenarios.recorded import require_tracks
from platoonlc.scenarios.scene import Scene
from platoonlc.simulation.collisions import CollisionMonitor
from platoonlc.simulation.comfort import comfort_stats
from platoonlc.simulation.fault_injection import FaultInjector
from platoonlc.simulation.metrics import RunSummary, summarise
from platoonlc.simulation.motion import motion_stats
from platoonlc.simulation.runlog import RunLog
from platoonlc.simulation.safety import EmergencyLayer
from platoonlc.traffic.human import HumanTraffic, draw_drivers, drivers_rng
from platoonlc.traffic.model import IdealisedTraffic, TrafficModel, TrafficScene
from platoonlc.traffic.replay import ReplayTraffic


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run.

    Attributes:
        summary: the run's metrics.
        log: one row per vehicle and step (columns
            :data:`~platoonlc.simulation.runlog.LOG_COLUMNS`, SI units).
        cav_inputs: the inputs the CAVs applied, shape (steps, n_cav, 2): a [m/s^2] and
            delta [rad] of CAV 1, 2, ... at each step.
        plans: {cav_index: (steps, N+1, 2)} the planned (s, e_y) [m] each CAV executed at
            each step (NaN where it had none), if the run recorded them, else None.
    """

    summary: RunSummary
    log: pd.DataFrame
    cav_inputs: np.ndarray
    plans: dict | None = None


@dataclass(frozen=True)
class VehicleStates(Snapshot):
    """Every vehicle at one instant (rows = vehicles, in the scene's order): the
    :class:`~platoonlc.coordination.perception.Snapshot` fields (state, last inputs, bodies,
    roles), and

    Attributes:
        t: time [s].
        ids: vehicle ids.
        modes: each CAV's planner mode (``LK``, ``LC``, ``GR``), "" for NPCs.
    """

    t: float
    ids: np.ndarray
    modes: np.ndarray


class Simulation:
    """One closed-loop run of ``strategy`` on ``scene``, step by step.

    ``step()`` advances one sampling time (every vehicle decides on the same snapshot,
    then all integrate; collisions are checked), :attr:`state` is every vehicle's state,
    :attr:`done` says whether the run has ended (its duration, its first collision with
    ``simulation.stop_at_collision``, or the platoon's completion with
    ``simulation.stop_when_complete_s``), :meth:`result` gives what :func:`simulate`
    returns, and :meth:`reset` starts the same run again. ``step(inputs)`` drives CAVs with
    a controller of the caller's in place of their planners: ``inputs`` maps a CAV index to
    its (a [m/s^2], delta [rad]) for this step; the planners still plan (their FSMs and V2V
    go on), the emergency layer still acts, and a CAV's plant applies what it is given.

    Args:
        scene: initial condition.
        strategy: a strategy name (docs/strategies.md: ``facilitator``, ``passive``, ...),
            or a :class:`~platoonlc.coordination.strategies.Strategy` object (each run,
            and each :meth:`reset`, gets a fresh copy of it: :attr:`coord` ``.policy``).
        cfg: parameters (default: the default preset, :func:`~platoonlc.config.preset_config`).
        recorder: called as ``recorder(mode, nlp_data)`` with every planner problem
            (``bench-solver`` replays them).
        record_plans: keep, per step and CAV, the plan it executed (``RunResult.plans``).
    """

    traffic: TrafficModel  #: the run's traffic (:func:`make_traffic`)

    def __init__(self, scene: Scene, strategy: str | Strategy, cfg: Config | None = None,
                 recorder: Callable | None = None, record_plans: bool = False):
        self.scene, self.strategy = scene, strategy
        self._strategy0 = None if isinstance(strategy, str) else copy.deepcopy(strategy)
        self._args = (cfg, recorder, record_plans)
        self.reset()

    def reset(self) -> None:
        """Back to the scene's initial state (the same run again: every generator anew)."""
        scene, strategy = self.scene, self.strategy
        cfg, recorder, record_plans = self._args
        previous: TrafficModel | None = getattr(self, "traffic", None)
        if previous is not None:
            previous.close()
        cfg = cfg or preset_config()
        cfg = dataclasses.replace(cfg, road=scene.road(cfg.road))  # the scene's target side
        self.cfg = cfg
        self.record_plans = record_plans
        sim = cfg.simulation
        self.rng = np.random.default_rng(sim.seed)
        road = cfg.road
        self.dt = sim.dt
        veh = list(scene.vehicles)
        self.veh = veh
        nv = len(veh)
        self.ids = np.array([v.id for v in veh])
        self.is_cav = np.array([v.role == "cav" for v in veh])
        self.cav_index = np.array([v.cav_index or 0 for v in veh])
        self.length = np.array([v.length for v in veh])
        self.width = np.array([v.width for v in veh])
        # One geometry per vehicle (VehicleSpec.axles): the simulator moves it, and a CAV's
        # planner plans it, with these axle distances.
        self.l_f, self.l_r = (np.array(col) for col in zip(*(v.axles for v in veh), strict=True))
        l_f, l_r, width, length = self.l_f, self.l_r, self.width, self.length
        home = np.array([road.tl_offset if v.lane == "TL" else 0.0 for v in veh])
        self.z = np.zeros((4, nv))
        self.z[0] = [v.s for v in veh]
        self.z[1] = home
        self.z[3] = [v.v for v in veh]
        self.u = np.zeros((2, nv))
        cav_index = self.cav_index
        self.cav_rows = [int(np.nonzero(cav_index == i)[0][0])
                         for i in range(1, cav_index.max() + 1)]
        cav_rows = self.cav_rows
        if self._strategy0 is not None:  # a Strategy object: a fresh one per run
            strategy = copy.deepcopy(self._strategy0)
            self.strategy = strategy
        name = strategy if isinstance(strategy, str) else strategy.name
        self.npc = ~self.is_cav
        # The parts the loop calls, in its order: the fault injector (what the CAVs
        # perceive, the NPCs' hard braking), the coordinator (the CAVs' planners), the
        # emergency layer, the traffic, the log, the vehicles' motion, the collisions.
        self.faults = FaultInjector(cfg.faults, sim.seed, scene.id, name, sim.duration,
                                    self.npc, self.is_cav)
        self.coord = Coordinator(strategy, cfg, cav_rows, scene.v_des,
                                 bodies=[(l_f[r], l_r[r], width[r], length[r])
                                         for r in cav_rows],
                                 fault_rng=self.faults.rng)
        if recorder is not None:
            for agent in self.coord.agents:
                agent.planner.recorder = recorder
        self.traffic = make_traffic(cfg, scene, TrafficScene(
            length=length, width=width, wheelbase=l_f + l_r, is_cav=self.is_cav, home=home,
            lanes=(0.0, road.tl_offset), lane_width=road.lane_width, v_des=scene.v_des),
            self.rng)
        self.n_steps = int(round(sim.duration / self.dt))
        self.rows = np.array(cav_rows)
        self.lanes = (0.0, road.tl_offset)  # the original and the target lane's centres [m]
        # The emergency layer also keeps the RSS rule of the planner's rows (safe_distance).
        rss_rule = ((cfg.planner.response_time, cfg.planner.rss_brake,
                     cfg.worst_case_brake(self.is_cav)) if cfg.planner.rss else None)
        self.safety = EmergencyLayer(cfg.aeb, self.rows, width, length, self.lanes,
                                     road.lane_width, road.tl_offset, cfg.vehicle.a_min,
                                     rss_rule)
        self.runlog = RunLog(cav_rows, width, length, self.coord.n, record_plans,
                             [a.index for a in self.coord.agents])
        # The CAVs' plant (plant.model): the single-track model with tyres and actuator lag,
        # or the planner's own kinematic bicycle (plant = None).
        plant = (Plant(cfg.plant, [(l_f[r], l_r[r]) for r in cav_rows],
                       self.z[:, cav_rows], self.u[0, cav_rows])
                 if cfg.plant.model == "single_track" else None)
        self.motion = VehicleMotion(l_f, l_r, cav_rows, plant, road.curvature)
        self.collisions = CollisionMonitor(self.ids, self.is_cav, length, width, self.lanes,
                                           road.lane_width, self.z)
        self.mode_names = np.array([""] * nv, dtype=object)
        self.npc_delay, self.npc_brake = 0.0, 0.0
        self.step_index = 0
        self.done = self.n_steps == 0
        self.wall_s = 0.0

    @property
    def collided(self) -> dict[tuple[int, int], float]:
        """{(id, id): time of first contact [s]} of every pair that collided so far."""
        return self.collisions.collided

    @property
    def first_collision(self) -> dict | None:
        """The first collision's record (:func:`collision_record`), or None."""
        return self.collisions.first

    @property
    def cav_u(self) -> list[np.ndarray]:
        """Per step so far, the CAVs' applied inputs (n_cav, 2) [m/s^2, rad]."""
        return self.runlog.cav_u

    @property
    def t(self) -> float:
        """The time of the next step [s]."""
        return self.step_index * self.dt

    @property
    def state(self) -> VehicleStates:
        """Every vehicle's state now."""
        z, u = self.z, self.u
        return VehicleStates(s=z[0].copy(), e_y=z[1].copy(), e_psi=z[2].copy(),
                             v=z[3].copy(), a=u[0].copy(), delta=u[1].copy(),
                             length=self.length, width=self.width, is_cav=self.is_cav,
                             cav_index=self.cav_index, t=self.t, ids=self.ids,
                             modes=self.mode_names.copy())

    def step(self, inputs: dict[int, tuple[float, float]] | None = None) -> None:
        """Advance one step (class docstring); ``inputs``: {cav_index: (a, delta)} in place
        of those CAVs' planned inputs."""
        if self.done:
            raise RuntimeError("the run has ended: reset() starts it again")
        wall0 = time.perf_counter()
        dt, z, u, coord, npc = self.dt, self.z, self.u, self.coord, self.npc
        step = self.step_index
        t = step * dt
        # Phase 1: every vehicle decides on the same snapshot (the CAVs on what they
        # perceive of it), the emergency layer over the CAVs' planners.
        snap, beyond = self._snapshot()
        u_new = np.zeros_like(u)
        u_new[:, self.cav_rows] = coord.step(self.faults.perceive(snap), step, t).T
        self._override(u_new, inputs or {})
        changing = np.array([a.mode is Mode.LC for a in coord.agents])
        aeb_on = self.safety.act(z, u, u_new, changing, beyond, dt)
        kap = self.cfg.road.kappa(z[0])
        a_npc, steer = self.traffic.decide(t, z, u, kap)
        self.faults.act(t, z, a_npc)
        u_new[0, npc], u_new[1, npc] = a_npc[npc], steer[npc]
        u_new[0] = np.maximum(u_new[0], -z[3] / dt)  # vehicles do not reverse
        u = u_new
        self._account(z, u)
        self.runlog.record(t, z, u, self.mode_names, aeb_on, coord.agents)
        # Phase 2: all move, then collisions are checked.
        direct = aeb_on | (u[0, self.cav_rows] < self.cfg.vehicle.a_min)
        z = self.motion.step(z, u, kap, dt, direct=direct)
        self.traffic.settle(t + dt, z)
        self.collisions.check(t + dt, z, self.traffic.replayed())
        self.z, self.u = z, u
        self.step_index = step + 1
        self.done = self._ended(t)
        if self.done:
            self.traffic.close()
        self.wall_s += time.perf_counter() - wall0

    def _snapshot(self) -> tuple[Snapshot, np.ndarray]:
        """(the snapshot every vehicle decides on, the rows of the CAVs that braked harder
        than their planner may last step: emergency braking, or its release; their planner
        resumes from the nearest input it may command itself)."""
        z, u, rows, a_min = self.z, self.u, self.rows, self.cfg.vehicle.a_min
        a_prev = u[0].copy()
        beyond = rows[a_prev[rows] < a_min] if self.cfg.aeb.enabled else rows[:0]
        a_prev[beyond] = a_min
        snap = Snapshot(s=z[0].copy(), e_y=z[1].copy(), e_psi=z[2].copy(), v=z[3].copy(),
                        a=a_prev, delta=u[1].copy(), length=self.length, width=self.width,
                        is_cav=self.is_cav, cav_index=self.cav_index)
        return snap, beyond

    def _override(self, u_new: np.ndarray, inputs: dict[int, tuple[float, float]]) -> None:
        """The caller's inputs in place of those CAVs' planned ones (``step(inputs)``)."""
        rows = self.cav_rows
        for k, (a_k, d_k) in inputs.items():
            if not 1 <= int(k) <= len(rows):
                raise ValueError(f"inputs: no CAV {k} (the CAVs are 1..{len(rows)})")
            u_new[0, rows[int(k) - 1]], u_new[1, rows[int(k) - 1]] = a_k, d_k

    def _account(self, z: np.ndarray, u: np.ndarray) -> None:
        """What the step costs the traffic (TrafficStats: delay against free flow, the
        hardest braking), and each CAV's mode of the step."""
        npc = self.npc
        if npc.any():
            self.npc_delay += self.dt * float(np.sum(np.maximum(
                1.0 - z[3, npc] / self.scene.v_des, 0.0)))
            self.npc_brake = max(self.npc_brake, -float(np.min(u[0, npc])))
        for a in self.coord.agents:
            self.mode_names[a.row] = a.mode.value
            a.mode_steps[a.mode] += 1

    def _ended(self, t: float) -> bool:
        """Whether the run ends after the step at ``t`` [s]: its duration, its first
        collision (simulation.stop_at_collision: bodies do not drive through each other),
        or simulation.stop_when_complete_s after the platoon's completion."""
        sim, agents = self.cfg.simulation, self.coord.agents
        done = [a.completed_at for a in agents if a.completed_at is not None]
        return (self.step_index >= self.n_steps
                or (self.first_collision is not None and sim.stop_at_collision)
                or (sim.stop_when_complete_s >= 0 and len(done) == len(agents)
                    and t >= max(done) + sim.stop_when_complete_s))

    def run(self, progress: Callable[[int, int], None] | None = None) -> RunResult:
        """Step to the run's end and return it (:meth:`result`); ``progress`` is called as
        ``progress(step, n_steps)`` after every step."""
        while not self.done:
            self.step()
            if progress:
                progress(self.step_index, self.n_steps)
        return self.result()

    def result(self) -> RunResult:
        """The run so far (at its end: what :func:`simulate` returns)."""
        cfg, sim, road = self.cfg, self.cfg.simulation, self.cfg.road
        cav_rows, runlog = self.cav_rows, self.runlog
        frame = runlog.frame(self.veh, self.ids, self.is_cav, self.cav_index, road)
        inputs = np.array(runlog.cav_u).reshape(-1, len(cav_rows), 2)
        comfort = comfort_stats(inputs[..., 0], inputs[..., 1],
                                np.array(runlog.cav_v).reshape(-1, len(cav_rows)),
                                (self.l_f + self.l_r)[cav_rows], self.dt,
                                sim.reversal_threshold, sim.steer_reversal_threshold,
                                sim.chatter_window)
        motion = motion_stats(frame, self.dt, road.tl_offset,
                              np.array(runlog.emergency).reshape(-1, len(cav_rows)))
        summary = summarise(
            scene=self.scene, strategy=self.coord.policy.name, cfg=cfg, coord=self.coord,
            gaps=runlog.gaps, is_cav=self.is_cav, collided=self.collided,
            steps=self.step_index, wall_s=self.wall_s, comfort=comfort,
            npc_delay_s=self.npc_delay, npc_max_brake=self.npc_brake,
            cav_at_fault=len(self.collisions.cav_at_fault), aeb_steps=self.safety.steps,
            first_collision=self.first_collision, motion=motion,
            traffic_log=self.traffic.report(self.ids),
            fault_log={"v2v_sent": self.coord.bus.sent, "v2v_lost": self.coord.bus.lost,
                       "hard_brakes": self.faults.record(self.ids)})
        return RunResult(summary=summary, log=frame, cav_inputs=inputs,
                         plans=runlog.executed_plans())


def simulate(scene: Scene, strategy: str, cfg: Config | None = None,
             progress: Callable[[int, int], None] | None = None,
             recorder: Callable | None = None, record_plans: bool = False) -> RunResult:
    """Run ``strategy`` on ``scene`` in closed loop to its end (:class:`Simulation`).

    Args:
        scene: initial condition.
        strategy: a strategy name (docs/strategies.md: ``facilitator``, ``passive``, ...).
        cfg: parameters (default: the default preset, :func:`~platoonlc.config.preset_config`).
        progress: called as ``progress(step, n_steps)`` after every step.
        recorder: called as ``recorder(mode, nlp_data)`` with every planner problem
            (``bench-solver`` replays them).
        record_plans: keep, per step and CAV, the plan it executed (``RunResult.plans``).
    """
    return Simulation(scene, strategy, cfg, recorder=recorder,
                      record_plans=record_plans).run(progress)


def make_traffic(cfg: Config, scene: Scene, ts: TrafficScene,
                 rng: np.random.Generator) -> TrafficModel:
    """The run's surrounding traffic (``traffic.model``): the paper's idealised EIDM
    drivers, with the run's generator ``rng`` for their acceleration noise, or human
    drivers drawn per (seed, scene), so that every strategy meets the same drivers, driven
    by the project's model or by SUMO."""
    sim = cfg.simulation
    if cfg.traffic.model == "eidm":
        model: TrafficModel = IdealisedTraffic(ts, cfg.eidm, sim.npc_max_brake,
                                               sim.npc_lateral_gain, sim.npc_heading_gain,
                                               sim.npc_accel_noise, rng)
    else:
        drivers = draw_drivers(cfg.eidm, scene.v_des, cfg.traffic, ts.is_cav,
                               drivers_rng(sim.seed, scene.id))
        if cfg.traffic.model == "sumo":
            from platoonlc.traffic.sumo import SumoTraffic

            if cfg.faults.hard_brake_events:
                raise ConfigError("traffic.model = 'sumo': hard-braking faults drive an NPC "
                                  "by the project's model, which SUMO's NPCs are not")
            return SumoTraffic(ts, np.array([v.s for v in scene.vehicles]),
                               np.array([v.v for v in scene.vehicles]), drivers, sim.dt,
                               sim.duration, sim.seed, cfg.traffic.sumo_car_following,
                               cfg.traffic.sumo_lc_duration, sim.npc_max_brake,
                               cfg.road.curvature, cfg.traffic.sumo_lane_change,
                               cfg.traffic.sumo_lateral_resolution)
        model = HumanTraffic(ts, drivers, cfg.traffic, sim.npc_max_brake,
                             sim.npc_lateral_gain, sim.npc_heading_gain, sim.dt,
                             drivers_rng(sim.seed, scene.id, 2))
    if cfg.traffic.npc == "model":
        return model
    # NGSIM traffic as recorded (traffic.npc): the NPCs replayed, ``model`` behind them.
    recorded = require_tracks(scene, cfg.traffic.npc)
    assert recorded is not None  # traffic.npc is not "model"
    if cfg.faults.hard_brake_events:
        raise ConfigError(f"traffic.npc = {cfg.traffic.npc!r}: hard-braking faults drive an "
                          f"NPC by the model, which a replay does not")
    row_of = {v.id: r for r, v in enumerate(scene.vehicles) if v.role == "npc"}
    rows = np.array([row_of[i] for i in recorded.ids], dtype=np.int64)
    return ReplayTraffic(model, ts, recorded, rows, cfg.traffic, sim.dt)


