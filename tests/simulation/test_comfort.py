"""Comfort figures against known answers, and the closed loop as a passenger feels it."""

import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.comfort import comfort_stats, input_difference, reversals
from platoonlc.simulation.simulator import simulate

DT = 0.05


def test_reversals_count_direction_changes_beyond_the_threshold():
    assert reversals(np.array([0.0, 1.0, -1.0, 1.0, -1.0, 1.0]), 0.2) == 4  # chatter
    assert reversals(np.array([0.0, 0.1, 0.0, 0.1, 0.0]), 0.2) == 0  # below the threshold
    assert reversals(np.array([0.0, 1.0, 2.0, 3.0, 2.5, 3.0, 2.0]), 0.2) == 3
    assert reversals(np.sin(np.linspace(0.0, 4 * np.pi, 200)), 0.2) == 4
    assert reversals(np.linspace(-3.0, 2.0, 50), 0.2) == 0  # a ramp never reverses
    assert reversals(np.array([1.0]), 0.2) == 0


def test_comfort_stats_known_answer():
    # One CAV: a ramps 0 -> 1 m/s^2 in one step and back; steering 0.1 rad at 10 m/s.
    a = np.array([[0.0], [1.0], [1.0], [0.0]])
    delta = np.array([[0.0], [0.1], [0.1], [0.1]])
    v = np.full((4, 1), 10.0)
    c = comfort_stats(a, delta, v, np.array([4.0]), DT, 0.2, 0.005, 0.25)
    assert c.max_jerk == pytest.approx(20.0)
    assert c.rms_jerk == pytest.approx(np.sqrt((0 + 400 + 0 + 400) / 4))
    assert c.max_steer_rate == pytest.approx(2.0)
    assert c.max_lat_accel == pytest.approx(100.0 * np.tan(0.1) / 4.0)
    assert c.accel_reversals == 1 and c.accel_reversals_per_cav == [1]


def test_input_difference_of_two_runs():
    x = np.zeros((10, 2, 2))
    y = x.copy()
    y[:, :, 0] = 0.5
    y[3, 1, 1] = 0.02
    d = input_difference(x, y[:8])
    assert d["steps"] == 8
    assert d["rms_a"] == pytest.approx(0.5) and d["max_a"] == pytest.approx(0.5)
    assert d["max_delta"] == pytest.approx(0.02)
    assert d["rms_delta"] == pytest.approx(np.sqrt(0.02**2 / 16))  # 8 steps x 2 CAVs


@pytest.fixture(scope="module")
def demo_run():
    return simulate(builtin_scene(), "facilitator", Config())


def test_no_input_chatter_once_the_platoon_is_in(demo_run):
    # Before the fix the fast backend flipped CAV 1's acceleration between about +1 and
    # -1 m/s^2 at every step here (52 reversals > 0.2 m/s^2 in the last 5 s) and its
    # steering between +-0.009 rad (a two-cycle between mirror-image weaving plans).
    cfg = Config()
    s = demo_run.summary
    assert s.completed, "the golden demo run should complete"
    log = demo_run.log
    after = log[(log.role == "cav") & (log.t > s.completion_time_s + 1.0)]
    assert after.t.max() - after.t.min() > 4.0
    for i, d in after.groupby("cav_index"):
        n = reversals(d.a.to_numpy(), cfg.simulation.reversal_threshold)
        assert n == 0, f"CAV {i}: {n} acceleration reversals after the platoon is in"
        steer_rate = np.abs(np.diff(d.delta.to_numpy())) / DT
        assert steer_rate.max() < 0.05, f"CAV {i}: steering rate {steer_rate.max()} rad/s"


def test_facilitator_does_not_sway_in_its_lane_while_it_opens_the_gap(demo_run):
    # With the gap term on s (not the distance driven) it swung from 3.55 to 4.43 m in the
    # TL while braking in GR: any heading bought lost progress.
    cfg = Config()
    log = demo_run.log
    t1 = demo_run.summary.cav_completion_s[0]
    f = log[(log.cav_index == 1) & (log.t >= t1)]
    dev = (f.e_y - cfg.road.tl_offset).abs().max()
    assert dev <= 0.25, f"facilitator sways {dev:.2f} m off the TL centre"


def test_summary_carries_comfort_within_the_input_rate_bounds(demo_run):
    cfg = Config()
    c = demo_run.summary.comfort
    da_lo, da_hi, dd_lo, dd_hi = cfg.vehicle.step_rate_bounds(cfg.planner.dt)
    assert 0 < c.max_jerk <= max(-da_lo, da_hi) / DT + 1e-6
    assert 0 < c.max_steer_rate <= max(-dd_lo, dd_hi) / DT + 1e-6
    assert c.rms_jerk < c.max_jerk
    assert c.max_lat_accel > 0
    assert c.accel_reversals == sum(c.accel_reversals_per_cav)
    assert demo_run.cav_inputs.shape == (demo_run.summary.steps, 3, 2)
