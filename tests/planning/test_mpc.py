"""The MPC planner of eq. (6) against known answers, with every solver backend."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import SOLVERS, Config
from platoonlc.models.vehicle import euler_step
from platoonlc.planning.backends import QP_TOL
from platoonlc.planning.mpc import Mode, MPCPlanner, PlanRequest

CFG = Config()
N = CFG.planner.horizon
FREE = np.full(N + 1, np.inf)
ZK = np.zeros(N)

pytestmark = pytest.mark.parametrize("solver", SOLVERS)


def make_planner(solver: str, **planner) -> MPCPlanner:
    return MPCPlanner(dataclasses.replace(CFG.planner, solver=solver, **planner), CFG.vehicle)


def request(z, u, mode, y_des, v_des, **kw):
    kw.setdefault("ey_lb", -0.9)
    kw.setdefault("ey_ub", 4.7)
    return PlanRequest(z0=z, u_prev=u, mode=mode, y_des=y_des, v_des=v_des, kappa=ZK,
                       front_ub=kw.pop("front_ub", FREE), **kw)


def closed_loop(planner, z, mode, y_des, v_des, steps, **kw):
    u = np.zeros(2)
    for _ in range(steps):
        res = planner.solve(request(z, u, mode, y_des, v_des, **kw))
        assert res.success, res.status
        u = res.inputs[0]
        z = euler_step(z, u, 0.0, CFG.planner.dt, CFG.vehicle.l_f, CFG.vehicle.l_r)
    return z, u


def test_lk_on_an_empty_road_converges_to_v_des_and_the_lane_centre(solver):
    planner = make_planner(solver)
    z, _ = closed_loop(planner, np.array([0.0, 0.5, 0.02, 10.0]), Mode.LK, 0.0, 14.0, 200)
    assert z[3] == pytest.approx(14.0, abs=0.05)
    assert abs(z[1]) < 0.02 and abs(z[2]) < 0.01


def test_lc_plan_reaches_the_tl_centre_at_k_equals_n(solver):
    planner = make_planner(solver)
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 15.0]), np.zeros(2), Mode.LC, 3.8,
                                15.0))
    assert res.success
    assert res.states[N, 1] == pytest.approx(3.8, abs=1e-6)
    assert res.states[N, 2] == pytest.approx(0.0, abs=1e-6)
    assert res.states[N // 4, 1] < 3.8  # it actually moves across, not jumps


def test_lc_closed_loop_settles_in_the_target_lane(solver):
    planner = make_planner(solver)
    z, _ = closed_loop(planner, np.array([0.0, 0.0, 0.0, 15.0]), Mode.LC, 3.8, 15.0, 80)
    assert z[1] == pytest.approx(3.8, abs=0.05) and abs(z[2]) < 0.01


def test_input_and_rate_bounds_hold(solver):
    planner = make_planner(solver)
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 5.0]), np.zeros(2), Mode.LK, 0.0,
                                30.0))
    veh = CFG.vehicle
    _, da_hi, _, dd_hi = veh.step_rate_bounds(CFG.planner.dt)
    a = np.r_[0.0, res.inputs[:, 0]]
    d = np.r_[0.0, res.inputs[:, 1]]
    assert res.inputs[:, 0].max() <= veh.a_max + 1e-6
    assert np.diff(a).max() <= da_hi + 1e-6
    assert np.abs(np.diff(d)).max() <= dd_hi + 1e-6


def test_acc_constraint_keeps_d_safe_behind_a_slower_leader(solver):
    planner = make_planner(solver)
    d_safe = 2.0 + 4.47
    k = np.arange(N + 1) * CFG.planner.dt
    s_front = 30.0 + 10.0 * k
    front = s_front - d_safe
    front[N] += 10.0**2 / (2 * CFG.planner.terminal_brake)  # the terminal row
    front[0] += 10.0**2 / (2 * CFG.planner.terminal_brake)  # the brake-now row
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 12.0]), np.zeros(2), Mode.LK, 0.0,
                                20.0, front_ub=front))
    assert res.success
    assert np.all(res.states[1:N - 1, 0] - res.slack[1:N - 1] <= front[1:N - 1] + 1e-6)
    # The distance rows inside the horizon hold without slack; only the soft terminal
    # safe-stopping row may use a little.
    assert res.slack[:N - 1].max() < 1e-3
    assert res.slack[N - 1] < 0.5
    assert np.all(s_front[:N] - res.states[:N, 0] >= d_safe - 1e-3)


def test_brake_now_row_brakes_behind_a_leader_that_could_stop(solver):
    # The leader is predicted to speed away (its plan), so no distance row binds; but if it
    # braked now at b_term it would stop 16.7 m on, and a CAV 4 m/s faster, 12 m behind it,
    # could not stop in time: row 0 makes it brake at once, as hard as the rate bound lets.
    planner = make_planner(solver)
    b, d_safe = CFG.planner.terminal_brake, 2.0 + 4.47
    k = np.arange(N + 1) * CFG.planner.dt
    s_front = 12.0 + 10.0 * k + k**2
    front = s_front - d_safe
    front[N] += (10.0 + 2 * k[N]) ** 2 / (2 * b)  # the terminal row credits the stop
    front[0] = 12.0 + 10.0**2 / (2 * b) - d_safe
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 14.0]), np.zeros(2), Mode.LK, 0.0,
                                14.0, front_ub=front))
    assert res.success, res.status
    da_lo = CFG.vehicle.step_rate_bounds(CFG.planner.dt)[0]
    assert res.inputs[0, 0] == pytest.approx(max(CFG.vehicle.a_min, da_lo), abs=1e-3)
    # With the paper's rows only (planner.safe_stop_now = False) it keeps its speed.
    planner = MPCPlanner(dataclasses.replace(CFG.planner, solver=solver, safe_stop_now=False),
                         CFG.vehicle)
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 14.0]), np.zeros(2), Mode.LK, 0.0,
                                14.0, front_ub=front))
    assert res.success and res.inputs[0, 0] > -0.5


def test_closed_tl_corridor_is_infeasible_without_a_solve(solver):
    planner = make_planner(solver)
    lb = np.full(N + 1, 10.0)
    ub = np.full(N + 1, 5.0)
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 15.0]), np.zeros(2), Mode.LC, 3.8,
                                15.0, tl_lb=lb, tl_ub=ub))
    assert not res.success and res.status == "infeasible_bounds"


def test_lc_into_a_too_short_gap_is_infeasible(solver):
    planner = make_planner(solver)
    k = np.arange(N + 1) * CFG.planner.dt
    lb = -5.0 + 15.0 * k + 6.47  # rear TL car 5 m behind at the same speed
    ub = 5.0 + 15.0 * k - 6.47  # front TL car 5 m ahead
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 15.0]), np.zeros(2), Mode.LC, 3.8,
                                15.0, tl_lb=lb, tl_ub=ub))
    assert not res.success


def test_solver_detects_an_unreachable_gap_behind_consistent_bounds(solver):
    # The TL corridor is open at every stage (lb < ub: no bound check can reject it), but its
    # rear end runs away at 4 m/s^2 and the CAV can accelerate at 2: only the solve can tell.
    planner = make_planner(solver)
    t = np.arange(N + 1) * CFG.planner.dt
    lb = 0.1 + 15.0 * t + 2.0 * t**2
    ub = lb + 3.0
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 15.0]), np.zeros(2), Mode.LC, 3.8,
                                15.0, tl_lb=lb, tl_ub=ub))
    assert res.status != "infeasible_bounds", "rejected before the solver ran"
    assert not res.success and res.iterations > 0
    # The same corridor, its rear end moving at the CAV's speed, is a feasible lane change.
    res = planner.solve(request(np.array([0.0, 0.0, 0.0, 15.0]), np.zeros(2), Mode.LC, 3.8,
                                15.0, tl_lb=-8.0 + 15.0 * t, tl_ub=8.0 + 15.0 * t))
    assert res.success


def test_gr_tracks_the_gap_to_the_reference(solver):
    planner = make_planner(solver)
    z, u = np.array([0.0, 0.0, 0.0, 14.0]), np.zeros(2)
    s_ref0 = 25.0
    dt = CFG.planner.dt
    for step in range(300):
        k = np.arange(N + 1) * dt
        s_ref = s_ref0 + 14.0 * (step * dt + k)
        res = planner.solve(request(z, u, Mode.GR, 0.0, 14.0, s_ref=s_ref, d_des=10.0))
        u = res.inputs[0]
        z = euler_step(z, u, 0.0, dt, CFG.vehicle.l_f, CFG.vehicle.l_r)
    assert s_ref0 + 14.0 * 300 * dt - z[0] == pytest.approx(10.0, abs=0.3)


def test_lk_on_a_constant_curvature_road_stays_on_the_lane_centre(solver):
    kappa = 1.0 / 250.0
    planner = make_planner(solver)
    z, u = np.array([0.0, 0.3, 0.0, 12.0]), np.zeros(2)
    dt = CFG.planner.dt
    for _ in range(200):
        req = PlanRequest(z0=z, u_prev=u, mode=Mode.LK, y_des=0.0, v_des=12.0,
                          kappa=np.full(N, kappa), front_ub=FREE, ey_lb=-0.9, ey_ub=0.9)
        res = planner.solve(req)
        assert res.success, res.status
        u = res.inputs[0]
        z = euler_step(z, u, kappa, dt, CFG.vehicle.l_f, CFG.vehicle.l_r)
    assert abs(z[1]) < 0.02 and abs(z[2]) < 0.01
    # steady state steering is the curvature feed-forward atan(L kappa)
    assert u[1] == pytest.approx(np.arctan(CFG.vehicle.wheelbase * kappa), abs=2e-3)


def test_gr_that_must_brake_harder_than_a_min_does_not_weave(solver):
    # The reference is 30 m behind where the CAV stands and already stopped: the gap term
    # wants more deceleration than a_min gives. Heading costs forward progress (v cos e_psi),
    # so an unbounded planner "brakes" by steering; the funnel keeps |e_psi| <= heading_max.
    planner = make_planner(solver)
    z, u = np.array([0.0, 3.8, 0.0, 10.0]), np.zeros(2)
    dt, psi_max = CFG.planner.dt, CFG.planner.heading_max
    worst = 0.0
    for _ in range(60):
        res = planner.solve(request(z, u, Mode.GR, 3.8, 0.0, s_ref=np.full(N + 1, -30.0),
                                    d_des=0.0, ey_lb=2.9, ey_ub=4.7))
        assert res.success, res.status
        worst = max(worst, float(np.abs(res.states[:, 2]).max()))
        u = res.inputs[0]
        z = euler_step(z, u, 0.0, dt, CFG.vehicle.l_f, CFG.vehicle.l_r)
    assert worst <= psi_max + 1e-4


def test_gr_gap_term_does_not_pay_for_lost_progress(solver):
    # At the reference's speed, 15 m ahead of its slot: only the gap term wants the CAV to
    # fall back. It counts the distance driven, so weaving buys nothing and the plans stay on
    # the lane centre (with the gap on s they wove up to the heading bound, left and right on
    # alternate steps: the steering chatter of docs/solver.md).
    planner = make_planner(solver)
    z, u = np.array([0.0, 3.8, 0.0, 10.0]), np.zeros(2)
    weave = 0.0
    for _ in range(40):
        s_ref = z[0] - 15.0 + 10.0 * CFG.planner.dt * np.arange(N + 1)
        res = planner.solve(request(z, u, Mode.GR, 3.8, 10.0, s_ref=s_ref, d_des=0.0,
                                    ey_lb=2.9, ey_ub=4.7))
        assert res.success, res.status
        weave = max(weave, float(np.abs(res.states[:, 1] - 3.8).max()))
        u = res.inputs[0]
        z = euler_step(z, u, 0.0, CFG.planner.dt, CFG.vehicle.l_f, CFG.vehicle.l_r)
    assert weave < 0.02, f"GR plans weave {weave:.3f} m off the lane centre"


def test_lk_returns_a_large_heading_within_the_horizon(solver):
    # Right after an abort: heading 0.3 rad and steering still turned. The plan exists, stays
    # inside the heading funnel and is back within heading_max by the end of the horizon
    # (with heading_max = 0.1 rad, already by its middle).
    z0, u0 = np.array([0.0, 1.0, 0.3, 10.0]), np.array([0.0, 0.3])
    for hmax, back_by in ((CFG.planner.heading_max, N), (0.1, N // 2)):
        planner = make_planner(solver, heading_max=hmax)
        res = planner.solve(request(z0, u0, Mode.LK, 0.0, 10.0, ey_ub=2.5))
        assert res.success, res.status
        psi = np.abs(res.states[:, 2])
        bound = planner._funnel(np.concatenate([z0, u0, [0.0]]), ZK, -0.9, 2.5)[0]
        assert np.all(psi[1:] <= bound + 1e-4)
        assert psi[back_by:].max() <= hmax + 1e-4


def test_lk_right_after_an_abort_may_leave_the_lane_only_as_far_as_it_must(solver):
    # Heading 0.33 rad towards the lane edge, 0.1 m from it: the next position alone is
    # outside the lane, so the lane cannot bound e_y; the funnel widens it to the least
    # excursion, and the plan turns back into the lane.
    planner = make_planner(solver)
    z, u = np.array([0.0, 0.84, 0.329, 9.3]), np.array([1.4, 0.36])
    res = planner.solve(request(z, u, Mode.LK, 0.0, 9.3, ey_lb=-0.95, ey_ub=0.95))
    assert res.success, res.status
    assert res.states[1, 1] > 0.95
    assert res.states[-1, 1] < res.states[:, 1].max()


def test_lateral_funnel_cannot_be_ridden_out_of_the_lane(solver):
    # The cost pulls the CAV 2 m beyond its lane edge (as when it holds a position outside
    # its lane): it may not get there by re-widening the bound step after step.
    planner = make_planner(solver)
    z, u = np.array([0.0, 0.9, 0.1, 10.0]), np.zeros(2)
    x0 = np.concatenate([z, u, [0.0]])  # sigma_0 = s_0 = 0
    unavoidable = planner._funnel(x0, ZK, -0.95, 0.95)[2].max()
    worst = 0.0
    for _ in range(60):
        res = planner.solve(request(z, u, Mode.LK, 3.0, 10.0, ey_lb=-0.95, ey_ub=0.95))
        assert res.success, res.status
        u = res.inputs[0]
        z = euler_step(z, u, 0.0, CFG.planner.dt, CFG.vehicle.l_f, CFG.vehicle.l_r)
        worst = max(worst, z[1])
    assert unavoidable < 1.2
    assert worst <= unavoidable + 1e-6


def test_lk_and_gr_qps_get_the_configured_tolerance_and_lc_qps_the_tight_one(solver):
    """An LC QP's convergence is LC_feasible's answer, so its tolerance stays QP_TOL
    whatever planner.qp_tol_comp says; LK and GR QPs get planner.qp_tol_comp."""
    seen = {}
    planner = make_planner(solver, qp_tol_comp=1e-4)
    planner.recorder = lambda mode, data: seen.setdefault(mode, data.qp_tol_comp)
    z = np.array([0.0, 0.0, 0.0, 12.0])
    for mode, y_des in ((Mode.LK, 0.0), (Mode.GR, 0.0), (Mode.LC, 3.8)):
        planner.solve(request(z, np.zeros(2), mode, y_des, 15.0,
                              s_ref=np.arange(N + 1) * 0.6 + 30.0))
    assert seen == {Mode.LK: 1e-4, Mode.GR: 1e-4, Mode.LC: QP_TOL}
