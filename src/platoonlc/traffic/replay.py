"""NGSIM traffic as recorded: the NPCs replayed along their tracks (``traffic.npc``).

nuPlan and Waymax evaluate a planner against logged traffic in two ways, and so does this
model, which wraps the run's traffic model (:mod:`platoonlc.traffic.model`):

* ``replay``: every NPC moves along its recorded track
  (:class:`~platoonlc.scenarios.recorded.RecordedTracks`), lane changes and all, whatever
  the CAVs do: nobody reacts to them (a CAV cutting in may be run into, by a driver who is
  then at fault).
* ``replay-reactive``: an NPC moves as recorded until a CAV, or a vehicle that drives by
  the model, comes within its reaction range ahead of it in its lane (a bumper gap below
  ``react_headway`` seconds of its speed, or ``react_gap`` metres), and from then on drives
  by the wrapped model, from its state at that moment. (Reacting to a CAV alone is not
  enough: the driver behind one that slowed for a CAV would drive on as recorded into it.)

Either way a vehicle whose track ends (it left the camera view ahead, or the data) goes on
by the wrapped model from its last recorded state, so that the road ahead of the platoon
does not empty. A replayed NPC's state at each step is its track at that time
(``RecordedTracks.at``: cubic Hermite between samples); its heading is the direction of
its motion over the step; its acceleration and steering in the logs are those that the
kinematic model would need to follow the track.
"""

from __future__ import annotations

import numpy as np

from platoonlc.models import geometry
from platoonlc.scenarios.recorded import RecordedTracks
from platoonlc.traffic.human import TrafficParams
from platoonlc.traffic.model import TrafficModel, TrafficScene, nearest_lane


class ReplayTraffic(TrafficModel):
    """The NPCs of ``rows`` (one per track of ``tracks``, in its order) replayed; the others,
    and each replayed NPC once it is released, by ``base``."""

    def __init__(self, base: TrafficModel, scene: TrafficScene, tracks: RecordedTracks,
                 rows: np.ndarray, params: TrafficParams, dt: float):
        self.base, self.sc, self.tracks, self.p, self.dt = base, scene, tracks, params, dt
        self.rows = np.asarray(rows, int)
        self.reactive = params.npc == "replay-reactive"
        self.on = np.ones(self.rows.size, bool)  # per track: still replayed
        self.why = np.full(self.rows.size, "", dtype=object)  # per track: why released
        self.released_at = np.full(self.rows.size, np.nan)
        self._next: tuple | None = None
        base.suspend(self.rows)

    def decide(self, t, z, u, kappa):
        a, steer = self.base.decide(t, z, u, kappa)
        s1, y1, v1, has = self.tracks.at(t + self.dt)
        self._release(t, z, ~has & self.on, "track ended")
        if self.reactive:
            # A replayed NPC reacts to a CAV ahead within reach, and so to a vehicle ahead
            # that drives by the model (one that reacted, or whose track ended): a recorded
            # track cannot follow a leader that no longer moves as recorded.
            cav, model = self._within_reach(z)
            self._release(t, z, cav & self.on, "reacted to a CAV")
            self._release(t, z, model & self.on, "behind a model-driven vehicle")
        on = self.on
        r = self.rows[on]
        if r.size:
            # What the kinematic model needs to follow the track over this step.
            a[r] = (v1[on] - z[3][r]) / self.dt
            ds = np.maximum(s1[on] - z[0][r], 1e-9)
            psi1 = np.arctan2(y1[on] - z[1][r], ds)
            v = np.maximum(z[3][r], 1.0)
            steer[r] = np.arctan(self.sc.wheelbase[r] * (psi1 - z[2][r]) / (v * self.dt))
        self._next = (s1, y1, v1, z[0].copy(), z[1].copy())
        return a, steer

    def settle(self, t, z):
        if self._next is None:
            return
        s1, y1, v1, s0, y0 = self._next
        self._next = None
        on = self.on
        r = self.rows[on]
        if r.size:
            z[0][r], z[1][r], z[3][r] = s1[on], y1[on], v1[on]
            z[2][r] = np.arctan2(y1[on] - y0[r], np.maximum(s1[on] - s0[r], 1e-9))

    def replayed(self):
        out = np.zeros(self.sc.is_cav.size, bool)
        out[self.rows[self.on]] = True
        return out

    def _within_reach(self, z) -> tuple[np.ndarray, np.ndarray]:
        """Per track: (a CAV, a vehicle that drives by the model) is the vehicle ahead of
        the NPC, closer than its reaction range. Ahead: in the band of the NPC's lane and
        its own body (a vehicle straddling the line into its path counts)."""
        sc = self.sc
        half = 0.5 * sc.lane_width
        lane = nearest_lane(z[1], sc.lanes)
        lo = np.minimum(lane - half, z[1] - 0.5 * sc.width)
        hi = np.maximum(lane + half, z[1] + 0.5 * sc.width)
        lead, gap = geometry.leaders(z[0], z[1], sc.width, sc.length, lo, hi)
        r = self.rows
        j = np.maximum(lead[r], 0)
        near = (lead[r] >= 0) & (gap[r] < np.maximum(self.p.react_headway * z[3][r],
                                                     self.p.react_gap))
        replayed = self.replayed()
        cav = near & sc.is_cav[j]
        model = near & ~sc.is_cav[j] & ~replayed[j]
        return cav, model

    def _release(self, t, z, which: np.ndarray, why: str) -> None:
        if not which.any():
            return
        self.on &= ~which
        self.why[which] = why
        self.released_at[which] = t
        self.base.release(self.rows[which], z)

    def report(self, ids):
        out = dict(self.base.report(ids))
        lanes = np.asarray(self.sc.lanes, float)
        # a lane change in the replayed part: the nearest lane centre differs from the first
        near = np.abs(self.tracks.e_y[:, :, None] - lanes).argmin(axis=2)
        replayed_until = np.where(self.on, np.inf, self.released_at)
        k_until = np.minimum(np.floor(replayed_until / self.tracks.dt),
                             np.isfinite(self.tracks.s).sum(axis=1) - 1).astype(int)
        changed = [bool(np.any(near[i, :k + 1] != near[i, 0])) for i, k in enumerate(k_until)]
        out["replay"] = {
            "mode": self.p.npc, "tracks": int(self.rows.size),
            "replayed_to_the_end": int(self.on.sum()),
            "released_track_ended": int(np.sum(self.why == "track ended")),
            "released_reacted": int(np.sum(self.why == "reacted to a CAV")),
            "released_behind_model": int(np.sum(self.why == "behind a model-driven vehicle")),
            "recorded_lane_changes": int(sum(changed)),
            "released": [{"id": int(ids[self.rows[i]]), "t": round(float(self.released_at[i]), 6),
                          "why": str(self.why[i])} for i in np.flatnonzero(~self.on)]}
        return out
