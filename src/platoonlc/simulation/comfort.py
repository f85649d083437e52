"""Ride comfort of the CAVs: what a passenger feels, from the applied inputs of a run.

All figures are over every CAV and every step of a run, from the inputs the CAVs applied
(piecewise constant over a step of ``dt``):

* jerk ``(a_k - a_{k-1}) / dt`` [m/s^3], the first step against a = 0 (scenes start in
  steady state); its largest magnitude and its root mean square;
* steering rate ``(delta_k - delta_{k-1}) / dt`` [rad/s], its largest magnitude;
* lateral acceleration of the kinematic bicycle ``v^2 tan(delta) / (l_f + l_r)`` [m/s^2]
  (speed times yaw rate), its largest magnitude;
* acceleration reversals: how often a(t) changes direction by more than a threshold
  [m/s^2] (a zig-zag count with hysteresis: a reversal counts once a(t) has moved back by
  the threshold from its last extreme value), summed over the CAVs. Stop-and-go traffic
  makes a few; input chatter makes one a step (a CAV that flips between +1 and -1 m/s^2);
* chatter: the reversals of a(t) (threshold as above) and of delta(t) (its own threshold
  [rad]) that come within a short window [s] of the previous one, i.e. inputs that flip
  faster than a driver or any traffic would make them (traffic reverses in seconds).

:func:`input_difference` measures how far two runs' CAV inputs are apart (the fast
backend's closed loop against the IPOPT reference, say).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class ComfortStats:
    """Comfort figures of one run (see the module docstring).

    Attributes:
        max_jerk: largest |jerk| of any CAV [m/s^3].
        rms_jerk: root mean square jerk over all CAVs and steps [m/s^3].
        max_steer_rate: largest |d delta / dt| [rad/s].
        max_lat_accel: largest |lateral acceleration| [m/s^2].
        accel_reversals: acceleration reversals larger than the threshold, all CAVs [-].
        accel_reversals_per_cav: the same per CAV, CAV 1 first [-].
        accel_chatter: acceleration reversals within the chatter window of the previous
            one, all CAVs [-].
        steer_chatter: steering reversals (by more than the steering threshold) within the
            chatter window of the previous one, all CAVs [-].
    """

    max_jerk: float
    rms_jerk: float
    max_steer_rate: float
    max_lat_accel: float
    accel_reversals: int
    accel_reversals_per_cav: list
    accel_chatter: int
    steer_chatter: int

    def to_dict(self) -> dict:
        return asdict(self)


def reversal_steps(x: np.ndarray, threshold: float) -> list[int]:
    """Indices at which the sequence ``x`` has reversed direction by more than
    ``threshold`` (hysteresis).

    The first move by more than the threshold sets the direction and is no reversal; from
    then on, every move back by more than the threshold from the last extreme counts one,
    at the index where the move back exceeds the threshold.
    """
    x = np.asarray(x, float)
    steps: list[int] = []
    if x.size < 2:
        return steps
    direction = 0
    hi = lo = float(x[0])
    for k, value in enumerate(x[1:], start=1):
        if direction == 0:
            hi, lo = max(hi, value), min(lo, value)
            if hi - value > threshold:
                direction, lo = -1, value
            elif value - lo > threshold:
                direction, hi = 1, value
        elif direction == 1:
            if value > hi:
                hi = value
            elif hi - value > threshold:
                steps.append(k)
                direction, lo = -1, value
        else:
            if value < lo:
                lo = value
            elif value - lo > threshold:
                steps.append(k)
                direction, hi = 1, value
    return steps


def reversals(x: np.ndarray, threshold: float) -> int:
    """Direction changes of the sequence ``x`` by more than ``threshold`` (hysteresis)."""
    return len(reversal_steps(x, threshold))


def chatter(x: np.ndarray, threshold: float, window_steps: int) -> int:
    """Reversals of ``x`` (by more than ``threshold``) at most ``window_steps`` after the
    previous reversal."""
    return int(np.sum(np.diff(reversal_steps(x, threshold)) <= window_steps))


def comfort_stats(a: np.ndarray, delta: np.ndarray, v: np.ndarray, wheelbase: np.ndarray,
                  dt: float, threshold: float, steer_threshold: float,
                  chatter_window: float) -> ComfortStats:
    """Comfort of a run from the CAVs' applied inputs.

    Args:
        a, delta, v: arrays (steps, n_cav): acceleration [m/s^2], steering [rad] and speed
            [m/s] of each CAV at each step.
        wheelbase: l_f + l_r of each CAV [m], shape (n_cav,).
        dt: step [s].
        threshold: smallest acceleration swing that counts as a reversal [m/s^2].
        steer_threshold: smallest steering swing that counts as a reversal [rad].
        chatter_window: a reversal this soon after the previous one is chatter [s].
    """
    a = np.asarray(a, float)
    delta = np.asarray(delta, float)
    jerk = np.diff(a, axis=0, prepend=0.0) / dt
    steer_rate = np.diff(delta, axis=0, prepend=0.0) / dt
    lat = np.asarray(v, float) ** 2 * np.tan(delta) / np.asarray(wheelbase, float)[None, :]
    per_cav = [reversals(a[:, i], threshold) for i in range(a.shape[1])]
    window = int(round(chatter_window / dt))
    return ComfortStats(
        max_jerk=round(float(np.max(np.abs(jerk), initial=0.0)), 6),
        rms_jerk=round(float(np.sqrt(np.mean(jerk**2))) if jerk.size else 0.0, 6),
        max_steer_rate=round(float(np.max(np.abs(steer_rate), initial=0.0)), 6),
        max_lat_accel=round(float(np.max(np.abs(lat), initial=0.0)), 6),
        accel_reversals=int(sum(per_cav)),
        accel_reversals_per_cav=per_cav,
        accel_chatter=sum(chatter(a[:, i], threshold, window) for i in range(a.shape[1])),
        steer_chatter=sum(chatter(delta[:, i], steer_threshold, window)
                          for i in range(a.shape[1])),
    )


def input_difference(inputs_a: np.ndarray, inputs_b: np.ndarray) -> dict:
    """How far two runs' CAV inputs are apart, over the steps both have.

    Args:
        inputs_a, inputs_b: arrays (steps, n_cav, 2) of [a, delta] per step and CAV.

    Returns:
        ``rms_a`` [m/s^2] and ``max_a`` (the root mean square and the largest difference of
        the accelerations), ``rms_delta`` and ``max_delta`` [rad], ``steps`` compared.
    """
    n = min(len(inputs_a), len(inputs_b))
    d = np.asarray(inputs_a[:n], float) - np.asarray(inputs_b[:n], float)
    if d.size == 0:
        return {"steps": 0, "rms_a": None, "max_a": None, "rms_delta": None, "max_delta": None}
    return {"steps": int(n),
            "rms_a": round(float(np.sqrt(np.mean(d[..., 0] ** 2))), 6),
            "max_a": round(float(np.max(np.abs(d[..., 0]))), 6),
            "rms_delta": round(float(np.sqrt(np.mean(d[..., 1] ** 2))), 6),
            "max_delta": round(float(np.max(np.abs(d[..., 1]))), 6)}
