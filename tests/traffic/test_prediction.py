"""The NPC prediction of eq. (3): mean and variance."""

import numpy as np
import pytest

from platoonlc.traffic.prediction import predict_npc


def test_mean_is_constant_speed_and_variance_grows():
    p = predict_npc(100.0, 0.0, 12.0, 0.0, 0.05, 40, 0.2)
    np.testing.assert_allclose(p.s_mean, 100.0 + 12.0 * 0.05 * np.arange(41))
    assert p.s_var[0] == 0.0 and np.all(np.diff(p.s_var) >= 0)
    assert p.v_var[40] == pytest.approx(40 * 0.05**2 * 0.2)
    assert p.s_var[40] == pytest.approx(0.05**4 * 0.2 * 39 * 40 * 79 / 6)


def test_monte_carlo_agrees_with_the_variance():
    rng = np.random.default_rng(1)
    dt, n, sigma2 = 0.05, 40, 0.2
    w = rng.normal(0.0, np.sqrt(sigma2), size=(20000, n))
    v = 10.0 + dt * np.cumsum(np.c_[np.zeros(20000), w[:, :-1]], axis=1)
    s = dt * np.cumsum(v, axis=1)
    p = predict_npc(0.0, 0.0, 10.0, 0.0, dt, n, sigma2)
    assert np.var(s[:, -1]) == pytest.approx(p.s_var[-1], rel=0.05)


def test_vectorised_over_npcs():
    p = predict_npc(np.array([0.0, 50.0]), np.zeros(2), np.array([10.0, 5.0]), 0.0, 0.1, 5, 0.2)
    assert p.s_mean.shape == (2, 6)
    assert p.s_mean[1, -1] == pytest.approx(52.5)


def test_an_npc_moving_sideways_is_predicted_into_the_lane_it_enters():
    from platoonlc.coordination.perception import Snapshot, occupies, predict_all
    from platoonlc.models.road import Road

    road = Road()  # the TL left of the OL, centred at tl_offset
    tl = road.tl_offset
    n, dt = 40, 0.05
    # Row 0: an NPC in the TL heading for the OL at 1 m/s sideways; row 1: a lane keeper in
    # the TL; row 2: one drifting at 0.1 m/s (sway, below the threshold).
    v = np.array([10.0, 10.0, 10.0])
    e_psi = np.array([-np.arcsin(1.0 / 10.0), 0.0, -np.arcsin(0.1 / 10.0)]) * np.sign(tl)
    snap = Snapshot(s=np.array([50.0, 80.0, 110.0]), e_y=np.full(3, tl), e_psi=e_psi, v=v,
                    a=np.zeros(3), delta=np.zeros(3), length=np.full(3, 4.5),
                    width=np.full(3, 1.9), is_cav=np.zeros(3, bool), cav_index=np.zeros(3, int))
    pred = predict_all(snap, None, 0, n, dt, road, 0.2, lc_v_lat=0.3)
    # moving on at 1 m/s: 2 m across in the 2-s horizon, towards the OL centre
    np.testing.assert_allclose(pred.e_y[0], tl - np.sign(tl) * np.arange(n + 1) * dt,
                               atol=1e-9)
    np.testing.assert_array_equal(pred.e_y[1:], tl)  # the others keep their lane
    ol = road.lane_bounds(0.0)
    assert occupies(pred, np.arange(3), snap.width, ol).tolist() == [True, False, False]
    # Eq. (3) as printed: every NPC keeps its offset.
    pred = predict_all(snap, None, 0, n, dt, road, 0.2, lc_v_lat=0.0)
    np.testing.assert_array_equal(pred.e_y, tl)
    # The move stops at the lane's centre (and at the road's edge lanes).
    long = predict_all(snap, None, 0, 200, dt, road, 0.2, lc_v_lat=0.3)
    assert long.e_y[0, -1] == 0.0 and np.all(np.abs(long.e_y[0]) <= abs(tl))


def test_the_chance_margin_is_z_times_the_predicted_spread_and_tightens_the_rows():
    from platoonlc.coordination.perception import Snapshot, front_bound, predict_all, rear_bound
    from platoonlc.coordination.v2v import V2VBus
    from platoonlc.models.road import Road

    road = Road()
    n, dt, sigma2, risk = 40, 0.05, 0.2, 0.05
    # Row 0: the CAV (me); row 1: an NPC ahead of it; row 2: one behind it; same lane.
    snap = Snapshot(s=np.array([50.0, 80.0, 20.0]), e_y=np.zeros(3), e_psi=np.zeros(3),
                    v=np.full(3, 10.0), a=np.zeros(3), delta=np.zeros(3),
                    length=np.full(3, 4.5), width=np.full(3, 1.9),
                    is_cav=np.array([True, False, False]), cav_index=np.array([1, 0, 0]))

    bus = V2VBus()  # no plan shared yet: the CAV at constant speed
    mean = predict_all(snap, bus, 0, n, dt, road, sigma2)
    risky = predict_all(snap, bus, 0, n, dt, road, sigma2, risk=risk)
    assert mean.s_margin is None
    z = 1.6448536269514722  # the 95 % quantile of the standard normal
    std = np.sqrt(predict_npc(80.0, 0.0, 10.0, 0.0, dt, n, sigma2).s_var)
    np.testing.assert_allclose(risky.s_margin[1], z * std)
    np.testing.assert_array_equal(risky.s_margin[0], 0.0)  # a CAV's plan is known
    # z sqrt(dt^4 sigma2 (N - 1) N (2N - 1) / 6) at N = 40: 0.26 m at 2 s
    assert risky.s_margin[1, -1] == pytest.approx(0.2636, abs=1e-4)
    rows = np.array([1, 2])
    np.testing.assert_allclose(front_bound(0, rows, snap, risky, 2.0),
                               front_bound(0, rows, snap, mean, 2.0) - z * std)
    np.testing.assert_allclose(rear_bound(0, rows, snap, risky, 2.0),
                               rear_bound(0, rows, snap, mean, 2.0) + z * std)


def test_the_compiled_mean_gives_the_numpy_expressions_numbers_to_the_bit():
    rng = np.random.default_rng(5)
    s0, e_y, v0 = rng.uniform(0, 500, 300), rng.uniform(-4, 4, 300), rng.uniform(0, 35, 300)
    k = np.arange(81, dtype=float)
    for kappa in (0.0, 1e-3, -2e-3):
        scale = 1.0 / (1.0 - e_y[:, None] * kappa)
        numpy_form = s0[:, None] + 0.1 * v0[:, None] * scale * k
        assert predict_npc(s0, e_y, v0, kappa, 0.1, 80, 0.2).s_mean.tobytes() == \
            numpy_form.tobytes()
