"""The coordination mechanics shared by every lane-change strategy.

Each CAV has its own :class:`CAVAgent` (FSM mode, lane, MPC planner, warm start, counters).
At every step the :class:`Coordinator` runs the distributed logic on one shared snapshot:
the strategy's FSMs (:mod:`platoonlc.coordination.strategies`), lazily evaluated
LC_feasible (cheap corridor pre-check, then a trial LC solve that is adopted as the plan when
the CAV switches), one mode solve per CAV, V2V publishing. The strategy decides the modes;
the coordinator runs the trials and the solves, keeps the formation of the facilitator
strategies (the facilitator, the slots, whether a lane change is committed) and the
fallback after a failed solve; the requests it solves are built by
:class:`~platoonlc.coordination.requests.RequestBuilder`, which reads the formation through
:class:`~platoonlc.coordination.requests.FormationView`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from platoonlc.config import Config
from platoonlc.coordination.perception import (
    Snapshot,
    d_safe,
    predict_all,
    rear_gap_accepted,
    rear_required_decel,
)
from platoonlc.coordination.requests import RequestBuilder
from platoonlc.coordination.strategies import Strategy, make_strategy
from platoonlc.coordination.v2v import V2VBus
from platoonlc.models.geometry import lateral_overlap
from platoonlc.models.vehicle import VehicleParams
from platoonlc.planning.mpc import Mode, MPCPlanner, PlanResult, release_step

#: the kind of a solver call that is an LC_feasible trial (AgentStats.solve_kinds)
TRIAL = "trial"
#: brake-now slack [m] up to which a trial plan counts as able to stop
#: (coordination.lc_start_stop_safe): the solvers' feasibility tolerance, with margin
STOP_SLACK_TOL_M = 1e-3


@dataclass
class AgentStats:
    """Solver counters of one CAV.

    Attributes:
        solves: solver calls (mode solves and LC trials) [-].
        failures: mode solves that failed and fell back to a safe action [-].
        lc_trials: trial LC solves made to evaluate LC_feasible [-].
        lc_trials_feasible: trials that found a feasible LC plan [-].
        prechecks_rejected: LC_feasible answered False by the corridor pre-check alone [-].
        rear_unsafe: feasible trials refused because an NPC behind in the TL would have to
            brake harder than coordination.rear_safe_decel [-].
        stop_unsafe: feasible trials refused because the plan needs slack in the brake-now
            row (coordination.lc_start_stop_safe) [-].
        fallback_steps: steps driven on the fallback action [-].
        aborts: LC -> LK aborts [-].
        solve_ms: wall time of every solver call [ms].
        solve_kinds: what each of those calls solved, in the same order: the mode's
            problem (``"LK"``, ``"GR"``, ``"LC"``: a lane change under way) or an LC_feasible
            trial (``"trial"``) [-].
    """

    solves: int = 0
    failures: int = 0
    lc_trials: int = 0
    lc_trials_feasible: int = 0
    prechecks_rejected: int = 0
    rear_unsafe: int = 0
    stop_unsafe: int = 0
    fallback_steps: int = 0
    aborts: int = 0
    solve_ms: list = field(default_factory=list)
    solve_kinds: list = field(default_factory=list)


class CAVAgent:
    """One CAV: FSM mode, assigned lane, planner and the last plan.

    ``vehicle`` is this CAV's own vehicle (its axle distances and width on the limits of
    ``cfg.vehicle``); ``length`` its body length [m].
    """

    def __init__(self, index: int, row: int, cfg: Config, vehicle: VehicleParams,
                 length: float):
        self.index = index  #: cav_index, 1 = facilitator
        self.row = row  #: row of this CAV in the snapshot
        self.vehicle = vehicle
        self.length = float(length)
        self.mode = Mode.LK
        self.in_tl = False  #: True once LC_complete^i (lane_ref = TL)
        self.planner = MPCPlanner(cfg.planner, vehicle)
        self.last_plan: PlanResult | None = None
        self.plan_age = 0
        self.stats = AgentStats()
        self.completed_at: float | None = None
        self.mode_steps = {m: 0 for m in Mode}  #: steps spent in each mode
        self.aborted_at: int | None = None  #: step of the last aborted lane change
        #: (step, e_y [m]) where the current lane change started (None outside LC mode)
        self.lc_start: tuple[int, float] | None = None
        #: its current lane change is part of the whole platoon's change at once (no
        #: facilitator sequence: nobody keeps a slot or opens a gap)
        self.lc_with_platoon = False
        #: the steering change it commanded last step [rad] (vehicle.steer_accel_max)
        self.steer_change = 0.0

    def record(self, res: PlanResult, kind: str) -> None:
        """Count a solver call of ``kind`` (:class:`AgentStats` ``solve_kinds``)."""
        if res.status != "infeasible_bounds":
            self.stats.solves += 1
            self.stats.solve_ms.append(res.solve_ms)
            self.stats.solve_kinds.append(kind)


class Coordinator:
    """Distributed coordination of the platoon for one strategy.

    Args:
        strategy: a strategy name (docs/strategies.md), or a :class:`Strategy` object (the
            RL environments' :class:`~platoonlc.coordination.strategies.agent.AgentStrategy`).
        cfg: parameters.
        cav_rows: snapshot row of CAV 1, 2, ..., n.
        v_des: desired speed [m/s].
        bodies: (l_f, l_r, width, length) of each CAV [m], in the order of ``cav_rows``
            (default: the paper's car, ``cfg.vehicle``).
        fault_rng: random generator of the V2V losses (``cfg.faults.v2v_loss``).
    """

    def __init__(self, strategy: str | Strategy, cfg: Config, cav_rows: list[int],
                 v_des: float,
                 bodies: list[tuple[float, float, float, float]] | None = None,
                 fault_rng: np.random.Generator | None = None):
        self.policy = (strategy if isinstance(strategy, Strategy)
                       else make_strategy(strategy, len(cav_rows)))
        self.strategy = self.policy.name
        self.cfg = cfg
        self.v_des = v_des
        veh = cfg.vehicle
        if bodies is None:
            bodies = [(veh.l_f, veh.l_r, veh.width, veh.length)] * len(cav_rows)
        self.agents = [CAVAgent(i + 1, r, cfg, veh.with_body(*body[:3]), body[3])
                       for i, (r, body) in enumerate(zip(cav_rows, bodies, strict=True))]
        # The channel: ideal unless cfg.faults delays or drops plans (fault_rng draws the
        # losses).
        self.bus = V2VBus(cfg.faults.v2v_latency_steps, cfg.faults.v2v_loss, fault_rng)
        self.n = cfg.planner.horizon
        self.tl = cfg.road.tl_offset
        self._rss = cfg.planner.rss  #: RSS rows at every stage
        self._step = 0  #: the step being decided (for the hold-off after an abort)
        self.snapshot: Snapshot | None = None  #: the snapshot of the step being decided
        #: the facilitator (None in strategies without one, or while none is chosen), the
        #: other CAVs in their formation order (front to back in the TL) and their slots
        self.fac: CAVAgent | None = None
        self.formation: list[CAVAgent] = []
        self.slot_offset: dict[int, float] = {}
        self.front_offset = 0.0
        #: each CAV's planner request of a step (the rows, the gap target, the corridor)
        self.requests = RequestBuilder(cfg, self)
        self.policy.setup(self)

    def set_facilitator(self, fac: CAVAgent | None) -> None:
        """Make ``fac`` the facilitator: the others form up ahead of it in the TL, in their
        platoon order, and their slots follow from their lengths (:meth:`_slots`)."""
        self.fac = fac
        self.formation = [a for a in self.agents if a is not fac] if fac is not None else []
        self.slot_offset, self.front_offset = self._slots() if fac is not None else ({}, 0.0)

    def facilitator(self) -> CAVAgent:
        """The facilitator, in a strategy that has named one (an error otherwise)."""
        if self.fac is None:
            raise RuntimeError(f"strategy {self.strategy!r} has no facilitator")
        return self.fac

    def rss_headway(self, speed: float, cav_leader: bool) -> float:
        """What the RSS rows ask beyond d_safe of a follower at ``speed`` [m/s] behind a
        leader at the same speed [m]: v rho + v^2 / (2 rss_brake) - v^2 / (2 b_leader)
        (0 with the ``comfort`` rows, where equal speeds need d_safe only)."""
        if not self._rss:
            return 0.0
        pp = self.cfg.planner
        b_lead = float(self.cfg.worst_case_brake(cav_leader))
        v = max(float(speed), 0.0)
        rho = pp.response_time + pp.rss_margin_s
        return v * rho + v * v / (2 * pp.rss_brake) - v * v / (2 * b_lead)

    def update_slots(self, snap: Snapshot) -> None:
        """Recompute the slots for the facilitator's current speed (the RSS headways grow
        with it; with the ``comfort`` rows the slots do not depend on the speed)."""
        if self.fac is not None and self._rss:
            self.slot_offset, self.front_offset = self._slots(float(snap.v[self.fac.row]))

    def _slots(self, speed: float = 0.0) -> tuple[dict[int, float], float]:
        """({i: signed slot offset d^i_des of CAV i}, offset of the formation's front).

        In the TL the formation is, front to back: the other CAVs in their platoon order,
        then the facilitator (CAV 2, ..., CAV n, CAV 1 for the paper's facilitator).
        Neighbours in it stand d_safe of that pair (d_gap + half of each length) plus
        margin / n apart, so a CAV at its slot can meet the TL constraints of every
        neighbour, whatever the CAVs' lengths, plus, with the RSS rows, the headway they
        ask between CAVs at ``speed`` [m/s] (:meth:`rss_headway`). d^i = s^f - s^i, so
        slots ahead are negative.
        ``front_offset`` is the front CAV's distance ahead of the facilitator (0 for n = 1).
        ``coordination.slot_formula = "printed"`` gives eq. (Pi) as printed instead.
        """
        d_gap = self.cfg.perception.d_gap
        n = len(self.agents)
        f = self.facilitator()
        others = self.formation
        if self.cfg.coordination.slot_formula == "printed":
            # eq. (Pi) as printed, d^i_des = (n - i) d_safe: the last CAV's slot is the
            # facilitator's own place (kept to show that it cannot work).
            offsets = {a.index: -(len(others) - 1 - k) * float(d_safe(d_gap, f.length, a.length))
                       for k, a in enumerate(others)}
            return offsets, -min(offsets.values(), default=0.0)
        step = self.cfg.coordination.facilitator_margin / n + self.rss_headway(speed, True)
        order = [f] + others[::-1]  # facilitator, then the formation from its back
        offsets, ahead = {}, 0.0
        for behind, a in zip(order, order[1:], strict=False):
            ahead += float(d_safe(d_gap, behind.length, a.length)) + step
            offsets[a.index] = -ahead
        return offsets, ahead

    # ---------------------------------------------------------------- FSM inputs
    def lc_complete(self, snap: Snapshot, a: CAVAgent) -> bool:
        co = self.cfg.coordination
        r = a.row
        return bool(abs(snap.e_y[r] - self.tl) < co.complete_tol_y
                    and abs(snap.e_psi[r]) < co.complete_tol_psi
                    and abs(snap.v[r] * np.sin(snap.e_psi[r])) < co.complete_tol_v_lat)

    def crossed(self, a: CAVAgent, snap: Snapshot) -> bool:
        """CAV ``a`` is in LC mode with its centre in the TL, where
        coordination.keep_tl_after_crossing commits its lane change."""
        return bool(self.cfg.coordination.keep_tl_after_crossing and a.mode is Mode.LC
                    and abs(snap.e_y[a.row] - self.tl) < 0.5 * self.cfg.road.lane_width)

    def committed(self, a: CAVAgent, snap: Snapshot) -> bool:
        """The facilitator strategy's LC_complete^1 for the followers: ``a`` is in the TL,
        or (coordination.sequence_from_crossing) its lane change is committed."""
        return a.in_tl or (self.cfg.coordination.sequence_from_crossing
                           and self.crossed(a, snap))

    def waiting(self) -> list[CAVAgent]:
        """The followers still waiting in the OL: neither in the TL nor changing lanes."""
        return [b for b in self.formation if not b.in_tl and b.mode is not Mode.LC]

    def ahead_of_facilitator(self, a: CAVAgent, snap: Snapshot) -> bool:
        """CAV ``a`` is ahead of the facilitator, where the slots are. A follower that
        changed lanes behind it (several at once, wherever they were) cannot reach its
        slot without passing it in its lane."""
        return bool(snap.s[a.row] > snap.s[self.facilitator().row])

    def holds_slot(self, a: CAVAgent, snap: Snapshot) -> bool:
        """A follower in the TL holds its slot (GR) until LC_complete^P
        (coordination.hold_slot_after_merge); with coordination.lc_keeps_slot only if it
        is ahead of the facilitator: one that merged behind it keeps its lane (LK)."""
        co = self.cfg.coordination
        return co.hold_slot_after_merge and (not co.lc_keeps_slot
                                             or self.ahead_of_facilitator(a, snap))

    def r_satisfied(self, a: CAVAgent, snap: Snapshot) -> bool:
        f = self.facilitator()
        d = snap.s[f.row] - snap.s[a.row]
        return bool(abs(d - self.slot_offset[a.index]) <= self.cfg.coordination.slot_tol)

    # ---------------------------------------------------------------- LC_feasible
    def _rear_safe(self, a: CAVAgent, res: PlanResult, snap, pred, lc_group) -> bool:
        """MOBIL's safety criterion for starting a lane change: no NPC behind ``a`` in the
        TL has to brake harder than coordination.rear_safe_decel to stay d_safe behind the
        trial plan's last state, and (coordination.rear_accept_time) none is left a gap
        behind the plan smaller than a human driver accepts for itself (CAVs behind are
        coordinated, not cut off)."""
        co = self.cfg.coordination
        b_safe, accept = co.rear_safe_decel, co.rear_accept_time
        if b_safe <= 0 and accept <= 0:
            return True
        rows = self.requests.tl_occupants(a, snap, pred, lc_group)
        rows = rows[~snap.is_cav[rows]]
        if accept > 0:
            in_tl = lateral_overlap(res.states[:, 1], snap.width[a.row], *self.requests.tl_band)
            if not rear_gap_accepted(a.row, rows, snap, pred, res.states, in_tl,
                                     self.cfg.eidm.s0, accept):
                return False
        if b_safe <= 0:
            return True
        s_end, v_end = res.states[-1, 0], res.states[-1, 3]
        need = rear_required_decel(a.row, rows, snap, pred, self.cfg.perception.d_gap,
                                   float(s_end), float(v_end))
        return need <= b_safe

    def _holding_off(self, a: CAVAgent) -> bool:
        """True while CAV ``a`` waits after an aborted lane change
        (coordination.restart_after_s). The others' plans reacted to its lane change over
        V2V; a trial made before they have reacted to its abort sees a corridor that its
        own lane change opened, and would start and abort again at every other step."""
        if a.aborted_at is None:
            return False
        wait = round(self.cfg.coordination.restart_after_s / self.cfg.planner.dt)
        return self._step - a.aborted_at < wait

    def group_trial(self, group: list[CAVAgent], snap, pred, all_or_nothing: bool):
        """LC_feasible of each CAV of a group changing together, as its trial LC plan (None
        if infeasible); each sees the others' virtual vehicles, a group of one is a solo
        trial. With ``all_or_nothing`` no solve runs unless every pre-check passes.
        Trials do not touch the warm start. Returns (results, indices that were solved)."""
        idx = {a.index for a in group}
        ok = {}
        for a in group:
            if self._holding_off(a):
                ok[a.index] = False  # waiting after an abort: not tried, not pre-checked
                continue
            ok[a.index] = self.requests.corridor_open(a, snap, pred, idx)
            if not ok[a.index]:
                a.stats.prechecks_rejected += 1
        if all_or_nothing and not all(ok.values()):
            return {a.index: None for a in group}, set()
        out: dict[int, PlanResult | None] = {}
        solved = set()
        for a in group:
            if not ok[a.index]:
                out[a.index] = None
                continue
            a.stats.lc_trials += 1
            solved.add(a.index)
            res = a.planner.solve(self.requests.request(a, Mode.LC, snap, pred, idx),
                                  commit=False)
            a.record(res, TRIAL)
            out[a.index] = res if res.success else None
            if res.success:
                a.stats.lc_trials_feasible += 1
                if not self._rear_safe(a, res, snap, pred, idx):
                    a.stats.rear_unsafe += 1
                    out[a.index] = None
                elif (self.cfg.coordination.lc_start_stop_safe
                      and res.slack[0] > STOP_SLACK_TOL_M):
                    a.stats.stop_unsafe += 1
                    out[a.index] = None
            elif all_or_nothing:
                for b in group:
                    out.setdefault(b.index, None)
                break
        return out, solved

    # ---------------------------------------------------------------- the step
    def step(self, snap: Snapshot, step: int, t: float) -> np.ndarray:
        """Decide every CAV's input for this step: array (n_cav, 2) of [a, delta]."""
        self._step = step
        self.snapshot = snap
        pred = predict_all(snap, self.bus, step, self.n, self.cfg.planner.dt, self.cfg.road,
                           self.cfg.perception.sigma2, self.cfg.perception.npc_lc_v_lat,
                           self.cfg.perception.chance_risk)
        self.requests.begin(step)
        self.update_slots(snap)
        complete = {a.index: self.lc_complete(snap, a) for a in self.agents}
        adopted: dict[int, PlanResult] = {}
        self.policy.modes(self, snap, pred, complete, adopted)
        for a in self.agents:
            # The lane change's path starts where and when the CAV entered LC mode (its
            # trial, which it adopts, was planned from there).
            if a.mode is not Mode.LC:
                a.lc_start = None
                a.lc_with_platoon = False
            elif a.lc_start is None:
                a.lc_start = (step, float(snap.e_y[a.row]))
            if a.in_tl and a.completed_at is None:
                a.completed_at = t
        return self._solve_and_publish(snap, pred, step, adopted)

    def settle(self, a: CAVAgent, complete: dict[int, bool]) -> None:
        """LC_complete^i: a CAV in LC whose lane change is complete is in the TL."""
        if a.mode is Mode.LC and complete[a.index]:
            a.in_tl = True

    def go_together(self, group: list[CAVAgent], snap, pred, adopted):
        """The group trial, all or nothing: if every CAV of ``group`` can change lanes at
        once, all switch to LC with their trial plans. Returns (switched, trials, solved)."""
        trials, solved = self.group_trial(group, snap, pred, all_or_nothing=True)
        switched = all(trials.values())
        if switched:
            for a in group:
                a.mode = Mode.LC
                adopted[a.index] = trials[a.index]
        return switched, trials, solved

    def _solve_and_publish(self, snap, pred, step, adopted) -> np.ndarray:
        results: dict[int, PlanResult] = dict(adopted)
        for a in self.agents:
            if a.index in results:
                continue
            if a.mode is Mode.LC:
                res = a.planner.solve(self.requests.request(a, Mode.LC, snap, pred), commit=False)
                a.record(res, Mode.LC.value)
                if res.success:
                    results[a.index] = res
        if self.policy.joint_abort:
            lc_failed = any(a.mode is Mode.LC and a.index not in results for a in self.agents)
            aborting = [a for a in self.agents if a.mode is Mode.LC] if lc_failed else []
        else:
            aborting = [a for a in self.agents if a.mode is Mode.LC and a.index not in results]
        co = self.cfg.coordination
        for a in aborting:
            results.pop(a.index, None)
            # A CAV whose centre is already in the TL keeps it: going back across the lane
            # line is the riskier way out, so the lane change ends there.
            self._end_lane_change(a, done=co.keep_tl_after_crossing and abs(
                snap.e_y[a.row] - self.tl) < 0.5 * self.cfg.road.lane_width)
        u = np.zeros((len(self.agents), 2))
        for a in self.agents:
            got = results.get(a.index)
            if got is None:
                res = a.planner.solve(self.requests.request(a, a.mode, snap, pred))
                a.record(res, a.mode.value)
            else:
                res = got
                a.planner.adopt(res)
            if res.success:
                a.last_plan, a.plan_age = res, 0
                u[a.index - 1] = res.inputs[0]
                self.bus.publish(a.index, step, res.states)
            else:
                a.stats.failures += 1
                u[a.index - 1] = self._fallback(a, snap, step)
            a.steer_change = float(u[a.index - 1, 1] - snap.delta[a.row])
        return u

    def _end_lane_change(self, a: CAVAgent, done: bool) -> None:
        """The FSM transition of a lane change whose LC solve failed: ``done`` if it ends with
        the CAV in the TL, else an abort back to the OL."""
        if done:
            a.in_tl = True
        else:
            a.stats.aborts += 1
            a.aborted_at = self._step
            if self.cfg.coordination.drop_plan_on_abort:
                a.last_plan = None  # its fallback turns back and brakes, not on into the TL
        a.mode = self.policy.end_lane_change(self, a, done)

    def _stop_floor(self, v_above: float, jerk: float) -> float:
        """The planner's smooth stop (planner.smooth_stop) for the fallback: the hardest
        braking [m/s^2] at ``v_above`` [m/s] above the lowest speed, -v j / |a_min| at the
        jerk bound ``jerk`` [m/s^3]."""
        return -jerk * max(v_above, 0.0) / -self.cfg.vehicle.a_min

    def _fallback(self, a: CAVAgent, snap: Snapshot, step: int) -> np.ndarray:
        """Safe action after a failed solve: the previous plan shifted, else the strongest
        allowed braking (rate-limited) while holding the lane."""
        a.stats.fallback_steps += 1
        veh, dt = self.cfg.vehicle, self.cfg.planner.dt
        r = a.row
        da_lo, da_hi, dd_lo, dd_hi = veh.step_rate_bounds(dt)
        if veh.steer_accel_limited:
            q = veh.steer_accel_step(dt)
            dd_lo, dd_hi = max(dd_lo, a.steer_change - q), min(dd_hi, a.steer_change + q)
        if a.last_plan is not None and a.plan_age + 1 < self.n:
            a.plan_age += 1
            self.bus.publish(a.index, step, a.last_plan.states[a.plan_age:])
            # The old plan's input, within the rate bounds of the input applied last (an
            # emergency braking may have acted since that plan was made).
            acc, steer = a.last_plan.inputs[a.plan_age]
            acc = np.clip(acc, snap.a[r] + da_lo, snap.a[r] + da_hi)
            if self.cfg.planner.smooth_stop:
                # The planner's smooth stop (planner.smooth_stop) holds for the old plan
                # too: the speeds it was made for are not the CAV's any more.
                up = release_step(float(snap.a[r]), float(snap.v[r]) - veh.v_min, dt, da_hi)
                floor = self._stop_floor(float(snap.v[r]) - veh.v_min, da_hi / dt)
                acc = max(acc, min(floor, snap.a[r] + up))
            return np.array([acc,
                             np.clip(steer, snap.delta[r] + dd_lo, snap.delta[r] + dd_hi)])
        sim = self.cfg.simulation
        lane = self.tl if a.in_tl else 0.0
        # The strongest braking from which the CAV can still come to a smooth stop at its
        # jerk bound: |a| <= sqrt(2 j v), or the planner's own stop, |a| <= v j / |a_min|
        # (planner.smooth_stop; the square root leaves a last step of jerk at 20 Hz).
        jerk, v_now = da_hi / dt, max(float(snap.v[r]), 0.0)
        smooth = (self._stop_floor(v_now, jerk) if self.cfg.planner.smooth_stop
                  else -np.sqrt(2.0 * jerk * v_now))
        acc = max(veh.a_min, snap.a[r] + da_lo, min(smooth, snap.a[r] + da_hi))
        steer = (-sim.npc_lateral_gain * (snap.e_y[r] - lane)
                 - sim.npc_heading_gain * snap.e_psi[r])
        d_lo, d_hi = veh.delta_min, veh.delta_max
        if veh.lateral_limited:
            cap, rate = (float(x)  # a scalar speed: two floats
                         for x in veh.steer_limits(snap.v[r], dt, delta_now=snap.delta[r]))
            dd_lo, dd_hi = max(dd_lo, -rate), min(dd_hi, rate)
            d_lo, d_hi = max(d_lo, -cap), min(d_hi, cap)
        steer = np.clip(steer, snap.delta[r] + dd_lo, snap.delta[r] + dd_hi)
        steer = float(np.clip(steer, d_lo, d_hi))
        k = np.arange(self.n + 1) * dt
        v = np.maximum(snap.v[r] + acc * k, 0.0)
        states = np.column_stack([snap.s[r] + np.cumsum(np.r_[0.0, v[:-1] * dt]),
                                  np.full(k.size, snap.e_y[r]), np.zeros(k.size), v])
        self.bus.publish(a.index, step, states)
        return np.array([acc, steer])
