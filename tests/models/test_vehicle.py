"""Physics sanity of the Frenet kinematic bicycle (eq. 1) and its Euler step (eq. 2)."""

import math

import casadi as ca
import numpy as np
import pytest

from platoonlc.models.road import Road
from platoonlc.models.vehicle import VehicleParams, bicycle_rhs, euler_step, steer_toward

LF = LR = 2.235
DT = 0.05


def test_straight_constant_speed_advances_v_dt():
    z = np.array([10.0, 0.0, 0.0, 15.0])
    z1 = euler_step(z, np.array([0.0, 0.0]), 0.0, DT, LF, LR)
    np.testing.assert_allclose(z1, [10.0 + 15.0 * DT, 0.0, 0.0, 15.0])


def test_hand_integrated_step_with_heading_steering_and_accel():
    z = np.array([0.0, 0.5, 0.1, 10.0])
    u = np.array([1.0, 0.05])
    kappa = 0.0
    expected = np.array([
        0.0 + DT * 10.0 * np.cos(0.1),
        0.5 + DT * 10.0 * np.sin(0.1),
        0.1 + DT * 10.0 * np.tan(0.05) / (LF + LR),
        10.0 + DT * 1.0,
    ])
    np.testing.assert_allclose(euler_step(z, u, kappa, DT, LF, LR), expected, rtol=1e-12)


def test_curvature_terms_by_hand():
    kappa = 1.0 / 200.0
    z = np.array([0.0, 1.0, 0.0, 20.0])
    rhs = bicycle_rhs(z, np.array([0.0, 0.0]), kappa, LF, LR)
    assert rhs[0] == pytest.approx(20.0 / (1 - 1.0 * kappa))
    assert rhs[2] == pytest.approx(-20.0 * kappa / (1 - kappa))


def test_feedforward_steering_follows_a_constant_curvature_road():
    kappa = 1.0 / 150.0
    z = np.array([0.0, 0.0, 0.0, 15.0])
    delta = np.arctan((LF + LR) * kappa)
    for _ in range(400):
        z = euler_step(z, np.array([0.0, delta]), kappa, DT, LF, LR)
    assert abs(z[1]) < 1e-9 and abs(z[2]) < 1e-12
    assert z[0] == pytest.approx(400 * DT * 15.0)


def test_numpy_and_casadi_share_one_model():
    z = np.array([3.0, -0.4, 0.07, 12.0])
    u = np.array([-0.7, 0.12])
    zs, us = ca.SX.sym("z", 4), ca.SX.sym("u", 2)
    f = ca.Function("f", [zs, us], [euler_step(zs, us, 0.004, DT, LF, LR, lib=ca)])
    np.testing.assert_allclose(np.asarray(f(z, u)).ravel(),
                               euler_step(z, u, 0.004, DT, LF, LR), rtol=1e-14)
    # The planner's scalar rollouts (its heading funnel) use the same model on floats.
    scalar = euler_step(tuple(z), tuple(u), 0.004, DT, LF, LR, lib=math)
    assert all(isinstance(x, float) for x in scalar)
    np.testing.assert_allclose(scalar, euler_step(z, u, 0.004, DT, LF, LR), rtol=1e-14)


def test_vectorised_over_vehicles():
    z = np.array([[0.0, 5.0], [0.0, 3.8], [0.0, 0.0], [10.0, 20.0]])
    u = np.zeros((2, 2))
    z1 = euler_step(z, u, 0.0, DT, np.array([2.0, 3.0]), np.array([2.0, 3.0]))
    np.testing.assert_allclose(z1[0], [0.5, 6.0])


def test_bad_vehicle_params_are_rejected():
    with pytest.raises(ValueError, match="v_min"):
        VehicleParams(v_min=40.0)


def test_road_geometry():
    road = Road()
    assert road.tl_offset == 3.8
    assert road.road_bounds() == pytest.approx((-1.9, 5.7))
    with pytest.raises(ValueError, match="curvature"):
        Road(curvature=0.5)


def test_lateral_limits_bound_steering_by_speed():
    import math

    from platoonlc.models.vehicle import VehicleParams
    vp = VehicleParams(rate_bounds="per_second", lat_accel_max=3.0, lat_jerk_max=5.0)
    wb = vp.wheelbase
    d_max, rate = vp.steer_limits(np.array([20.0, 5.0, 0.0]), 0.05)
    # 3 m/s^2 at 20 m/s: atan(3 L / 400); 5 m/s^3: 0.05 * 5 L / 400 rad per step.
    assert d_max[0] == pytest.approx(math.atan(3.0 * wb / 400.0))
    assert rate[0] == pytest.approx(0.05 * 5.0 * wb / 400.0)
    # Slow, Table 2's limits hold: 0.4 rad and 0.3 rad/s (per second: 0.015 per step).
    assert d_max[1] == pytest.approx(0.4) and rate[1] == pytest.approx(0.015)
    assert rate[2] == rate[1]
    assert not VehicleParams().lateral_limited and vp.lateral_limited


def test_rss_stopping_distance_known_answer():
    from platoonlc.models.vehicle import rss_stopping_distance
    # 20 m/s, +1 m/s^2 for 0.3 s, then 8 m/s^2: 6 + 0.045 + 20.3^2 / 16.
    assert rss_stopping_distance(20.0, 1.0, 0.3, 8.0) == pytest.approx(
        6.0 + 0.045 + 20.3**2 / 16)
    # Braking already: no acceleration during the response time.
    assert rss_stopping_distance(20.0, -2.0, 0.3, 8.0) == pytest.approx(6.0 + 400 / 16)


def test_steering_towards_a_target_eases_off_in_time_and_keeps_its_bounds():
    # From 0.1 rad turning away at 0.01 rad a step, back to 0 with at most 0.015 rad a step
    # and 0.0025 rad a step^2: the change never jumps, never exceeds the rate, and the
    # steering settles at 0 without overshoot.
    delta, change, q, rate = 0.1, 0.01, 0.0025, 0.015
    path, changes = [], [change]
    for _ in range(60):
        delta, change = steer_toward(delta, change, 0.0, -rate, rate, q)
        path.append(delta)
        changes.append(change)
    steps = np.abs(np.diff(changes))
    assert steps.max() <= q + 1e-12
    assert np.abs(changes).max() <= rate + 1e-12
    assert min(path) > -q  # no overshoot beyond one step's easing
    assert abs(path[-1]) < 1e-6


def test_the_steering_limits_never_cut_off_a_steering_still_turning():
    # Turning at the rate bound with a steering-acceleration bound: the cap on |delta| and
    # the rate bound of the next steps leave room for the turn to ease off.
    vp = VehicleParams(rate_bounds="per_second", lat_accel_max=3.0, lat_jerk_max=3.5,
                       steer_accel_max=1.0)
    dt, v = 0.05, np.full(20, 20.0)
    cap, rate = vp.steer_limits(v, dt)
    cap2, rate2 = vp.steer_limits(v, dt, delta_now=float(cap[0]), ddelta_now=0.3 * dt)
    assert rate2[0] >= 0.3 * dt - vp.steer_accel_step(dt) - 1e-12  # above rate[0] here
    assert rate2[0] > rate[0]
    assert cap2.max() > cap[0]  # the steering overshoots the cap while it eases off
    assert np.all(cap2 >= cap - 1e-12)
