"""Motion figures from a trajectory alone (simulation.motion), against known answers."""

import numpy as np
import pandas as pd
import pytest

from platoonlc.simulation.motion import lane_change_duration, motion_stats

DT = 0.05


def lane_change_log(duration=4.0, v=20.0, span=3.8, t_end=8.0):
    """One CAV changing lanes along a quintic at constant speed (x along the road)."""
    t = np.arange(0.0, t_end, DT)
    tau = np.clip((t - 1.0) / duration, 0.0, 1.0)
    y = span * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    x = v * t
    n = t.size
    return pd.DataFrame({"t": t, "vehicle_id": 1, "role": "cav", "cav_index": 1, "x": x,
                         "y": y, "e_y": y, "v": np.full(n, v)})


def test_a_quintic_lane_change_has_its_textbook_peaks():
    # Peak lateral acceleration 5.77 D / T^2, 10-90 % in 0.51 T.
    m = motion_stats(lane_change_log(), DT, 3.8)
    assert m.max_lat_accel == pytest.approx(5.7735 * 3.8 / 16, rel=0.03)
    assert m.lane_change_s[0] == pytest.approx(0.509 * 4.0, abs=DT)
    assert m.max_long_jerk == 0.0 and m.emergency_steps == 0


def test_a_weave_has_its_lateral_acceleration_and_jerk():
    # y = Y sin(w t) at 30 m/s: lateral acceleration Y w^2, lateral jerk Y w^3 (the slope
    # stays below 0.02, so the path's own curvature is y'' to 0.1 %); the longitudinal
    # jerk from a speed ramp of 1 m/s^2 is 0.
    t = np.arange(0.0, 20.0, DT)
    w, amp, v = 1.2, 0.4, 30.0
    log = pd.DataFrame({"t": t, "vehicle_id": 1, "role": "cav", "cav_index": 1,
                        "x": v * t, "y": amp * np.sin(w * t), "e_y": amp * np.sin(w * t),
                        "v": v + 1.0 * t})
    m = motion_stats(log, DT, 3.8)
    assert m.max_lat_accel == pytest.approx(amp * w**2, rel=0.02)
    assert m.max_lat_jerk == pytest.approx(amp * w**3, rel=0.02)
    assert m.max_long_jerk == pytest.approx(0.0, abs=1e-6)
    assert m.lane_change_s == [None]


def test_emergency_samples_are_left_out_and_counted():
    log = lane_change_log(duration=1.0)
    emergency = np.zeros((len(log), 1), bool)
    emergency[20:60] = True  # over the whole lateral move (t = 1 .. 2 s) and its settling
    m = motion_stats(log, DT, 3.8, emergency)
    assert m.emergency_steps == 40 + 20
    assert m.max_lat_accel < 0.5  # what is left is the straight driving
    full = motion_stats(log, DT, 3.8)
    assert full.max_lat_accel == pytest.approx(5.7735 * 3.8, rel=0.05)


def test_lane_change_duration_none_without_a_crossing_or_before_it_ends():
    t = np.arange(0.0, 5.0, DT)
    assert lane_change_duration(t, np.zeros(t.size), 3.8) is None
    assert lane_change_duration(t, np.linspace(0.0, 2.5, t.size), 3.8) is None
    # A move back to the starting lane is timed too.
    assert lane_change_duration(t, np.linspace(3.8, 0.0, t.size), 3.8) == pytest.approx(
        0.8 * 5.0, abs=2 * DT)
