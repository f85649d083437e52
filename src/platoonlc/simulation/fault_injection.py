"""The fault injector of a run: what the CAVs perceive (sensor noise), and the hard-braking
events of NPCs (``[faults]``; the V2V channel's latency and losses are the coordinator's
:class:`~platoonlc.coordination.v2v.V2VBus`). The closed loop calls it twice a step:
:meth:`FaultInjector.perceive` before the CAVs decide, :meth:`FaultInjector.act` after the
traffic has."""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoonlc.config import FaultParams
from platoonlc.coordination.perception import Snapshot


class FaultInjector:
    """The faults of one run (seed, scene, strategy; :func:`fault_generators`).

    Args:
        faults: what to inject.
        seed: the run's seed; scene_id, strategy: the run (each strategy meets the same
            hard-braking events on a scene, and its own channel losses and noise).
        duration: the run's length [s] (the events fall within it).
        npc, is_cav: which rows are NPCs and which CAVs.

    Attributes:
        rng: the generator of the channel losses and the perception noise.
        events: the hard-braking events.
    """

    def __init__(self, faults: FaultParams, seed: int, scene_id: str, strategy: str,
                 duration: float, npc: np.ndarray, is_cav: np.ndarray):
        self.faults = faults
        self.npc, self.is_cav = npc, is_cav
        self.rng, self.events = fault_generators(seed, scene_id, strategy, faults, duration)

    def perceive(self, snap: Snapshot) -> Snapshot:
        """What the CAVs perceive of ``snap`` (:func:`perceived`)."""
        return perceived(snap, self.npc, self.faults, self.rng)

    def act(self, t: float, z: np.ndarray, a_npc: np.ndarray) -> None:
        """The hard-braking events at time ``t`` [s]: set the braking NPC's acceleration in
        ``a_npc`` (all vehicles' rows) [m/s^2]."""
        for ev in self.events:
            ev.apply(t, z, self.npc, self.is_cav, a_npc)

    def record(self, ids: np.ndarray) -> list[Any]:
        """[start s, id of the NPC that braked] of every event that has started."""
        return [ev.record(ids) for ev in self.events if ev.row is not None]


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

    def record(self, ids: np.ndarray) -> list[Any]:
        """[start s, id of the NPC that braked] (id None if none was near)."""
        row = -1 if self.row is None else self.row
        return [round(self.start, 3), int(ids[row]) if row >= 0 else None]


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
