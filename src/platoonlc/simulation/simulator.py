"""The closed loop: 20 Hz, two phases per step (every vehicle decides on the same snapshot,
then all integrate), collision detection on rectangular footprints, full logging."""

from __future__ import annotations

import copy
import dataclasses
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from platoonlc.config import Config, FaultParams, preset_config
from platoonlc.coordination.coordinator import Coordinator
from platoonlc.coordination.perception import Snapshot
from platoonlc.coordination.strategies import Strategy
from platoonlc.errors import ConfigError
from platoonlc.models import geometry
from platoonlc.models.plant import Plant
from platoonlc.models.vehicle import euler_step
from platoonlc.planning.mpc import Mode
from platoonlc.scenarios.recorded import require_tracks
from platoonlc.scenarios.scene import Scene
from platoonlc.simulation.comfort import comfort_stats
from platoonlc.simulation.metrics import RunSummary, summarise
from platoonlc.simulation.motion import motion_stats
from platoonlc.simulation.safety import emergency_braking, lane_leaders
from platoonlc.traffic.human import HumanTraffic, draw_drivers, drivers_rng
from platoonlc.traffic.model import IdealisedTraffic, TrafficModel, TrafficScene
from platoonlc.traffic.replay import ReplayTraffic

LOG_COLUMNS = ["t", "vehicle_id", "role", "cav_index", "lane", "s", "e_y", "e_psi", "v", "a",
               "delta", "length", "width", "mode", "x", "y", "heading"]


@dataclass(frozen=True)
class RunResult:
    """One closed-loop run.

    Attributes:
        summary: the run's metrics.
        log: one row per vehicle and step (columns :data:`LOG_COLUMNS`, SI units).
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
        if getattr(self, "traffic", None) is not None:
            self.traffic.close()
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
        if not isinstance(strategy, str):  # a Strategy object: a fresh one per run
            strategy = copy.deepcopy(self._strategy0)
            self.strategy = strategy
        name = strategy if isinstance(strategy, str) else strategy.name
        self.fault_rng, self.events = fault_generators(sim.seed, scene.id, name,
                                                       cfg.faults, sim.duration)
        self.coord = Coordinator(strategy, cfg, cav_rows, scene.v_des,
                                 bodies=[(l_f[r], l_r[r], width[r], length[r])
                                         for r in cav_rows],
                                 fault_rng=self.fault_rng)
        if recorder is not None:
            for agent in self.coord.agents:
                agent.planner.recorder = recorder
        self.npc = ~self.is_cav
        self.traffic = make_traffic(cfg, scene, TrafficScene(
            length=length, width=width, wheelbase=l_f + l_r, is_cav=self.is_cav, home=home,
            lanes=(0.0, road.tl_offset), lane_width=road.lane_width, v_des=scene.v_des),
            self.rng)
        self.n_steps = int(round(sim.duration / self.dt))
        self.log = {c: [] for c in ("t", "s", "e_y", "e_psi", "v", "a", "delta", "mode")}
        self.gaps = []
        self.cav_u, self.cav_v = [], []
        self.collided: dict[tuple[int, int], float] = {}
        self.cav_at_fault: set[tuple[int, int]] = set()
        self.first_collision: dict | None = None
        self.plans: dict[int, list] = {a.index: [] for a in self.coord.agents}
        self.mode_names = np.array([""] * nv, dtype=object)
        self.npc_delay, self.npc_brake = 0.0, 0.0
        self.rows = np.array(cav_rows)
        self.aeb_on = np.zeros(self.rows.size, bool)  # per CAV: emergency braking last step
        self.aeb_steps = 0
        self.lanes = (0.0, road.tl_offset)  # the original and the target lane's centres [m]
        # per leader set of the emergency layer and CAV: whether it kept the RSS distance in
        # the last step
        self.rss_ok: list[np.ndarray | None] = [None] * (1 + len(self.lanes))
        # per lane set and CAV: whether the lane concerned it in the last step (lane_leaders)
        self.lane_concerned = [np.zeros(self.rows.size, bool)] * (1 + len(self.lanes))
        self.emergency: list[np.ndarray] = []  # per step, which CAVs the emergency layer braked
        # The CAVs' plant (plant.model): the single-track model with tyres and actuator lag,
        # or the planner's own kinematic bicycle (plant = None).
        self.plant = (Plant(cfg.plant, [(l_f[r], l_r[r]) for r in cav_rows],
                            self.z[:, cav_rows], self.u[0, cav_rows])
                      if cfg.plant.model == "single_track" else None)
        # The emergency layer also keeps the RSS rule of the planner's rows (safe_distance).
        self.rss_rule = ((cfg.planner.response_time, cfg.planner.rss_brake,
                          cfg.worst_case_brake(self.is_cav)) if cfg.planner.rss else None)
        # Who is at fault in a collision (collision_fault): when each vehicle's body last
        # began to overlap each lane [s] (-inf: it was there from the start).
        self.lane_lo = np.array(self.lanes) - 0.5 * road.lane_width
        self.in_lane = self._lanes_overlapped(self.z)
        self.entered = np.full(self.in_lane.shape, -np.inf)
        self.step_index = 0
        self.done = self.n_steps == 0
        self.wall_s = 0.0

    def _lanes_overlapped(self, z: np.ndarray) -> np.ndarray:
        """(vehicles x lanes): whether each body overlaps the OL and the TL."""
        return geometry.lateral_overlap(z[1][:, None], self.width[:, None], self.lane_lo,
                                        self.lane_lo + self.cfg.road.lane_width)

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
        cfg, dt, z, u = self.cfg, self.dt, self.z, self.u
        road, veh_p, faults = cfg.road, cfg.vehicle, cfg.faults
        rows, cav_rows, npc, is_cav = self.rows, self.cav_rows, self.npc, self.is_cav
        length, width, coord = self.length, self.width, self.coord
        step = self.step_index
        nv = z.shape[1]
        t = step * dt
        a_prev = u[0].copy()
        # A CAV braking harder than its planner may (emergency braking, or its release):
        # the planner resumes from the nearest input it may command itself.
        beyond = rows[a_prev[rows] < veh_p.a_min] if cfg.aeb.enabled else rows[:0]
        a_prev[beyond] = veh_p.a_min
        snap = Snapshot(s=z[0].copy(), e_y=z[1].copy(), e_psi=z[2].copy(), v=z[3].copy(),
                        a=a_prev, delta=u[1].copy(), length=length, width=width,
                        is_cav=is_cav, cav_index=self.cav_index)
        # Phase 1: every vehicle decides on the same snapshot (the CAVs on what they
        # perceive of it).
        u_new = np.zeros((2, nv))
        u_new[:, cav_rows] = coord.step(perceived(snap, npc, faults, self.fault_rng),
                                        step, t).T
        for k, (a_k, d_k) in (inputs or {}).items():
            if not 1 <= int(k) <= len(cav_rows):
                raise ValueError(f"inputs: no CAV {k} (the CAVs are 1..{len(cav_rows)})")
            u_new[0, cav_rows[int(k) - 1]], u_new[1, cav_rows[int(k) - 1]] = a_k, d_k
        aeb_on = self.aeb_on
        if cfg.aeb.enabled:
            # The emergency layer sees each body turned by its heading (a car stopped at an
            # angle mid lane change reaches into the next lane), and the vehicle ahead in
            # every lane a CAV reaches into or is changing into (lane_leaders).
            changing = np.array([a.mode is Mode.LC for a in coord.agents])
            sets = [(*geometry.turned_leaders(z[0], z[1], z[2], width, length), None)]
            sets += [lane_leaders(z[0], z[1], z[2], width, length, rows, lane,
                                  road.lane_width, changing & (lane == road.tl_offset))
                     for lane in self.lanes]
            was_on, on = aeb_on, np.zeros(rows.size, bool)
            for k, (aeb_lead, aeb_gap, concerned) in enumerate(sets):
                # A lane the CAV has just begun to enter: the gap to the vehicle ahead
                # there is not an event's (a vehicle cutting in later is one).
                fresh = None if concerned is None else concerned & ~self.lane_concerned[k]
                on_k, self.rss_ok[k] = emergency_braking(
                    was_on, rows, aeb_lead, aeb_gap, z[3], u[0], veh_p.a_min, cfg.aeb,
                    self.rss_rule, self.rss_ok[k], u_new[0, rows], fresh)
                if concerned is not None:
                    self.lane_concerned[k] = concerned
                on |= on_k
            aeb_on = on
            # The brakes build up and release at the actuator's jerk.
            braking = rows[aeb_on]
            u_new[0, braking] = np.maximum(-cfg.aeb.decel, u[0, braking] - cfg.aeb.jerk * dt)
            release = np.setdiff1d(beyond, braking)
            u_new[0, release] = np.minimum(u_new[0, release],
                                           u[0, release] + cfg.aeb.jerk * dt)
            self.aeb_steps += int(aeb_on.sum())
        self.aeb_on = aeb_on
        self.emergency.append(aeb_on.copy())
        if self.record_plans:
            for a in coord.agents:
                self.plans[a.index].append(_executed_plan(a, coord.n))
        kap = road.kappa(z[0])
        a_npc, steer = self.traffic.decide(t, z, u, kap)
        for ev in self.events:
            ev.apply(t, z, npc, is_cav, a_npc)
        u_new[0, npc] = a_npc[npc]
        u_new[1, npc] = steer[npc]
        # vehicles do not reverse
        u_new[0] = np.maximum(u_new[0], -z[3] / dt)
        u = u_new
        if npc.any():
            # What the run costs the traffic (TrafficStats): delay against free flow and
            # the hardest braking.
            self.npc_delay += dt * float(np.sum(np.maximum(1.0 - z[3, npc] / self.scene.v_des,
                                                           0.0)))
            self.npc_brake = max(self.npc_brake, -float(np.min(u[0, npc])))
        for a in coord.agents:
            self.mode_names[a.row] = a.mode.value
            a.mode_steps[a.mode] += 1
        _log_step(self.log, t, z, u, self.mode_names)
        self.cav_u.append(u[:, cav_rows].T.copy())
        self.cav_v.append(z[3, cav_rows].copy())
        fol_lead, fol_gap = geometry.leaders(z[0], z[1], width, length,
                                             z[1] - 0.5 * width, z[1] + 0.5 * width)
        self.gaps.append((fol_lead, fol_gap, z[3].copy()))
        # Phase 2: all integrate, then collisions are checked.
        z = euler_step(z, u, kap, dt, self.l_f, self.l_r)
        z[3] = np.maximum(z[3], 0.0)
        if self.plant is not None:
            curvature = road.curvature
            z[:, cav_rows] = self.plant.step(u[:, cav_rows], lambda _s: curvature, dt,
                                             direct=aeb_on | (u[0, cav_rows] < veh_p.a_min))
        self.traffic.settle(t + dt, z)
        now_in = self._lanes_overlapped(z)
        self.entered[now_in & ~self.in_lane] = t + dt
        self.in_lane = now_in
        replayed = self.traffic.replayed()
        for i, j in geometry.collisions(z[0], z[1], z[2], length, width):
            if replayed is not None and replayed[i] and replayed[j]:
                continue  # two recorded tracks touching: the data's, not the run's
            key = (int(self.ids[i]), int(self.ids[j]))
            if key not in self.collided:
                self.collided[key] = round(t + dt, 6)
                rear = i if z[0][i] < z[0][j] else j
                front = j if rear == i else i
                fault, cut_in = collision_fault(rear, front, self.in_lane, self.entered,
                                                t + dt)
                if is_cav[fault]:
                    self.cav_at_fault.add(key)
                if self.first_collision is None:
                    self.first_collision = collision_record(t + dt, z, i, j, rear, self.ids,
                                                            is_cav, fault, cut_in)
        self.z, self.u = z, u
        self.step_index = step + 1
        sim = cfg.simulation
        done = [a.completed_at for a in coord.agents]
        self.done = (
            self.step_index >= self.n_steps
            # Bodies do not drive through each other: the run ends at its first collision.
            or (self.first_collision is not None and sim.stop_at_collision)
            or (sim.stop_when_complete_s >= 0 and all(c is not None for c in done)
                and t >= max(done) + sim.stop_when_complete_s))
        if self.done:
            self.traffic.close()
        self.wall_s += time.perf_counter() - wall0

    def result(self) -> RunResult:
        """The run so far (at its end: what :func:`simulate` returns)."""
        cfg, sim, road = self.cfg, self.cfg.simulation, self.cfg.road
        cav_rows = self.cav_rows
        frame = _log_frame(self.log, self.veh, self.ids, self.is_cav, self.cav_index,
                           self.length, self.width, road)
        inputs = np.array(self.cav_u).reshape(-1, len(cav_rows), 2)
        comfort = comfort_stats(inputs[..., 0], inputs[..., 1],
                                np.array(self.cav_v).reshape(-1, len(cav_rows)),
                                (self.l_f + self.l_r)[cav_rows], self.dt,
                                sim.reversal_threshold, sim.steer_reversal_threshold,
                                sim.chatter_window)
        motion = motion_stats(frame, self.dt, road.tl_offset,
                              np.array(self.emergency).reshape(-1, len(cav_rows)))
        summary = summarise(
            scene=self.scene, strategy=self.coord.policy.name, cfg=cfg, coord=self.coord,
            gaps=self.gaps, is_cav=self.is_cav, collided=self.collided,
            steps=self.step_index, wall_s=self.wall_s, comfort=comfort,
            npc_delay_s=self.npc_delay, npc_max_brake=self.npc_brake,
            cav_at_fault=len(self.cav_at_fault), aeb_steps=self.aeb_steps,
            first_collision=self.first_collision, motion=motion,
            traffic_log=self.traffic.report(self.ids),
            fault_log={"v2v_sent": self.coord.bus.sent, "v2v_lost": self.coord.bus.lost,
                       "hard_brakes": [ev.record(self.ids) for ev in self.events
                                       if ev.row is not None]})
        plans = ({k: np.array(v) for k, v in self.plans.items()} if self.record_plans
                 else None)
        return RunResult(summary=summary, log=frame, cav_inputs=inputs, plans=plans)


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
    run = Simulation(scene, strategy, cfg, recorder=recorder, record_plans=record_plans)
    while not run.done:
        run.step()
        if progress:
            progress(run.step_index, run.n_steps)
    return run.result()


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
    require_tracks(scene, cfg.traffic.npc)
    if cfg.faults.hard_brake_events:
        raise ConfigError(f"traffic.npc = {cfg.traffic.npc!r}: hard-braking faults drive an "
                          f"NPC by the model, which a replay does not")
    row_of = {v.id: r for r, v in enumerate(scene.vehicles) if v.role == "npc"}
    rows = np.array([row_of[i] for i in scene.recorded.ids], int)
    return ReplayTraffic(model, ts, scene.recorded, rows, cfg.traffic, sim.dt)


#: A collision within this long after the front vehicle's body began to enter the lane
#: the two share is the front vehicle's fault: it cut in closer than the rear one could
#: answer (a response time of about 1 s and a braking build-up) [s].
CUT_IN_WINDOW_S = 3.0


def collision_fault(rear: int, front: int, in_lane: np.ndarray, entered: np.ndarray,
                    t: float) -> tuple[int, bool]:
    """(the row at fault, whether it cut in) of a collision between ``rear`` and ``front``
    at time ``t`` [s]: the rear vehicle, unless the front one entered a lane both occupy
    after the rear one did and at most :data:`CUT_IN_WINDOW_S` before the contact.
    ``in_lane`` (vehicles x lanes) says which lanes each body overlaps, ``entered`` since
    when [s]."""
    shared = in_lane[rear] & in_lane[front]
    cut = shared & (entered[front] > entered[rear]) & (t - entered[front] <= CUT_IN_WINDOW_S)
    return (front, True) if bool(cut.any()) else (rear, False)


def collision_record(t: float, z: np.ndarray, i: int, j: int, rear: int, ids: np.ndarray,
                     is_cav: np.ndarray, fault: int | None = None,
                     cut_in: bool = False) -> dict:
    """The first collision of a run: time [s], the two vehicle ids (rear one first), the id
    of the vehicle at fault (``fault``; default the rear one) and whether it is because it
    cut in (:func:`collision_fault`), whether a CAV is at fault, and the closing speed
    [m/s], the magnitude of the two bodies' relative velocity in the road frame at
    contact."""
    front = j if rear == i else i
    fault = rear if fault is None else fault
    vel = z[3] * np.stack([np.cos(z[2]), np.sin(z[2])])
    closing = float(np.hypot(*(vel[:, rear] - vel[:, front])))
    return {"t": round(float(t), 6), "rear_id": int(ids[rear]), "front_id": int(ids[front]),
            "at_fault_id": int(ids[fault]), "cut_in": bool(cut_in),
            "cav_at_fault": bool(is_cav[fault]), "closing_speed": round(closing, 4)}


def _executed_plan(agent, n: int) -> np.ndarray:
    """The (s, e_y) of the plan ``agent`` executes this step, (n+1, 2): its last plan
    shifted by its age (a fallback step drives on an older plan); NaN if it has none."""
    if agent.last_plan is None or not agent.last_plan.success:
        return np.full((n + 1, 2), np.nan)
    st = agent.last_plan.states[agent.plan_age:, :2]
    return np.vstack([st, np.repeat(st[-1:], n + 1 - st.shape[0], axis=0)])


#: Hard-braking events start no earlier than this [s] (the platoon has settled) ...
EVENT_EARLIEST = 1.0
#: ... and pick an NPC from this far behind the rear CAV to this far ahead of the front
#: CAV [m], in either lane: ahead of or beside the platoon.
EVENT_BEHIND, EVENT_AHEAD = 5.0, 40.0


def fault_generators(seed: int, scene_id: str, strategy: str, faults: FaultParams,
                     duration: float) -> tuple[np.random.Generator, list[HardBrake]]:
    """The random generator of a run's channel losses and perception noise, one
    ``SeedSequence`` child per (seed, scene, strategy); and its hard-braking events, drawn
    per (seed, scene) so that every strategy meets the same events on a scene."""
    scene_key = zlib.crc32(scene_id.encode())
    run_rng = np.random.default_rng(np.random.SeedSequence(
        [seed, scene_key, zlib.crc32(strategy.encode())]))
    events: list[HardBrake] = []
    if faults.hard_brake_events:
        ev_rng = np.random.default_rng(np.random.SeedSequence([seed, scene_key]))
        latest = max(duration - faults.hard_brake_duration, EVENT_EARLIEST)
        for start in np.sort(ev_rng.uniform(EVENT_EARLIEST, latest, faults.hard_brake_events)):
            events.append(HardBrake(float(start), float(start) + faults.hard_brake_duration,
                                    faults.hard_brake_decel, ev_rng))
    return run_rng, events


@dataclass
class HardBrake:
    """One hard-braking event: from ``start`` to ``end`` [s] an NPC ahead of or beside the
    platoon (chosen when the event starts) brakes at ``decel`` [m/s^2]."""

    start: float
    end: float
    decel: float
    rng: np.random.Generator
    row: int | None = None  #: the NPC braking (None until the event starts, -1: nobody)

    def apply(self, t: float, z: np.ndarray, npc: np.ndarray, is_cav: np.ndarray,
              a_npc: np.ndarray) -> None:
        if not self.start <= t < self.end:
            return
        if self.row is None:
            cav_s = z[0][is_cav]
            near = np.nonzero(npc & (z[0] >= cav_s.min() - EVENT_BEHIND)
                              & (z[0] <= cav_s.max() + EVENT_AHEAD))[0]
            self.row = int(self.rng.choice(near)) if near.size else -1
        if self.row >= 0:
            a_npc[self.row] = -self.decel

    def record(self, ids: np.ndarray) -> list:
        """[start s, id of the NPC that braked] (id None if none was near)."""
        return [round(self.start, 3), int(ids[self.row]) if self.row >= 0 else None]


def perceived(snap: Snapshot, npc: np.ndarray, faults: FaultParams,
              rng: np.random.Generator) -> Snapshot:
    """What the CAVs perceive of ``snap``: NPC positions and speeds with the Gaussian errors
    of ``faults`` (one draw per step, shared by all CAVs), or ``snap`` itself."""
    if not (faults.sense_pos_sigma or faults.sense_speed_sigma) or not npc.any():
        return snap
    s, v = snap.s.copy(), snap.v.copy()
    m = int(npc.sum())
    s[npc] += rng.normal(0.0, faults.sense_pos_sigma, m)
    v[npc] = np.maximum(v[npc] + rng.normal(0.0, faults.sense_speed_sigma, m), 0.0)
    return dataclasses.replace(snap, s=s, v=v)


def _log_step(log, t, z, u, modes) -> None:
    log["t"].append(np.full(z.shape[1], t))
    for k, name in enumerate(("s", "e_y", "e_psi", "v")):
        log[name].append(z[k].copy())
    log["a"].append(u[0].copy())
    log["delta"].append(u[1].copy())
    log["mode"].append(modes.copy())


def _log_frame(log, veh, ids, is_cav, cav_index, length, width, road) -> pd.DataFrame:
    steps = len(log["t"])
    cols = {k: np.concatenate(v) for k, v in log.items()}
    nv = len(veh)
    e_y = cols["e_y"]
    lane = np.where(np.abs(e_y - road.tl_offset) < np.abs(e_y), "TL", "OL")
    xy = road.to_cartesian(cols["s"], e_y)
    ci = np.tile(cav_index, steps).astype(object)
    ci[ci == 0] = None
    return pd.DataFrame({
        "t": np.round(cols["t"], 6),
        "vehicle_id": np.tile(ids, steps),
        "role": np.tile(np.where(is_cav, "cav", "npc"), steps),
        "cav_index": pd.array(ci, dtype="Int64"),
        "lane": lane,
        "s": cols["s"], "e_y": e_y, "e_psi": cols["e_psi"], "v": cols["v"],
        "a": cols["a"], "delta": cols["delta"],
        "length": np.tile(length, steps), "width": np.tile(width, steps),
        "mode": cols["mode"],
        # Cartesian pose (Road.to_cartesian: the OL centre line starts at the origin along +x)
        "x": xy[0], "y": xy[1], "heading": road.heading(cols["s"], cols["e_psi"]),
    }, columns=LOG_COLUMNS).reset_index(drop=True) if nv else pd.DataFrame(columns=LOG_COLUMNS)
