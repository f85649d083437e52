"""The emergency layer as numpy expressions over the CAVs: the form the compiled code in
``platoonlc.simulation.safety`` replaced, kept here so that the tests can check that the
two decide the same to the bit."""

import numpy as np

from platoonlc.config import EmergencyBrakeParams
from platoonlc.models import geometry
from platoonlc.models.geometry import leaders, on_rows, time_to_collision, turned_extent
from platoonlc.models.vehicle import rss_stopping_distance


def rss_violated(gap: np.ndarray, v_f: np.ndarray, a_f: np.ndarray, v_l: np.ndarray,
                 response: float, brake_own: float, brake_lead: np.ndarray) -> np.ndarray:
    """True where a bumper gap [m] is below the RSS safe distance (Shalev-Shwartz, Shammah
    and Shashua 2017): the rear car, at v_f [m/s] and accelerating at a_f [m/s^2] for the
    response time [s], then braking at brake_own [m/s^2], could not stop behind a leader at
    v_l braking at brake_lead [m/s^2] from now."""
    own = rss_stopping_distance(v_f, a_f, response, brake_own)
    return gap < own - v_l ** 2 / (2.0 * brake_lead)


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
    _, across = turned_extent(psi, length, width)
    lo, hi = lane - 0.5 * lane_width, lane + 0.5 * lane_width
    reaches = (e_y - 0.5 * across < hi) & (e_y + 0.5 * across > lo)
    # A body that still reaches into a lane its centre has left and that it is heading away
    # from (the end of a lane change) is not concerned with it: the car ahead there is
    # beside it, laterally ever further. A car whose centre is in the lane always is.
    leaving = (np.abs(e_y - lane) > 0.5 * lane_width) & ((e_y - lane) * np.sin(psi) > 0)
    concerned = np.zeros(s.size, bool)
    concerned[rows] = (reaches[rows] & ~leaving[rows]) | np.asarray(changing_into, bool)
    band_lo, band_hi = np.full(s.size, lo), np.full(s.size, hi)
    lead, gap = on_rows(s.size, rows, *leaders(s, e_y, width, length, band_lo, band_hi, rows))
    return np.where(concerned, lead, -1), np.where(concerned, gap, np.inf), concerned[rows]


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
      the gap has just fallen below the RSS safe distance (:func:`rss_violated`; it was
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
    ld = lead[rows]
    has = ld >= 0
    j = np.where(has, ld, rows)
    v_f, v_l, g = v[rows], v[j], gap[rows]
    closing = v_f - v_l
    ttc = time_to_collision(g, closing)
    b_l = np.maximum(-a[j], 0.0)
    leader_stops = np.where(b_l > 0, v_l ** 2 / (2.0 * np.where(b_l > 0, b_l, 1.0)), np.inf)
    room = g + leader_stops
    need = np.where(room > 0, v_f ** 2 / (2.0 * np.where(room > 0, room, 1.0)), np.inf)
    trigger = (ttc < params.ttc_s) | (need > -a_min)
    hold = closing > 0
    ok_now = None
    if rss is not None:
        response, brake_own, brake_lead = rss
        a_own = a[rows] if a_cmd is None else a_cmd
        unsafe = has & rss_violated(g, v_f, a_own, v_l, response, brake_own,
                                    np.asarray(brake_lead, float)[j])
        # At the first step a gap below the RSS distance is the scene's, not an event's.
        was_ok = ~unsafe if rss_was_ok is None else rss_was_ok
        if fresh is not None:
            was_ok = np.where(fresh, ~unsafe, was_ok)
        trigger |= unsafe & was_ok
        hold |= unsafe
        ok_now = ~unsafe
    return has & (trigger | (active & hold)), ok_now


class NumpyEmergencyLayer:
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
        self.params, self.rows = params, rows
        self.width, self.length = width, length
        self.lanes, self.lane_width, self.tl_offset = lanes, lane_width, tl_offset
        self.a_min, self.rss_rule = a_min, rss_rule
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
        width, length = self.width, self.length
        turned_lead, turned_gap = on_rows(z.shape[1], rows, *geometry.turned_leaders(
            z[0], z[1], z[2], width, length, rows))
        sets: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = [
            (turned_lead, turned_gap, None)]
        sets += [lane_leaders(z[0], z[1], z[2], width, length, rows, lane,
                              self.lane_width, changing & (lane == self.tl_offset))
                 for lane in self.lanes]
        was_on, on = self.on, np.zeros(rows.size, bool)
        for k, (lead, gap, concerned) in enumerate(sets):
            # A lane the CAV has just begun to enter: the gap to the vehicle ahead there is
            # not an event's (a vehicle cutting in later is one).
            fresh = None if concerned is None else concerned & ~self.concerned[k]
            on_k, self.rss_ok[k] = emergency_braking(
                was_on, rows, lead, gap, z[3], u[0], self.a_min, p, self.rss_rule,
                self.rss_ok[k], u_new[0, rows], fresh)
            if concerned is not None:
                self.concerned[k] = concerned
            on |= on_k
        self.on = on
        # The brakes build up and release at the actuator's jerk.
        braking = rows[on]
        u_new[0, braking] = np.maximum(-p.decel, u[0, braking] - p.jerk * dt)
        release = np.setdiff1d(beyond, braking)
        u_new[0, release] = np.minimum(u_new[0, release], u[0, release] + p.jerk * dt)
        self.steps += int(on.sum())
        return on
