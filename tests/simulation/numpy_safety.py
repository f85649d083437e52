"""The emergency layer as numpy expressions over the CAVs: the form the compiled code in
``platoonlc.simulation.safety`` replaced, kept here so that the tests can check that the
two decide the same to the bit."""

import numpy as np

from platoonlc.config import EmergencyBrakeParams
from platoonlc.models import geometry
from platoonlc.models.geometry import leaders, on_rows, time_to_collision, turned_extent
from platoonlc.models.vehicle import rss_stopping_distance
from platoonlc.simulation.safety import EmergencyLayer


def rss_violated(gap: np.ndarray, v_f: np.ndarray, a_f: np.ndarray, v_l: np.ndarray,
                 response: float, brake_own: float, brake_lead: np.ndarray) -> np.ndarray:
    """The RSS rule of ``safety._braking``, in numpy."""
    own = rss_stopping_distance(v_f, a_f, response, brake_own)
    return gap < own - v_l ** 2 / (2.0 * brake_lead)


def lane_leaders(s: np.ndarray, e_y: np.ndarray, psi: np.ndarray, width: np.ndarray,
                 length: np.ndarray, rows: np.ndarray, lane: float, lane_width: float,
                 changing_into: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The numpy form of ``safety.lane_leaders`` (its docstring there)."""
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
    """The numpy form of ``safety.emergency_braking`` (its docstring there)."""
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


class NumpyEmergencyLayer(EmergencyLayer):
    """``safety.EmergencyLayer`` deciding by the numpy forms above."""

    def act(self, z: np.ndarray, u: np.ndarray, u_new: np.ndarray, changing: np.ndarray,
            beyond: np.ndarray, dt: float) -> np.ndarray:
        """The numpy form of ``safety.EmergencyLayer.act`` (its docstring there)."""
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
        return self._apply(on, u, u_new, beyond, dt)
