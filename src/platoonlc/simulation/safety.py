"""Automatic emergency braking (AEB): the CAVs' safety layer under the planner.

The planner brakes at most at the comfort bound ``vehicle.a_min`` and assumes, in its
brake-now row, that the vehicle ahead brakes no harder. A driver who brakes at 9 m/s², a
CAV ahead that brakes at its emergency limit, or a plan that arrives late over V2V breaks
that assumption (docs/results.md, the fault campaign). The layer here is what a production
car adds under any planner: it brakes at the car's physical limit when the vehicle ahead
is about to be hit, and keeps braking while it is still closing in.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from platoonlc.config import EmergencyBrakeParams
from platoonlc.models import geometry
from platoonlc.models.geometry import on_rows
from platoonlc.models.vehicle import rss_stopping_distance


def lane_leaders(s: np.ndarray, e_y: np.ndarray, psi: np.ndarray, width: np.ndarray,
                 length: np.ndarray, rows: np.ndarray, lane: float, lane_width: float,
                 changing_into: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The vehicle ahead in one lane, for the CAVs that lane concerns.

    RSS keeps the longitudinal rule towards the vehicle ahead in every lane the car
    occupies, both lanes during a lane change. The turned-body leader
    (:func:`platoonlc.models.geometry.turned_leaders`) sees a vehicle in the target lane
    only once the two footprints overlap laterally, which a car entering a lane reaches
    a second or more after it has committed to it. Here a CAV looks ahead in the lane
    centred at ``lane`` [m] when its turned body reaches into that lane's band
    (``lane_width`` [m] wide), unless its centre has left the band and it heads away from
    the lane, or its planner is changing into it (``changing_into``, per CAV in ``rows``).

    Returns per vehicle (index of the leader in the lane or -1, bumper gap [m] or inf;
    vehicles the lane does not concern have none), and per CAV whether the lane concerns
    it.
    """
    m = np.size(rows)
    lead_r, gap_r, concerned = np.empty(m, np.int64), np.empty(m), np.empty(m, np.bool_)
    s, e_y, psi, width, length = geometry._arrays(np.size(s), s, e_y, psi, width, length)
    across = geometry.turned_extent(psi, length, width)[1]
    _lane_leaders(s, e_y, psi, width, length, np.asarray(rows, np.int64), float(lane),
                  float(lane_width), np.asarray(changing_into, np.bool_), across, lead_r, gap_r,
                  concerned)
    lead, gap = on_rows(s.size, rows, lead_r, gap_r)
    return lead, gap, concerned


# The emergency layer runs every step for every CAV, on a handful of numbers per CAV. As
# numpy expressions over the CAVs it cost about 540 us a step, nearly all of it the calls;
# compiled (numba, cached on disk) with numpy's operations in numpy's order, the same
# numbers to the bit (tests/simulation/test_faults.py runs a closed loop through the numpy
# form, tests/simulation/numpy_safety.py, and compares).


@numba.njit(cache=True)
def _lane_leaders(s, e_y, psi, width, length, rows, lane, lane_width, changing_into, across,
                  lead, gap, concerned):
    """:func:`lane_leaders` per CAV of ``rows`` into ``lead``, ``gap``, ``concerned``
    (``across``: every body's turned lateral extent [m])."""
    lo, hi = lane - 0.5 * lane_width, lane + 0.5 * lane_width
    n, m = s.size, rows.size
    idx, g = np.full((1, m), -1, np.int64), np.full((1, m), np.inf)
    geometry._ahead_kernel(s, e_y, width, length, np.full(n, lo), np.full(n, hi), rows, 1,
                           idx, g)
    for q in range(m):
        i = rows[q]
        reaches = e_y[i] - 0.5 * across[i] < hi and e_y[i] + 0.5 * across[i] > lo
        leaving = (abs(e_y[i] - lane) > 0.5 * lane_width
                   and (e_y[i] - lane) * math.sin(psi[i]) > 0)
        concerned[q] = (reaches and not leaving) or changing_into[q]
        lead[q] = idx[0, q] if concerned[q] else -1
        gap[q] = g[0, q] if concerned[q] else np.inf


@numba.njit(cache=True)
def _braking(lead, gap, rows, v, a, active, ttc_s, a_min, rss, own, brake_lead, rss_was_ok,
             rss_known, fresh, on, ok_now):
    """:func:`emergency_braking` per CAV q of ``rows``, whose leader is ``lead[q]`` (-1:
    none) at the gap ``gap[q]``, into ``on`` and ``ok_now``. With ``rss``, ``own[q]`` is
    the CAV's RSS stopping distance [m] (:func:`rss_stopping_distance` at the commanded
    acceleration) and the rule is violated where the gap is below it less the leader's
    stopping distance at ``brake_lead``; ``rss_known``: whether ``rss_was_ok`` holds the
    last step's (else the first step's rule applies)."""
    for q in range(rows.size):
        i, ld = rows[q], lead[q]
        has = ld >= 0
        j = ld if has else i
        v_f, v_l, g = v[i], v[j], gap[q]
        closing = v_f - v_l
        ttc = g / closing if closing > 0 else np.inf  # geometry.time_to_collision
        if g <= 0:
            ttc = 0.0
        b_l = -a[j] if (-a[j] >= 0.0 or a[j] != a[j]) else 0.0
        leader_stops = v_l * v_l / (2.0 * b_l) if b_l > 0 else np.inf
        room = g + leader_stops
        need = v_f * v_f / (2.0 * room) if room > 0 else np.inf
        trigger = ttc < ttc_s or need > -a_min
        hold = closing > 0
        if rss:
            unsafe = has and g < own[q] - v_l * v_l / (2.0 * brake_lead[j])
            was_ok = rss_was_ok[q] if rss_known else not unsafe
            if fresh[q]:
                was_ok = not unsafe
            trigger = trigger or (unsafe and was_ok)
            hold = hold or unsafe
            ok_now[q] = not unsafe
        on[q] = has and (trigger or (active[q] and hold))


def emergency_braking(active: np.ndarray, rows: np.ndarray, lead: np.ndarray,
                      gap: np.ndarray, v: np.ndarray, a: np.ndarray, a_min: float,
                      params: EmergencyBrakeParams, rss: tuple | None = None,
                      rss_was_ok: np.ndarray | None = None, a_cmd: np.ndarray | None = None,
                      fresh: np.ndarray | None = None):
    """Which CAVs brake at ``params.decel`` this step.

    A CAV brakes when, towards the vehicle ahead of it, either

    * the time-to-collision is below ``params.ttc_s`` (an overlap counts as 0), or
    * the vehicle ahead brakes so hard that stopping behind it needs more than the planner's
      ``-a_min``: with the leader stopping from v_l at its current deceleration b_l in
      v_l²/(2 b_l), the CAV at v needs v²/(2 (gap + v_l²/(2 b_l))) (what the brake-now row
      assumes away: it takes b_l <= -a_min),

    * with ``rss = (response, brake_own, brake_lead)`` (brake_lead [m/s^2] per vehicle),
      the gap has just fallen below the RSS safe distance (Shalev-Shwartz, Shammah and
      Shashua 2017: the CAV, accelerating at ``a_cmd`` for the response time and then
      braking at brake_own, could not stop behind its leader braking at brake_lead; it was
      not below it in the previous step, ``rss_was_ok``): an event broke the rule, and the
      car brakes at its emergency capability, RSS's proper response. (A gap that starts
      below it, as a scene may, is the planner's to restore at its comfort limits,)

    or it braked in the previous step and is still closing in (or, with ``rss``, still
    below the RSS distance).

    ``a_cmd`` [m/s^2] per CAV is what its planner commands for this step, the acceleration
    of the RSS response time (the planner's own rows count it so); default: ``a``.
    ``fresh`` per CAV marks a lane it has just begun to enter (:func:`lane_leaders`): a gap
    below the RSS distance to the vehicle ahead there is then, as at the first step, the
    planner's to restore, not an event (a vehicle that cuts in later is one).

    Returns the CAVs that brake, and (with ``rss``) which of them keep the RSS distance
    now (the next step's ``rss_was_ok``); without ``rss`` the second is None.

    Args:
        active: per CAV, whether it was braking in the previous step [-].
        rows: the CAVs' rows in the vehicle arrays.
        lead, gap: per vehicle, the vehicle ahead overlapping its own lateral extent (-1 if
            none) and the bumper gap to it [m]
            (:func:`platoonlc.models.geometry.turned_leaders`).
        v: speed of every vehicle [m/s].
        a: acceleration every vehicle applied in the previous step [m/s^2] (what the CAV's
            sensors measure of its leader).
        a_min: the planner's strongest braking [m/s^2] (negative).
        params: the layer's parameters.
    """
    if not params.enabled:
        return np.zeros(rows.size, bool), None
    rows = np.asarray(rows, np.int64)
    m = rows.size
    v, a = geometry._arrays(np.size(v), v, a)
    own = _own_stops(rss, v[rows], a[rows] if a_cmd is None else a_cmd)
    on, ok_now = np.empty(m, np.bool_), np.empty(m, np.bool_)
    none = np.zeros(m, np.bool_)
    _braking(np.asarray(lead, np.int64)[rows], np.asarray(gap, float)[rows], rows, v, a,
             np.asarray(active, np.bool_), float(params.ttc_s), float(a_min), rss is not None,
             own, _lead_brakings(rss, v.size),
             none if rss_was_ok is None else np.asarray(rss_was_ok, np.bool_),
             rss_was_ok is not None, none if fresh is None else np.asarray(fresh, np.bool_),
             on, ok_now)
    return on, (ok_now if rss is not None else None)


def _own_stops(rss: tuple | None, v_f: np.ndarray, a_own) -> np.ndarray:
    """Each CAV's RSS stopping distance [m] at its commanded acceleration ``a_own`` under
    the rule ``rss`` (:func:`rss_stopping_distance`); zeros without one."""
    if rss is None:
        return np.zeros(v_f.size)
    return rss_stopping_distance(v_f, np.asarray(a_own, float), rss[0], rss[1])


def _lead_brakings(rss: tuple | None, n: int) -> np.ndarray:
    """The worst braking [m/s^2] of each of the ``n`` vehicles under the rule ``rss``, as a
    contiguous array; ones without one."""
    if rss is None:
        return np.ones(n)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(rss[2], float), (n,)))


class EmergencyLayer:
    """The emergency layer of a run's CAVs: which of them brake this step, and the brakes'
    build-up and release at the actuator's jerk (:meth:`act`).

    It sees each body turned by its heading (a car stopped at an angle mid lane change
    reaches into the next lane, :func:`platoonlc.models.geometry.turned_leaders`), and the
    vehicle ahead in every lane a CAV reaches into or is changing into
    (:func:`lane_leaders`), each set with its own memory of the RSS rule.

    Args:
        params: the layer (``[aeb]``).
        rows: the CAVs' rows in the vehicle arrays.
        width, length: every vehicle's body [m].
        lanes: the lanes' centres [m]; lane_width [m]; tl_offset: the TL's centre [m].
        a_min: the planner's strongest braking [m/s^2] (negative).
        rss_rule: (response time [s], own emergency braking [m/s^2], each vehicle's worst
            braking [m/s^2]) of the RSS trigger, or None.

    Attributes:
        on: per CAV, whether it brakes in this step.
        steps: CAV-steps of emergency braking so far [-].
    """

    def __init__(self, params: EmergencyBrakeParams, rows: np.ndarray, width: np.ndarray,
                 length: np.ndarray, lanes: tuple[float, ...], lane_width: float,
                 tl_offset: float, a_min: float, rss_rule: tuple | None):
        self.params, self.rows = params, np.asarray(rows, np.int64)
        self.width, self.length = geometry._arrays(np.size(width), width, length)
        self.lanes, self.lane_width, self.tl_offset = lanes, lane_width, tl_offset
        self.a_min, self.rss_rule = a_min, rss_rule
        #: each vehicle's worst braking of the RSS rule, as the compiled decision takes it
        self._brake_lead = _lead_brakings(rss_rule, self.width.size)
        self.on = np.zeros(rows.size, bool)
        self.steps = 0
        # per leader set and CAV: whether it kept the RSS distance in the last step
        self.rss_ok: list[np.ndarray | None] = [None] * (1 + len(lanes))
        # per lane set and CAV: whether the lane concerned it in the last step
        self.concerned = [np.zeros(rows.size, bool)] * (1 + len(lanes))

    def act(self, z: np.ndarray, u: np.ndarray, u_new: np.ndarray, changing: np.ndarray,
            beyond: np.ndarray, dt: float) -> np.ndarray:
        """Decide this step's emergency braking and apply it to ``u_new`` (2, vehicles), the
        inputs about to be applied, in place; returns :attr:`on`.

        Args:
            z: every vehicle's state now (4, vehicles); u: the inputs of the last step.
            changing: per CAV, whether its planner is in LC mode.
            beyond: rows of the CAVs that braked harder than their planner may last step
                (they release at the actuator's jerk).
            dt: the step [s].
        """
        p, rows = self.params, self.rows
        if not p.enabled:
            return self.on
        m, n_lanes = rows.size, len(self.lanes)
        s, e_y, psi, v = (np.ascontiguousarray(z[i]) for i in range(4))
        a_prev, a_cmd = np.ascontiguousarray(u[0]), u_new[0, rows]
        lead, gap = np.empty((1 + n_lanes, m), np.int64), np.empty((1 + n_lanes, m))
        concerned = np.empty((n_lanes, m), np.bool_)
        across = geometry.turned_leaders_into(s, e_y, psi, self.width, self.length, rows,
                                              lead[0], gap[0])
        for k, lane in enumerate(self.lanes):
            _lane_leaders(s, e_y, psi, self.width, self.length, rows, float(lane),
                          float(self.lane_width), changing & (lane == self.tl_offset), across,
                          lead[1 + k], gap[1 + k], concerned[k])
        own = _own_stops(self.rss_rule, v[rows], a_cmd)
        was_on, on = self.on, np.zeros(m, bool)
        on_k, ok_now = np.empty(m, np.bool_), np.empty(m, np.bool_)
        for k in range(1 + n_lanes):
            # A lane the CAV has just begun to enter: the gap to the vehicle ahead there is
            # not an event's (a vehicle cutting in later is one).
            fresh = (concerned[k - 1] & ~self.concerned[k] if k else np.zeros(m, np.bool_))
            known = self.rss_ok[k] is not None
            _braking(lead[k], gap[k], rows, v, a_prev, was_on, float(p.ttc_s),
                     float(self.a_min), self.rss_rule is not None, own, self._brake_lead,
                     self.rss_ok[k] if known else on_k, known, fresh, on_k, ok_now)
            if self.rss_rule is not None:
                self.rss_ok[k] = ok_now.copy()
            if k:
                self.concerned[k] = concerned[k - 1]
            on |= on_k
        return self._apply(on, u, u_new, beyond, dt)

    def _apply(self, on: np.ndarray, u: np.ndarray, u_new: np.ndarray, beyond: np.ndarray,
               dt: float) -> np.ndarray:
        """Make ``on`` (per CAV) this step's braking: the brakes build up, and those of the
        CAVs ``beyond`` that no longer brake release, at the actuator's jerk."""
        p, rows = self.params, self.rows
        self.on = on
        braking = rows[on]
        # (Most steps nobody brakes and nobody releases: the indexing and numpy's
        # setdiff1d, 25 us a step, only where there is something to do.)
        if braking.size:
            u_new[0, braking] = np.maximum(-p.decel, u[0, braking] - p.jerk * dt)
        if beyond.size:
            release = np.setdiff1d(beyond, braking)
            u_new[0, release] = np.minimum(u_new[0, release], u[0, release] + p.jerk * dt)
        self.steps += int(on.sum())
        return on
