"""Request building: each CAV's planner problem (:class:`~platoonlc.planning.mpc.PlanRequest`)
of a step, from the shared snapshot, the predictions and the formation.

:class:`RequestBuilder` owns what a request is made of: the rows that bound a CAV ahead
(the vehicles that occupy its lane or the band its body is about to sweep, with
perception's bound functions), the target lane's occupants and the other CAVs' virtual
vehicles, the return-blocked test after an abort, the lateral guess and the timed
lane-change path, the gap target and slot of the GR mode, and the corridor pre-check of
LC_feasible. It reads the formation (the facilitator, the slots, whether a lane change is
committed) through :class:`FormationView`, which the
:class:`~platoonlc.coordination.coordinator.Coordinator` satisfies; the coordinator runs the
FSMs, the trials and the solves, and V2V.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numba
import numpy as np

from platoonlc.config import Config
from platoonlc.coordination.perception import (
    Predictions,
    Snapshot,
    d_safe,
    front_bound,
    nearest_ahead,
    occupies,
    rear_bound,
)
from platoonlc.models.geometry import lateral_overlap
from platoonlc.numerics import np_max
from platoonlc.planning.mpc import Mode, PlanRequest

if TYPE_CHECKING:
    from platoonlc.coordination.coordinator import CAVAgent

#: Floor of the speed that turns the lane-change path's lateral rate into a heading [m/s]
LC_PATH_V_MIN = 1.0


class FormationView(Protocol):
    """What request building reads of the platoon and its formation.

    Attributes:
        agents: the CAVs, front to back.
        fac: the facilitator, or None.
        formation: the other CAVs, in the order they form up ahead of the facilitator.
        slot_offset: signed slot offset d^i_des of each follower by cav_index [m].
        front_offset: the formation's front CAV's distance ahead of the facilitator [m].
        v_des: desired speed [m/s].
    """

    agents: list[CAVAgent]
    fac: CAVAgent | None
    formation: list[CAVAgent]
    slot_offset: dict[int, float]
    front_offset: float
    v_des: float

    def committed(self, a: CAVAgent, snap: Snapshot) -> bool: ...

    def crossed(self, a: CAVAgent, snap: Snapshot) -> bool: ...

    def waiting(self) -> list[CAVAgent]: ...

    def ahead_of_facilitator(self, a: CAVAgent, snap: Snapshot) -> bool: ...

    def rss_headway(self, speed: float, cav_leader: bool) -> float: ...


class RequestBuilder:
    """Builds the CAVs' planner requests of one run (module docstring).

    Args:
        cfg: the run's parameters.
        platoon: the platoon and its formation (:class:`FormationView`).
    """

    def __init__(self, cfg: Config, platoon: FormationView):
        self.cfg = cfg
        self.platoon = platoon
        self.n = cfg.planner.horizon
        road = cfg.road
        self.ol_band = road.lane_bounds(0.0)
        self.tl_band = road.lane_bounds(road.tl_offset)
        self.tl = road.tl_offset
        self._rss = cfg.planner.rss  #: RSS rows at every stage
        self._occ: dict = {}  #: per-step cache of :meth:`_occupying`
        self._corr: dict = {}  #: per-step cache of :meth:`_tl_corridor`
        self._step = 0  #: the step being decided (the timed lane-change path counts from it)

    def begin(self, step: int) -> None:
        """A new step: forget the last step's occupancy."""
        self._step = step
        self._occ = {}
        self._corr = {}

    def gap_target(self, a: CAVAgent, snap: Snapshot, pred: Predictions):
        """(row of the reference vehicle, d^i_des) of the GR mode, or (-1, 0) if none.

        The facilitator's reference is the nearer NPC ahead in the TL or the OL (d^1 =
        min(ds_TL, ds_OL)); every other CAV's reference is the facilitator."""
        n_cav = len(self.platoon.agents)
        if a is self.platoon.fac:
            npc_rows = np.nonzero(~snap.is_cav)[0]
            leads = []
            for band in (self.tl_band, self.ol_band):
                rows = npc_rows[lateral_overlap(snap.e_y[npc_rows], snap.width[npc_rows], *band)]
                j = nearest_ahead(a.row, rows, snap)
                if j >= 0:
                    leads.append(j)
            if not leads:
                return -1, 0.0
            j = min(leads, key=lambda r: snap.s[r])
            front = self.platoon.formation[0] if self.platoon.formation else a
            d_des = self.platoon.front_offset + float(
                d_safe(self.cfg.perception.d_gap, front.length, snap.length[j])
            ) + self.cfg.coordination.facilitator_margin / n_cav + self.platoon.rss_headway(
                float(snap.v[a.row]), False)
            return j, d_des
        if self.platoon.fac is None:
            return -1, 0.0
        return self.platoon.fac.row, self.platoon.slot_offset[a.index]

    def _occupying(self, snap: Snapshot, pred: Predictions, band) -> np.ndarray:
        """``occupies`` for every row and ``band``, computed once per step and band (the
        requests of every CAV, mode and trial of a step share it, and its one ``pred``;
        do not modify)."""
        key = (float(band[0]), float(band[1]))
        mask = self._occ.get(key)
        if mask is None:
            mask = occupies(pred, np.arange(snap.s.size), snap.width, band)
            self._occ[key] = mask
        return mask

    def _front_rows(self, a: CAVAgent, snap: Snapshot, pred: Predictions, bands) -> np.ndarray:
        rows = np.arange(snap.s.size)
        mask = np.zeros(rows.size, bool)
        for band in bands:
            mask |= self._occupying(snap, pred, band)
        mask[a.row] = False
        return rows[mask]

    def request(self, a: CAVAgent, mode: Mode, snap: Snapshot, pred: Predictions,
                 lc_group: set[int] | None = None) -> PlanRequest:
        cfg = self.cfg
        r = a.row
        n = self.n
        z0 = np.array([snap.s[r], snap.e_y[r], snap.e_psi[r], snap.v[r]])
        u_prev = np.array([snap.a[r], snap.delta[r]])
        ddelta_prev = a.steer_change
        kappa = np.full(n, float(cfg.road.kappa(snap.s[r])))  # the CAV's, over the horizon
        d_gap = cfg.perception.d_gap
        co = cfg.coordination
        if mode is Mode.LC:
            # OL front (slacked) only while the CAV is still in the OL.
            guess = self._ey_guess(a, snap)
            in_ol = lateral_overlap(guess, snap.width[r], *self.ol_band) & co.lc_ol_front
            ol_front = front_bound(r, self._front_rows(a, snap, pred, [self.ol_band]), snap,
                                   pred, d_gap, self._lead_brake(snap), self._rss)
            front = np.where(in_ol, ol_front, np.inf)
            occupants = self.tl_occupants(a, snap, pred, lc_group or set())
            tl_lb, tl_ub = self._tl_corridor(r, occupants, snap, pred)
            # The TL front also enters the slacked row, for its terminal safe-stopping term.
            tl_front = front_bound(r, occupants, snap, pred, d_gap, self._lead_brake(snap),
                                   self._rss)
            # The brake-now row (entry 0) is against the leaders of the lane the CAV is in.
            now = ol_front[0] if lateral_overlap(snap.e_y[r], snap.width[r], *self.ol_band) \
                else tl_front[0]
            front = np.minimum(front, tl_front)
            front[0] = now
            lo, hi = cfg.road.road_bounds()
            half = 0.5 * snap.width[r]
            v_des = self.platoon.v_des
            f = self.platoon.fac
            s_ref, d_des = None, 0.0
            if f is not None and a is not f and self.platoon.committed(f, snap):
                if co.gr_speed_ref == "reference":
                    # A follower merging into the facilitator's gap keeps the formation's
                    # speed.
                    v_des = float(min(pred.v[f.row, 0], self.platoon.v_des))
                if (co.lc_keeps_slot and not a.lc_with_platoon
                        and self.platoon.ahead_of_facilitator(a, snap)):
                    # ... and its slot ahead of the facilitator (unless the whole platoon
                    # changes lanes at once, or it merges behind the facilitator).
                    s_ref, d_des = pred.s[f.row], self.platoon.slot_offset[a.index]
            elif (a is f and co.sequence_from_crossing and self.platoon.crossed(a, snap)
                  and self.platoon.waiting()):
                # The facilitator, committed to the TL, opens its gap while it finishes the
                # lateral move (the GR mode's longitudinal objective), if a follower still
                # waits for it (not when they all change lanes with it).
                ref, gap = self.gap_target(a, snap, pred)
                if ref >= 0:
                    s_ref, d_des = pred.s[ref], gap
                    if co.gr_speed_ref == "reference":
                        v_des = float(min(pred.v[ref, 0], self.platoon.v_des))
            y_ref, psi_ref = self._lc_path(a, snap)
            return PlanRequest(z0=z0, u_prev=u_prev, ddelta_prev=ddelta_prev, mode=mode,
                               y_des=self.tl,
                               y_ref=y_ref, psi_ref=psi_ref, s_ref=s_ref, d_des=d_des,
                               v_des=v_des, kappa=kappa, front_ub=front,
                               tl_lb=tl_lb, tl_ub=tl_ub,
                               ey_lb=lo + half, ey_ub=hi - half)
        lane = self.tl if a.in_tl else 0.0
        ey_lo = ey_hi = snap.e_y[r]
        if co.front_over_plan and a.last_plan is not None:
            # The band the CAV's body is about to sweep: its previous plan, from now on.
            sweep = a.last_plan.states[min(a.plan_age + 1, self.n):, 1]
            ey_lo, ey_hi = min(ey_lo, float(sweep.min())), max(ey_hi, float(sweep.max()))
        own = (ey_lo - 0.5 * snap.width[r], ey_hi + 0.5 * snap.width[r])
        bands = [cfg.road.lane_bounds(lane), own]
        front = front_bound(r, self._front_rows(a, snap, pred, bands), snap, pred, d_gap,
                            self._lead_brake(snap), self._rss)
        s_ref, d_des, v_des = None, 0.0, self.platoon.v_des
        if mode is Mode.GR:
            ref, d_des = self.gap_target(a, snap, pred)
            if ref >= 0:
                s_ref = pred.s[ref]
                if co.gr_speed_ref == "reference":
                    # In GR the speed reference is the reference vehicle's (see deviations).
                    v_des = float(min(pred.v[ref, 0], self.platoon.v_des))
        lo, hi = (cfg.road.lane_bounds(lane) if cfg.planner.lane_set == "lane"
                  else cfg.road.road_bounds())
        half = 0.5 * snap.width[r]
        y_des = lane
        if co.hold_after_abort and self.return_blocked(a, lane, snap, pred):
            # Back from an aborted lane change while a car is alongside in the lane to
            # return to: hold the lateral position until it is clear.
            y_des = float(snap.e_y[r])
        return PlanRequest(z0=z0, u_prev=u_prev, ddelta_prev=ddelta_prev, mode=mode,
                           y_des=y_des, v_des=v_des,
                           kappa=kappa, front_ub=front, s_ref=s_ref, d_des=d_des,
                           ey_lb=lo + half, ey_ub=hi - half)

    def _lead_brake(self, snap: Snapshot):
        """How hard each vehicle ahead may brake in the safe-stopping rows [m/s^2]: the
        CAV's own terminal_brake (``comfort`` rows), or, by the RSS rule, each vehicle's
        worst case (an NPC at its physical limit, a CAV at its emergency braking)."""
        if not self._rss:
            return self.cfg.planner.terminal_brake
        return self.cfg.worst_case_brake(snap.is_cav)

    def _lc_path(self, a: CAVAgent, snap: Snapshot):
        """(y_ref, psi_ref) of an LC request, (N+1,) each: the minimum-jerk path from where
        the lane change started (now, for a trial) to the TL centre in
        coordination.lc_duration_s, and its heading at the current speed; (None, None)
        with lc_duration_s = 0 (the TL centre at every stage)."""
        duration = self.cfg.coordination.lc_duration_s
        if duration <= 0:
            return None, None
        dt = self.cfg.planner.dt
        r = a.row
        step0, y0 = (a.lc_start if a.mode is Mode.LC and a.lc_start is not None
                     else (self._step, float(snap.e_y[r])))
        tau = np.clip((self._step - step0 + np.arange(self.n + 1)) * dt / duration, 0.0, 1.0)
        span = self.tl - y0
        y_ref = y0 + span * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        y_rate = span / duration * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)
        psi_ref = np.arctan2(y_rate, max(float(snap.v[r]), LC_PATH_V_MIN))
        return y_ref, psi_ref

    def return_blocked(self, a: CAVAgent, lane: float, snap: Snapshot,
                        pred: Predictions) -> bool:
        """True if CAV ``a`` is outside ``lane`` and a vehicle in that lane is predicted
        within d_safe of it (longitudinally) during the horizon."""
        r = a.row
        road = self.cfg.road
        if abs(snap.e_y[r] - lane) <= 0.5 * road.lane_width:
            return False
        rows = np.arange(snap.s.size)
        in_lane = self._occupying(snap, pred, road.lane_bounds(lane)).copy()
        in_lane[r] = False
        others = rows[in_lane]
        if others.size == 0:
            return False
        t = self.cfg.planner.dt * np.arange(self.n + 1)
        own = snap.s[r] + snap.v[r] * t
        near = np.abs(pred.s[others] - own[None, :]) < d_safe(
            self.cfg.perception.d_gap, snap.length[r], snap.length[others])[:, None]
        return bool(near.any())

    def _ey_guess(self, a: CAVAgent, snap: Snapshot) -> np.ndarray:
        """Expected lateral path over the horizon: the last LC plan, else a straight ramp."""
        n = self.n
        if a.mode is Mode.LC and a.last_plan is not None and a.plan_age == 0:
            ey = a.last_plan.states[:, 1]
            return np.concatenate([ey[1:], ey[-1:]])
        return np.linspace(snap.e_y[a.row], self.tl, n + 1)

    def tl_occupants(self, a: CAVAgent, snap: Snapshot, pred: Predictions,
                      lc_group: set[int]) -> np.ndarray:
        """Rows that constrain CAV ``a`` in the TL: vehicles in (or heading for) the TL,
        plus the virtual vehicles of the other CAVs changing lanes with it."""
        rows = np.arange(snap.s.size)
        in_tl = self._occupying(snap, pred, self.tl_band).copy()
        for b in self.platoon.agents:
            if b is a:
                continue
            if b.mode is Mode.LC or b.in_tl or b.index in lc_group:
                in_tl[b.row] = True
        in_tl[a.row] = False
        return rows[in_tl]

    def _tl_corridor(self, r: int, occupants: np.ndarray, snap: Snapshot,
                     pred: Predictions) -> tuple[np.ndarray, np.ndarray]:
        """(tl_lb, tl_ub) of an LC request of row ``r``: the rear and front bounds on s_k
        [m] from the TL ``occupants``, computed once per step, row and occupants (the
        pre-check of a trial and its request share them; do not modify)."""
        key = (r, occupants.tobytes())
        bounds = self._corr.get(key)
        if bounds is None:
            d_gap = self.cfg.perception.d_gap
            bounds = self._corr[key] = (rear_bound(r, occupants, snap, pred, d_gap),
                                        front_bound(r, occupants, snap, pred, d_gap))
        return bounds

    def corridor_open(self, a: CAVAgent, snap: Snapshot, pred: Predictions,
                      lc_group: set[int] | None = None) -> bool:
        """Cheap necessary condition for LC feasibility of ``a`` changing lanes with
        ``lc_group``: the TL corridor of its LC request (the same bounds, computed without
        the rest of the request, which a closed corridor never needs) is open at every
        stage and reachable with the acceleration limits."""
        r = a.row
        occupants = self.tl_occupants(a, snap, pred, lc_group or set())
        tl_lb, tl_ub = self._tl_corridor(r, occupants, snap, pred)
        veh = self.cfg.vehicle  # acceleration limits, the same for every CAV
        return bool(_corridor_reachable(tl_lb, tl_ub, self.n, float(snap.s[r]),
                                        float(snap.v[r]), float(self.cfg.planner.dt),
                                        float(veh.a_max), float(veh.a_min)))


@numba.njit(cache=True)
def _corridor_reachable(tl_lb, tl_ub, n, s0, v0, dt, a_max, a_min):
    """The pre-check of :meth:`RequestBuilder.corridor_open` on the corridor's stages
    1..n: every stage open (lb <= ub) and within reach, s0 + v0 t + a_max t^2 / 2 >= lb and
    s0 + max(v0 t + a_min t^2 / 2, 0) <= ub at t = k dt [m, m/s, s, m/s^2]. Compiled
    (numba, cached on disk; a pre-check took 61 us with the numpy expressions and takes
    44-51 us, per call, timing wrappers), in numpy's order of operations
    (tests/coordination/test_strategies.py keeps the numpy form)."""
    for k in range(1, n + 1):
        if tl_lb[k] > tl_ub[k]:
            return False
    c_hi, c_lo = 0.5 * a_max, 0.5 * a_min
    for k in range(1, n + 1):
        t = dt * k
        if not s0 + v0 * t + c_hi * (t * t) >= tl_lb[k]:
            return False
        if not s0 + np_max(v0 * t + c_lo * (t * t), 0.0) <= tl_ub[k]:
            return False
    return True
