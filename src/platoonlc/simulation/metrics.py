"""Metrics of one run: completion, safety (collisions, gaps, TTC), comfort, modes, solver
statistics."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING

import numpy as np

from platoonlc.models.geometry import time_to_collision
from platoonlc.planning.mpc import Mode
from platoonlc.simulation.comfort import ComfortStats
from platoonlc.simulation.motion import MotionStats

if TYPE_CHECKING:
    from platoonlc.config import Config
    from platoonlc.coordination.coordinator import AgentStats, Coordinator
    from platoonlc.scenarios.scene import Scene


@dataclass(frozen=True)
class SolverStats:
    """Solver statistics over all CAVs of a run.

    Attributes:
        solves: solver calls (mode solves and LC trials) [-].
        failures: mode solves that failed (a fallback action was used) [-].
        median_ms, p99_ms: solve wall time [ms].
        lc_trials: trial solves made for LC_feasible [-].
        lc_trials_feasible: trials that were feasible [-].
        prechecks_rejected: LC_feasible answered by the corridor pre-check alone [-].
        rear_unsafe: feasible trials refused by the rear-safety criterion
            (coordination.rear_safe_decel) [-].
        stop_unsafe: feasible trials refused for brake-now slack
            (coordination.lc_start_stop_safe) [-].
        fallback_steps: CAV-steps driven on the fallback action [-].
        aborts: LC -> LK aborts [-].
    """

    solves: int
    failures: int
    median_ms: float
    p99_ms: float
    lc_trials: int
    lc_trials_feasible: int
    prechecks_rejected: int
    fallback_steps: int
    aborts: int
    rear_unsafe: int = 0
    stop_unsafe: int = 0

    @classmethod
    def total(cls, agents: list[AgentStats]) -> SolverStats:
        """The run's figures from its CAVs' counters (each counter of
        :class:`~platoonlc.coordination.coordinator.AgentStats` summed, the solve times
        pooled)."""
        ms = np.concatenate([np.asarray(a.solve_ms, float) for a in agents])
        counts = {f.name: sum(getattr(a, f.name) for a in agents)
                  for f in fields(cls) if f.name not in ("median_ms", "p99_ms")}
        return cls(median_ms=percentile(ms, 50), p99_ms=percentile(ms, 99), **counts)


@dataclass(frozen=True)
class TrafficStats:
    """What a run costs the surrounding traffic (the NPCs).

    Attributes:
        npc_delay_s: vehicle-seconds the NPCs lost against free flow at the scene's
            desired speed, sum over NPCs and steps of max(0, 1 - v / v_des) dt [veh s].
            Paired over the same scenes, the difference between two strategies is the
            delay one imposes beyond the other (the scene's own congestion cancels).
        npc_max_brake: the hardest braking of any NPC [m/s^2] (positive; 0 if none braked).
        min_ttc_cav_npc_s: smallest time-to-collision between a CAV and an NPC that follow
            each other in a lane, either way round [s] (inf if never closing).
        npc_lane_changes: lane changes the NPCs began (``traffic.model = "human"``) [-].
        cut_ins_ahead_of_cav: of them, those that put the NPC right ahead of a CAV [-] ...
        cut_ins_between_cavs: ... and between two CAVs (into a gap the platoon opened) [-].
        lane_changes: each of them: time [s], the NPC's id, whether towards the TL, its
            new leader's and follower's ids.
        replay: with ``traffic.npc`` replaying NGSIM tracks
            (:class:`~platoonlc.traffic.replay.ReplayTraffic`): the mode, how many tracks,
            how many were replayed to the run's end, released as their track ended or as
            they reacted to a CAV, the recorded lane changes replayed, and each release
            (id, time [s], why); None otherwise.
        sumo: with ``traffic.model = "sumo"``: SUMO's version and the collisions SUMO
            itself counted (pairs of ids), beside the project's; None otherwise.
    """

    npc_delay_s: float
    npc_max_brake: float
    min_ttc_cav_npc_s: float
    npc_lane_changes: int = 0
    cut_ins_ahead_of_cav: int = 0
    cut_ins_between_cavs: int = 0
    lane_changes: list = field(default_factory=list)
    replay: dict | None = None
    sumo: dict | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        for optional in ("replay", "sumo"):
            if d[optional] is None:
                del d[optional]
        if not np.isfinite(d["min_ttc_cav_npc_s"]):
            d["min_ttc_cav_npc_s"] = None
        return d


@dataclass(frozen=True)
class RunSummary:
    """The summary of one run (``summary.json``).

    Attributes:
        strategy, scene_id: what ran.
        facilitator: cav_index of the facilitator at the end of the run (None if the
            strategy has none; ``auto`` chooses it during the run).
        completed: every CAV settled in the TL (LC_complete^i for all i) and no vehicle
            collided: a run with a collision is no completion.
        completion_time_s: time from the start until the last CAV completed [s] (None if not).
        cav_completion_s: completion time of each CAV [s] (None where not completed).
        collisions: number of distinct colliding vehicle pairs [-].
        collisions_cav_at_fault: of those, the pairs where a CAV is at fault: it was the
            rear vehicle, unless the one ahead had cut in (entered their shared lane within
            ``CUT_IN_WINDOW_S`` before the contact, after the rear one), when the one that
            cut in is at fault [-] (:func:`platoonlc.simulation.collisions.collision_fault`).
        collision_pairs: [id_a, id_b, first time s] of each.
        first_collision: the run's first collision (None if none): ``t`` [s], ``rear_id``
            and ``front_id``, ``at_fault_id``, ``cut_in`` (the one at fault cut in),
            ``cav_at_fault`` and ``closing_speed`` [m/s]; the run ends there
            (simulation.stop_at_collision).
        min_gap_m: smallest bumper gap to the vehicle ahead in the same lane, all vehicles [m].
        min_ttc_s: smallest time-to-collision to the vehicle ahead, all vehicles [s].
        min_gap_cav_m, min_ttc_cav_s: the same over pairs involving a CAV.
        mode_time_s: time each CAV spent in each mode [s].
        comfort: ride comfort of the CAVs from their commanded inputs
            (:mod:`platoonlc.simulation.comfort`).
        motion: how the CAVs moved, from their trajectories (the plant's;
            :mod:`platoonlc.simulation.motion`).
        traffic: what the run cost the NPCs (:class:`TrafficStats`).
        faults: what the injected faults did (plans sent and lost over V2V, the hard-braking
            events as [start s, NPC id]); empty lists and zeros without faults.
        aeb_steps: CAV-steps in which the emergency braking layer braked (``[aeb]``) [-].
        solver: solver statistics.
        duration_s: simulated time [s]; steps: steps simulated [-]; wall_s: wall time [s].
    """

    strategy: str
    scene_id: str
    facilitator: int | None
    completed: bool
    completion_time_s: float | None
    cav_completion_s: list
    collisions: int
    collisions_cav_at_fault: int
    collision_pairs: list
    first_collision: dict | None
    min_gap_m: float
    min_ttc_s: float
    min_gap_cav_m: float
    min_ttc_cav_s: float
    mode_time_s: dict
    comfort: ComfortStats
    motion: MotionStats
    traffic: TrafficStats
    faults: dict
    aeb_steps: int
    solver: SolverStats
    duration_s: float
    steps: int
    wall_s: float

    def to_dict(self) -> dict:
        d = asdict(self)
        d["traffic"] = self.traffic.to_dict()
        for k in ("min_gap_m", "min_ttc_s", "min_gap_cav_m", "min_ttc_cav_s"):
            if not np.isfinite(d[k]):
                d[k] = None
        return d


def percentile(x, q) -> float:
    """The ``q``-th percentile of ``x`` (NaN for no values)."""
    return float(np.percentile(x, q)) if len(x) else float("nan")


def reported_percentile(x, q, digits: int = 4) -> float | None:
    """The ``q``-th percentile of ``x`` rounded to ``digits`` for a report's JSON (None for
    no values)."""
    return round(float(np.percentile(x, q)), digits) if len(x) else None


def summarise(*, scene: Scene, strategy: str, cfg: Config, coord: Coordinator,
              gaps: list[tuple[np.ndarray, np.ndarray, np.ndarray]], is_cav: np.ndarray,
              collided: dict[tuple[int, int], float], steps: int, wall_s: float,
              comfort: ComfortStats, npc_delay_s: float, npc_max_brake: float,
              motion: MotionStats, cav_at_fault: int = 0, fault_log: dict | None = None,
              aeb_steps: int = 0, first_collision: dict | None = None,
              traffic_log: dict | None = None) -> RunSummary:
    dt = cfg.simulation.dt
    min_gap = min_ttc = min_gap_c = min_ttc_c = min_ttc_cn = np.inf
    for lead, gap, v in gaps:
        has = lead >= 0
        if not has.any():
            continue
        i = np.nonzero(has)[0]
        j = lead[i]
        g = gap[i]
        closing = v[i] - v[j]
        ttc = time_to_collision(g, closing)
        cav_pair = is_cav[i] | is_cav[j]
        min_gap = min(min_gap, g.min())
        min_ttc = min(min_ttc, ttc.min())
        if cav_pair.any():
            min_gap_c = min(min_gap_c, g[cav_pair].min())
            min_ttc_c = min(min_ttc_c, ttc[cav_pair].min())
        mixed = is_cav[i] != is_cav[j]
        if mixed.any():
            min_ttc_cn = min(min_ttc_cn, ttc[mixed].min())
    agents = coord.agents
    times = [a.completed_at for a in agents]
    completed = all(t is not None for t in times) and not collided
    solver = SolverStats.total([a.stats for a in agents])
    return RunSummary(
        strategy=strategy, scene_id=scene.id,
        facilitator=coord.fac.index if coord.fac is not None else None, completed=completed,
        completion_time_s=(round(max(t for t in times if t is not None), 6) if completed
                           else None),
        cav_completion_s=[None if t is None else round(t, 6) for t in times],
        collisions=len(collided), collisions_cav_at_fault=int(cav_at_fault),
        collision_pairs=[[a, b, t] for (a, b), t in sorted(collided.items())],
        first_collision=first_collision,
        min_gap_m=float(min_gap), min_ttc_s=float(min_ttc),
        min_gap_cav_m=float(min_gap_c), min_ttc_cav_s=float(min_ttc_c),
        mode_time_s={str(a.index): {m.value: round(a.mode_steps[m] * dt, 6) for m in Mode}
                     for a in agents},
        comfort=comfort, motion=motion,
        traffic=TrafficStats(npc_delay_s=round(float(npc_delay_s), 4),
                             npc_max_brake=round(float(npc_max_brake), 4),
                             min_ttc_cav_npc_s=float(min_ttc_cn), **(traffic_log or {})),
        faults=fault_log or {}, aeb_steps=int(aeb_steps),
        solver=solver, duration_s=round(steps * dt, 6), steps=steps,
        wall_s=round(wall_s, 3),
    )
