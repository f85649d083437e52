"""What a CAV knows at a step: the shared snapshot, predictions of everyone over the
horizon (eq. 3 for NPCs, V2V plans for CAVs) and the bounds they put on its plan."""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numba
import numpy as np

from platoonlc.models.road import Road
from platoonlc.traffic.prediction import s_mean_into, s_variance


@dataclass(frozen=True)
class Snapshot:
    """State of every vehicle at one instant (rows = vehicles), SI units.

    Attributes:
        s, e_y, e_psi, v: Frenet state [m, m, rad, m/s].
        a, delta: inputs applied in the previous step [m/s^2, rad].
        length, width: body size [m].
        is_cav: True for CAVs.
        cav_index: 1..n for CAVs, 0 for NPCs.
    """

    s: np.ndarray
    e_y: np.ndarray
    e_psi: np.ndarray
    v: np.ndarray
    a: np.ndarray
    delta: np.ndarray
    length: np.ndarray
    width: np.ndarray
    is_cav: np.ndarray
    cav_index: np.ndarray


@dataclass
class Predictions:
    """Predicted s [m], e_y [m] and v [m/s] of every vehicle, shape (n_vehicles, N+1);
    ``s_margin`` [m] (same shape, or None: 0) is how far the safety rows move each
    predicted s towards the CAV they bound (the chance-constrained margin, 0 for CAVs)."""

    s: np.ndarray
    e_y: np.ndarray
    v: np.ndarray
    s_margin: np.ndarray | None = None


def predict_all(snap: Snapshot, bus, step: int, n: int, dt: float, road: Road,
                sigma2: float, lc_v_lat: float = 0.0, risk: float = 0.0) -> Predictions:
    """NPCs by the mean of eq. (3); CAVs by their latest V2V plan.

    With ``risk`` epsilon > 0 an NPC's ``s_margin`` is z_(1-epsilon) times the standard
    deviation of its s under eq. (3): a row ``s_i <= s_j - margin - d_safe`` then holds with
    probability 1 - epsilon for a leader j whose s is normal with that mean and variance
    (docs/deviations.md#chance-constraints).

    An NPC moving sideways faster than ``lc_v_lat`` [m/s] (0: never) is taken to be
    changing lanes: its e_y is predicted on at that lateral speed, v sin(e_psi), up to the
    centre of the lane it moves towards (the road's two lanes bound it), so that the
    lane it enters sees it ahead from the moment the move is seen, not only once its
    footprint reaches in (docs/deviations.md#npc-lc-prediction)."""
    npc = ~snap.is_cav
    ps = np.empty((snap.s.size, n + 1))
    pe = np.repeat(snap.e_y[:, None], n + 1, axis=1)
    if lc_v_lat > 0:
        v_lat = snap.v * np.sin(snap.e_psi)
        moving = np.flatnonzero(npc & (np.abs(v_lat) > lc_v_lat))
        if moving.size:
            lo, hi = min(0.0, road.tl_offset), max(0.0, road.tl_offset)
            k = np.arange(n + 1) * dt
            ahead = snap.e_y[moving, None] + v_lat[moving, None] * k
            pe[moving] = np.clip(ahead, np.minimum(lo, snap.e_y[moving, None]),
                                 np.maximum(hi, snap.e_y[moving, None]))
    s_mean_into(np.flatnonzero(npc), snap.s, snap.e_y, snap.v, float(road.curvature),
                float(dt), ps)
    margin = None
    if risk > 0:
        margin = np.zeros_like(ps)
        margin[npc] = NormalDist().inv_cdf(1.0 - risk) * np.sqrt(
            s_variance(snap.e_y[npc], road.curvature, dt, n, sigma2))
    pv = np.repeat(snap.v[:, None], n + 1, axis=1)
    for r in np.nonzero(snap.is_cav)[0]:
        bus.prediction_into(int(snap.cav_index[r]), step, n, dt, snap.s[r], snap.e_y[r],
                            snap.v[r], ps[r], pe[r], pv[r])
    return Predictions(ps, pe, pv, margin)


def d_safe(d_gap: float, length_i: float, length_j) -> np.ndarray:
    """Safe centre-to-centre distance d_safe = d_gap + (L_i + L_j)/2 [m] (Table 2 for CAVs)."""
    return d_gap + 0.5 * (length_i + np.asarray(length_j, float))


def occupies(pred: Predictions, rows: np.ndarray, width: np.ndarray, band) -> np.ndarray:
    """True for rows whose predicted footprint overlaps ``band`` at some stage."""
    rows = np.asarray(rows, np.int64)
    out = np.empty(rows.size, np.bool_)
    _occupies(pred.e_y, rows, np.asarray(width, float), float(band[0]), float(band[1]), out)
    return out


# The bounds below are built several times a step for every CAV, from (vehicles x stages)
# arrays. As numpy expressions they cost 40-70 us a call, most of it the calls; compiled
# (numba, cached on disk) with numpy's operations in numpy's order, the same numbers to
# the bit (tests/coordination/test_perception.py holds the numpy forms and compares).


@numba.njit(cache=True)
def _occupies(e_y, rows, width, lo, hi, out):
    """out[r]: some stage of ``e_y[rows[r]]`` overlaps [lo, hi] with ``width``."""
    for r in range(rows.size):
        i = rows[r]
        half = 0.5 * width[i]
        out[r] = False
        for k in range(e_y.shape[1]):
            if e_y[i, k] + half > lo and e_y[i, k] - half < hi:
                out[r] = True
                break


@numba.njit(cache=True)
def _front(me, rows, s, v, length, pred_s, pred_v, margin, d_gap, brake, mode, out):
    """:func:`front_bound` into ``out`` (filled with inf by the caller). ``margin``: the
    s_margin array, or a 0 x 0 one for none; ``brake`` per vehicle (a scalar repeated);
    ``mode`` 0: no brake, 1: stopping at entries 0 and N, 2: and at every stage."""
    stages = out.size
    first = np.inf  # entry 0 with a brake: where each leader stops from now
    for r in range(rows.size):
        j = rows[r]
        if not (s[j] > s[me] and j != me):
            continue
        ds = d_gap + 0.5 * (length[me] + length[j])
        for k in range(stages):
            b = pred_s[j, k] - ds
            if margin.shape[0]:
                b = b - margin[j, k]
            if mode == 2 or (mode == 1 and k == stages - 1):
                b = b + pred_v[j, k] * pred_v[j, k] / (2.0 * brake[j])
            if b < out[k]:
                out[k] = b
        if mode:
            first = min(first, s[j] + v[j] * v[j] / (2.0 * brake[j]) - ds)
    if mode:
        out[0] = first


@numba.njit(cache=True)
def _rear(me, rows, s, length, pred_s, margin, d_gap, out):
    """:func:`rear_bound` into ``out`` (filled with -inf by the caller)."""
    for r in range(rows.size):
        j = rows[r]
        if not (s[j] <= s[me] and j != me):
            continue
        ds = d_gap + 0.5 * (length[me] + length[j])
        for k in range(out.size):
            b = pred_s[j, k] + ds
            if margin.shape[0]:
                b = b + margin[j, k]
            if b > out[k]:
                out[k] = b


_NO_MARGIN = np.zeros((0, 0))


def _ahead(me: int, rows: np.ndarray, snap: Snapshot) -> np.ndarray:
    """The rows of ``rows`` ahead of ``me`` (larger s)."""
    return rows[(snap.s[rows] > snap.s[me]) & (rows != me)]


def _behind(me: int, rows: np.ndarray, snap: Snapshot) -> np.ndarray:
    """The rows of ``rows`` other than ``me`` not ahead of it."""
    return rows[(snap.s[rows] <= snap.s[me]) & (rows != me)]


def front_bound(me: int, rows: np.ndarray, snap: Snapshot, pred: Predictions,
                d_gap: float, brake: float | np.ndarray | None = None,
                every_stage: bool = False) -> np.ndarray:
    """Upper bound on s_k, min_j E[s_j,k] - d_safe, over ``rows`` ahead of ``me``; +inf if none.

    With ``brake`` [m/s^2] the first and the last entries are the bounds of the planner's
    safe-stopping rows: entry 0 is where each leader stops if it brakes at ``brake`` from
    now, s_j + v_j^2 / (2 brake), minus d_safe; entry N credits each leader's predicted
    state the same way. Every leader is assumed to brake at once, whatever its own jerk
    limit (``me`` counts its own ramp in the planner's rows, planner.brake_jerk).
    ``brake`` may be an array over every vehicle of the snapshot: each leader's own
    worst-case braking (the RSS rows). With ``every_stage`` every entry credits the
    leaders' predicted states so (the RSS rows of every stage).
    """
    out = np.full(pred.s.shape[1], np.inf)
    margin = _NO_MARGIN if pred.s_margin is None else pred.s_margin
    mode = 0 if brake is None else 2 if every_stage else 1
    b = np.broadcast_to(np.asarray(0.0 if brake is None else brake, float), snap.s.shape)
    _front(int(me), np.asarray(rows, np.int64), snap.s, snap.v, snap.length, pred.s, pred.v,
           margin, float(d_gap), np.ascontiguousarray(b), mode, out)
    return out


def rear_bound(me: int, rows: np.ndarray, snap: Snapshot, pred: Predictions,
               d_gap: float) -> np.ndarray:
    """Lower bound on s_k, max_j E[s_j,k] + d_safe, over ``rows`` behind ``me``; -inf if none."""
    out = np.full(pred.s.shape[1], -np.inf)
    margin = _NO_MARGIN if pred.s_margin is None else pred.s_margin
    _rear(int(me), np.asarray(rows, np.int64), snap.s, snap.length, pred.s, margin,
          float(d_gap), out)
    return out


def rear_required_decel(me: int, rows: np.ndarray, snap: Snapshot, pred: Predictions,
                        d_gap: float, s_end: float, v_end: float) -> float:
    """Largest constant deceleration [m/s^2] that a vehicle of ``rows`` behind ``me`` needs
    to stay d_safe behind ``me`` once ``me`` has reached ``(s_end, v_end)`` at the end of the
    horizon: (v_j - v_end)^2 / (2 (s_end - s_j - d_safe)) over the predicted states at N of
    those closing in; +inf if one is already within d_safe, 0 if none closes in."""
    behind = _behind(me, rows, snap)
    if behind.size == 0:
        return 0.0
    gap = s_end - pred.s[behind, -1] - d_safe(d_gap, snap.length[me], snap.length[behind])
    if pred.s_margin is not None:
        gap = gap - pred.s_margin[behind, -1]
    closing = pred.v[behind, -1] - v_end
    if np.any((gap <= 0) & (closing >= 0)):
        return float("inf")
    need = np.where(closing > 0, closing**2 / (2.0 * np.maximum(gap, 1e-9)), 0.0)
    return float(need.max())


def rear_gap_accepted(me: int, rows: np.ndarray, snap: Snapshot, pred: Predictions,
                      states: np.ndarray, in_lane: np.ndarray, s0: float,
                      accept_time: float) -> bool:
    """Whether a plan of ``me`` leaves each vehicle of ``rows`` behind it the gap a human
    driver accepts behind itself when it changes lanes: at every stage where ``in_lane``
    (the plan's body in the lane of ``rows``), the bumper gap from each of them, on their
    predicted states, to the plan's ``states`` [s at column 0] is at least
    ``s0 + accept_time v_j`` [m, s, m/s] (:class:`platoonlc.traffic.human.TrafficParams`
    ``accept_time``)."""
    behind = _behind(me, rows, snap)
    if behind.size == 0 or not np.any(in_lane):
        return True
    k = np.flatnonzero(in_lane)
    gap = (states[k, 0][None, :] - pred.s[behind][:, k]
           - 0.5 * (snap.length[me] + snap.length[behind])[:, None])
    return bool(np.all(gap >= s0 + accept_time * pred.v[behind][:, k]))


def nearest_ahead(me: int, rows: np.ndarray, snap: Snapshot) -> int:
    """Row of the nearest vehicle of ``rows`` ahead of ``me``, or -1."""
    ahead = _ahead(me, rows, snap)
    if ahead.size == 0:
        return -1
    return int(ahead[np.argmin(snap.s[ahead])])
