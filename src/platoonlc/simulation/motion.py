"""How the CAVs actually moved: jerk, lateral acceleration, lateral jerk and lane-change
durations computed from the logged trajectory alone, as anyone can from
``trajectories.csv``.

Unlike :mod:`platoonlc.simulation.comfort`, which reads the commanded inputs, these figures
are the plant's (with the single-track plant, what the tyres made of the commands):

* longitudinal jerk: the second difference of the speed column ``v`` [m/s^3];
* lateral acceleration: ``(v_x a_y - v_y a_x) / |v|`` from the Cartesian positions ``x``,
  ``y`` (central differences) [m/s^2], and the lateral jerk, its difference [m/s^3];
* lane changes: for each CAV that moved from its lane to the other one, the time from 10 %
  to 90 % of the move of ``e_y`` [s].

Samples during an emergency event (the emergency braking layer acting, ``[aeb]``) and for
``EMERGENCY_SETTLE`` after it are left out of the maxima and counted instead.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: After an emergency event the actuators settle for this long [s]: the samples are left
#: out of the comfort maxima with the event.
EMERGENCY_SETTLE = 1.0
#: Samples at either end of a CAV's trajectory left out of the lateral figures (their
#: differences are one-sided) [-].
EDGE = 3
#: The part of a lane change timed: from this fraction of the lateral move to 1 minus it.
LC_FRACTION = 0.1


@dataclass(frozen=True)
class MotionStats:
    """Motion of a run's CAVs from their trajectories (module docstring).

    Attributes:
        max_long_jerk: largest |longitudinal jerk| of any CAV [m/s^3].
        max_lat_accel: largest |lateral acceleration| [m/s^2].
        max_lat_jerk: largest |lateral jerk| [m/s^3].
        max_long_decel: hardest braking, from the speed trace [m/s^2] (positive).
        lane_change_s: per CAV, the 10-90 % duration of its lane change [s] (None where
            it made none; the last one where it made several).
        emergency_steps: CAV-steps left out as emergency events and their settling [-].
    """

    max_long_jerk: float
    max_lat_accel: float
    max_lat_jerk: float
    max_long_decel: float
    lane_change_s: list
    emergency_steps: int

    def to_dict(self) -> dict:
        return asdict(self)


def _excluded(emergency: np.ndarray, dt: float) -> np.ndarray:
    """Steps of an emergency event and of its settling time after it."""
    out = emergency.copy()
    settle = int(round(EMERGENCY_SETTLE / dt))
    for k in np.nonzero(emergency)[0]:
        out[k:k + settle + 1] = True
    return out


def _dilate(mask: np.ndarray, k: int) -> np.ndarray:
    """``mask`` widened by ``k`` samples on either side."""
    out = mask.copy()
    for j in range(1, k + 1):
        out[j:] |= mask[:-j]
        out[:-j] |= mask[j:]
    return out


def lane_change_samples(e_y: np.ndarray, offset: float):
    """(fraction of the move at each sample, last sample at or below 10 %, first sample at
    or above 90 %) of the last lane change in ``e_y`` between 0 and ``offset`` (the two
    lane centres) [m], a move back to the lane started in timed the same way; None if the
    lateral position never crossed the lane line. The two samples may miss 10 % and 90 %
    when the move began before the log or ends after it."""
    frac = np.asarray(e_y, float) / offset
    if frac[0] > 0.5:  # started in the other lane: time the move back the same way
        frac = 1.0 - frac
    crossed = np.nonzero((frac[:-1] < 0.5) & (frac[1:] >= 0.5))[0]
    if crossed.size == 0:
        return None
    k = int(crossed[-1])
    start = k
    while start > 0 and frac[start] > LC_FRACTION:
        start -= 1
    end = k + 1
    while end < frac.size - 1 and frac[end] < 1.0 - LC_FRACTION:
        end += 1
    return frac, start, end


def lane_change_duration(t: np.ndarray, e_y: np.ndarray, offset: float) -> float | None:
    """10-90 % duration [s] of the last lane change in ``e_y`` between 0 and ``offset``
    (the two lane centres) [m], None if the lateral position never crossed the lane line
    or the move is not whole in the log."""
    found = lane_change_samples(e_y, offset)
    if found is None:
        return None
    frac, start, end = found
    lo, hi = LC_FRACTION, 1.0 - LC_FRACTION
    if frac[end] < hi or frac[start] > lo:
        return None  # the move is not over when the run ends (or began before it)

    def crossing(k0: int, level: float) -> float:
        """Time at which frac crosses ``level`` between samples k0 and k0 + 1."""
        f0, f1 = frac[k0], frac[k0 + 1]
        w = 0.0 if f1 == f0 else (level - f0) / (f1 - f0)
        return float(t[k0] + w * (t[k0 + 1] - t[k0]))
    return crossing(end - 1, hi) - crossing(start, lo)


def motion_stats(log, dt: float, offset: float, emergency: np.ndarray | None = None
                 ) -> MotionStats:
    """The motion figures of the CAVs of a run log (:data:`~platoonlc.simulation.simulator.
    LOG_COLUMNS`); ``offset`` is the TL centre's e_y [m]; ``emergency`` is (steps, n_cav),
    True where a CAV's emergency layer braked."""
    cav = log[log.role == "cav"]
    idx = sorted(int(i) for i in cav.cav_index.dropna().unique())
    jerk_max = lat_max = latj_max = decel_max = 0.0
    durations: list = []
    left_out = 0
    for n, i in enumerate(idx):
        g = cav[cav.cav_index == i].sort_values("t")
        t = g.t.to_numpy()
        steps = t.size
        if emergency is not None and emergency.size:
            ex = _excluded(np.asarray(emergency[:steps, n], bool), dt)
        else:
            ex = np.zeros(steps, bool)
        left_out += int(ex.sum())
        durations.append(lane_change_duration(t, g.e_y.to_numpy(), offset))
        if steps < 4:
            continue
        v = g.v.to_numpy()
        acc = np.diff(v) / dt
        jerk = np.diff(acc) / dt
        x, y = g.x.to_numpy(), g.y.to_numpy()
        vx, vy = np.gradient(x, dt), np.gradient(y, dt)
        ax, ay = np.gradient(vx, dt), np.gradient(vy, dt)
        speed = np.hypot(vx, vy)
        lat = np.where(speed > 0.5, (vx * ay - vy * ax) / np.maximum(speed, 0.5), 0.0)
        lat_jerk = np.gradient(lat, dt)
        # A finite difference is left out if any sample it reads is (3 on either side).
        ok = ~_dilate(ex, 3)
        ok[:EDGE] = ok[-EDGE:] = False  # one-sided differences at the ends of the run
        jerk_max = max(jerk_max, float(np.max(np.abs(jerk[ok[1:-1]]), initial=0.0)))
        decel_max = max(decel_max, float(np.max(-acc[ok[1:] & ok[:-1]], initial=0.0)))
        lat_max = max(lat_max, float(np.max(np.abs(lat[ok]), initial=0.0)))
        latj_max = max(latj_max, float(np.max(np.abs(lat_jerk[ok]), initial=0.0)))
    return MotionStats(max_long_jerk=round(jerk_max, 4), max_lat_accel=round(lat_max, 4),
                       max_lat_jerk=round(latj_max, 4), max_long_decel=round(decel_max, 4),
                       lane_change_s=[None if d is None else round(d, 4) for d in durations],
                       emergency_steps=left_out)
