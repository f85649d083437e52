"""The planner parts of the physical preset: lateral limits, RSS rows at every stage, the
brake release near a standstill (docs/deviations.md#lateral-limits, #rss-rows, #smooth-stop)."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from platoonlc.config import preset_config
from platoonlc.coordination.perception import Predictions, Snapshot, front_bound
from platoonlc.models.vehicle import euler_step, rss_stopping_distance
from platoonlc.planning.mpc import Mode, MPCPlanner, PlanRequest
from platoonlc.planning.problem import NG_STAGE, NX, Layout, symbolic_problem

PHYS = preset_config("default")
N = PHYS.planner.horizon
DT = PHYS.planner.dt


def planner(**vehicle) -> MPCPlanner:
    return MPCPlanner(PHYS.planner, dataclasses.replace(PHYS.vehicle, **vehicle))


def request(z, u, mode, y_des, v_des, **kw):
    return PlanRequest(z0=np.asarray(z, float), u_prev=np.asarray(u, float), mode=mode,
                       y_des=y_des, v_des=v_des, kappa=np.zeros(N),
                       front_ub=kw.pop("front_ub", np.full(N + 1, np.inf)),
                       ey_lb=-0.9, ey_ub=4.7, **kw)


def test_a_lane_change_at_speed_keeps_the_lateral_limits():
    # At 25 m/s the steering may change by at most dt 3.5 L / v^2 a step and turn at most
    # atan(3 L / v^2): the plan's lateral acceleration and jerk from steering stay within.
    p = planner()
    v, wb = 25.0, PHYS.vehicle.wheelbase
    res = p.solve(request([0.0, 0.0, 0.0, v], [0.0, 0.0], Mode.LC, 3.8, v))
    assert res.success, res.status
    delta = res.inputs[:, 1]
    speed = res.states[:-1, 3]
    lat = speed**2 * np.tan(delta) / wb
    lat_jerk = speed**2 * np.diff(np.r_[0.0, delta]) / DT / wb
    assert np.abs(lat).max() <= 3.0 * 1.02
    assert np.abs(lat_jerk).max() <= 3.5 * 1.02
    assert res.states[-1, 1] == pytest.approx(3.8, abs=1e-3)
    # Without the limits the same plan steers harder.
    free = planner(lat_accel_max=np.inf, lat_jerk_max=np.inf).solve(
        request([0.0, 0.0, 0.0, v], [0.0, 0.0], Mode.LC, 3.8, v))
    assert np.abs(np.diff(np.r_[0.0, free.inputs[:, 1]])).max() > \
        np.abs(np.diff(np.r_[0.0, delta])).max() * 1.2


def test_rss_rows_at_every_stage_known_answer():
    # Stage k's row is s_k + rss_stop(v_k, a_k): at s 5, v 10 m/s, a +1 m/s^2 it is
    # 5 + 10 rho + rho^2 / 2 + (10 + rho)^2 / (2 b_own).
    pp = PHYS.planner
    prob = symbolic_problem(pp)
    lay = Layout(pp.horizon)
    w = np.zeros(lay.nw)
    for k in range(pp.horizon + 1):
        w[lay.x_idx(k)] = [5.0, 0.0, 0.0, 10.0, 0.0, 0.0, 5.0]
    for k in range(pp.horizon):
        w[lay.u_idx(k)] = [1.0, 0.0, 0.0]
    p = np.zeros(lay.np)
    p[4:6] = 2.235, 2.235
    g = ca.Function("g", [prob.w, prob.p], [prob.g])(w, p).full().ravel()
    row = g[3 * NG_STAGE + NX + 2]
    assert row == pytest.approx(5.0 + rss_stopping_distance(10.0, 1.0, pp.response_time,
                                                            pp.rss_brake))


def test_front_bound_credits_each_leader_its_own_worst_case_braking():
    # An NPC (9 m/s^2) and a CAV (8 m/s^2) ahead, both at 10 m/s: every stage's bound is
    # the leader's predicted position plus v^2 / (2 b) minus d_safe, the nearer one binding.
    n = 4
    snap = Snapshot(s=np.array([0.0, 20.0, 22.0]), e_y=np.zeros(3), e_psi=np.zeros(3),
                    v=np.full(3, 10.0), a=np.zeros(3), delta=np.zeros(3),
                    length=np.full(3, 4.0), width=np.full(3, 2.0),
                    is_cav=np.array([True, False, True]), cav_index=np.array([1, 0, 2]))
    t = DT * np.arange(n + 1)
    pred = Predictions(s=snap.s[:, None] + 10.0 * t, e_y=np.zeros((3, n + 1)),
                       v=np.full((3, n + 1), 10.0))
    brake = np.where(snap.is_cav, 8.0, 9.0)
    out = front_bound(0, np.array([1, 2]), snap, pred, 2.0, brake, every_stage=True)
    npc = 20.0 + 10.0 * t + 100.0 / 18.0 - 6.0
    cav = 22.0 + 10.0 * t + 100.0 / 16.0 - 6.0
    assert out == pytest.approx(np.minimum(npc, cav))
    plain = front_bound(0, np.array([1, 2]), snap, pred, 2.0, brake)
    assert plain[1:-1] == pytest.approx(20.0 + 10.0 * t[1:-1] - 6.0)


def test_a_car_braking_too_hard_for_its_speed_may_release_its_brakes():
    # 1.2 m/s at -2.6 m/s^2: at 2 m/s^3 the brake is off only after 1.7 m/s of speed, so no
    # plan keeps v >= 0 at the jerk bound. The release lets the plan stop.
    p = planner()
    res = p.solve(request([0.0, 0.0, 0.0, 1.2], [-2.6, 0.0], Mode.LK, 0.0, 10.0,
                          front_ub=np.full(N + 1, 3.0)))
    assert res.success, res.status
    assert res.states[:, 3].min() >= -1e-6
    assert res.inputs[0, 0] > -2.6 + 0.1 + 1e-6  # faster than the jerk bound alone


def test_closed_loop_lane_change_in_the_plant_is_smooth():
    # The planner driving the plant alone along a lane change at 14 m/s: the timed path
    # takes over 3 s from 10 to 90 %, and the kinematic prediction stays close.
    from platoonlc.models.plant import Plant
    p = planner()
    plant = Plant(PHYS.plant, [(2.235, 2.235)], np.array([[0.0], [0.0], [0.0], [14.0]]),
                  np.zeros(1))
    z, u = np.array([0.0, 0.0, 0.0, 14.0]), np.zeros(2)
    y_path = []
    for k in range(160):
        tau = np.clip((k + np.arange(N + 1)) * DT / 6.0, 0.0, 1.0)
        y_ref = 3.8 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        res = p.solve(request(z, u, Mode.LC if k < 140 else Mode.LK, 3.8, 14.0,
                              y_ref=y_ref if k < 140 else None))
        assert res.success, res.status
        u = res.inputs[0]
        z_kin = euler_step(z, u, 0.0, DT, 2.235, 2.235)
        z = plant.step(u[:, None], lambda _s: 0.0, DT)[:, 0]
        assert abs(z[1] - z_kin[1]) < 0.02
        y_path.append(z[1])
    y = np.array(y_path) / 3.8
    t10, t90 = np.argmax(y >= 0.1) * DT, np.argmax(y >= 0.9) * DT
    assert t90 - t10 >= 3.0
    assert y[-1] == pytest.approx(1.0, abs=0.02)


def test_a_smooth_stop_eases_off_the_brakes_before_the_car_stands():
    # In closed loop from 3 m/s with the stopping bound 3 m ahead: the plan must stop. With
    # planner.smooth_stop the applied jerk stays within 2 m/s^3 down to the standstill;
    # without it the car brakes at a_min into v = 0 and the brake release jolts (30 m/s^3).
    def largest_jerk(smooth: bool) -> float:
        p = MPCPlanner(dataclasses.replace(PHYS.planner, smooth_stop=smooth), PHYS.vehicle)
        z, u = np.array([0.0, 0.0, 0.0, 3.0]), np.zeros(2)
        acc = [0.0]
        for _ in range(120):
            res = p.solve(request(z, u, Mode.LK, 0.0, 10.0, front_ub=np.full(N + 1, 3.0)))
            assert res.success, res.status
            u = res.inputs[0]
            acc.append(u[0])
            z = euler_step(z, u, 0.0, DT, 2.235, 2.235)
            z[3] = max(z[3], 0.0)
        assert z[3] < 0.1
        return float(np.abs(np.diff(acc)).max() / DT)
    assert PHYS.planner.smooth_stop
    assert largest_jerk(True) <= 2.0 + 1e-6
    assert largest_jerk(False) > 10.0


def test_the_qp_rescue_option_reaches_ipopt_only_for_lk_and_gr():
    # planner.rti_rescue_qp marks the LK and GR solves for the IPOPT rescue of a failed QP;
    # LC solves (most of them trials, infeasible in the NLP too) never are.
    seen = []
    p = MPCPlanner(dataclasses.replace(PHYS.planner, rti_rescue_qp=True), PHYS.vehicle)
    p.recorder = lambda mode, data: seen.append((mode, data.rescue_qp))
    p.solve(request([0.0, 0.0, 0.0, 10.0], [0.0, 0.0], Mode.LK, 0.0, 10.0))
    p.solve(request([0.0, 0.0, 0.0, 10.0], [0.0, 0.0], Mode.LC, 3.8, 10.0), commit=False)
    assert seen == [(Mode.LK, True), (Mode.LC, False)]
    off = MPCPlanner(dataclasses.replace(PHYS.planner, rti_rescue_qp=False), PHYS.vehicle)
    off.recorder = lambda mode, data: seen.append((mode, data.rescue_qp))
    off.solve(request([0.0, 0.0, 0.0, 10.0], [0.0, 0.0], Mode.LK, 0.0, 10.0))
    assert seen[-1] == (Mode.LK, False)


def test_the_steering_acceleration_row_known_answer():
    # With vehicle.steer_accel_max the state carries the last steering change and each
    # stage has the row (delta_k - delta_prev_k) - ddelta_prev_k, after its ACC row.
    pp = PHYS.planner
    lay = Layout(pp.horizon, steer_accel=True)
    assert (lay.nx, lay.n_path, lay.ng_stage) == (NX + 1, 4, NX + 5)
    prob = symbolic_problem(pp, steer_accel=True)
    w = np.zeros(lay.nw)
    for k in range(pp.horizon + 1):
        w[lay.x_idx(k)] = [0.0, 0.0, 0.0, 10.0, 0.0, 0.02, 0.0, 0.01]
    for k in range(pp.horizon):
        w[lay.u_idx(k)] = [0.0, 0.05, 0.0]
    p = np.zeros(lay.np)
    p[4:6] = 2.235, 2.235
    g = ca.Function("g", [prob.w, prob.p], [prob.g])(w, p).full().ravel()
    assert g[2 * lay.ng_stage + lay.nx + 3] == pytest.approx(0.05 - 0.02 - 0.01)
    # the carried state's dynamics: ddelta_prev_{k+1} = delta_k - delta_prev_k
    assert g[2 * lay.ng_stage + NX] == pytest.approx(0.01 - (0.05 - 0.02))


def test_a_plan_turning_back_eases_its_steering_rate_off():
    # Steering left at the rate bound (0.3 rad/s) while the lane is to the right: the plan
    # may not reverse the steering rate at once, its steering acceleration stays within
    # vehicle.steer_accel_max from the last steering change on; without the bound it does.
    def second_differences(**vehicle):
        p = planner(**vehicle)
        change = 0.3 * DT
        res = p.solve(request([0.0, 0.3, 0.02, 8.0], [0.0, 0.05], Mode.LK, 0.0, 8.0,
                              ddelta_prev=change))
        assert res.success, res.status
        delta = np.r_[0.05 - change, 0.05, res.inputs[:, 1]]
        return np.abs(np.diff(delta, 2))
    q = PHYS.vehicle.steer_accel_step(DT)
    assert PHYS.vehicle.steer_accel_max == 1.0
    assert second_differences().max() <= q * (1 + 1e-3)
    assert second_differences(steer_accel_max=np.inf).max() > 3 * q


def test_the_brake_release_known_answer():
    # Braking at -2 m/s^2 at 0.5 m/s with 0.1 m/s^2 a step (2 m/s^3 at 20 Hz): releasing at
    # the bound loses a^2 / (2 j) = 1 m/s, more speed than the car has, so the bound widens
    # to 1.5 a^2 dt / (2 (v + a dt)) a step; at 5 m/s it stays; standing, it is |a|.
    from platoonlc.planning.mpc import STOP_RELEASE_MARGIN, release_step

    need = 4.0 * DT / (2.0 * (0.5 - 2.0 * DT))
    assert release_step(-2.0, 0.5, DT, 0.1) == pytest.approx(STOP_RELEASE_MARGIN * need)
    assert release_step(-2.0, 5.0, DT, 0.1) == 0.1
    assert release_step(0.5, 0.1, DT, 0.1) == 0.1  # not braking
    assert release_step(-1.0, 0.0, DT, 0.1) == pytest.approx(STOP_RELEASE_MARGIN * 1.0)


def test_a_car_that_must_stop_with_its_wheels_turned_can_keep_its_lateral_funnel():
    # After an aborted lane change (synthetic-0114 under SUMO's Krauss drivers): 0.83 m
    # beyond the OL centre, wheels at 0.32 rad, 3.2 m/s, a leader standing 10 m ahead.
    # The funnel's turn-back rollout brakes as a plan may (the smooth stop, at the rollout's
    # own speed), so its e_y bound is within the plan's reach; a rollout that stood still
    # at once bounded e_y a few millimetres tighter than any plan could stay, and every
    # solve failed while the CAV drifted towards the TL on its old plan.
    p = planner()
    z, u = np.array([0.0, 0.83, -0.01, 3.2]), np.array([1.0, 0.316])
    lay = p._lay
    x0 = np.concatenate([z, u, [0.0], [-0.0075]])
    w = np.empty(lay.nw)
    w[p._xi], w[p._ui] = p._rollout(x0, np.zeros(N), DT, None)
    acc = w[p._ui[:, 0]]
    jerk = PHYS.vehicle.da_max  # the brake release bound [m/s^3]
    assert w[p._xi[-1, 3]] < 0.5  # the rollout brakes to walking pace within the horizon
    assert np.all(np.abs(np.diff(np.r_[u[0], acc])) <= jerk * DT + 1e-9)
    res = p.solve(request(z, u, Mode.LK, 0.0, 7.7, front_ub=np.full(N + 1, 10.0),
                          ddelta_prev=-0.0075))
    assert res.success, res.status
