"""The fast backend (real-time SQP + HPIPM) against the IPOPT reference on the same NLPs."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import Config, preset_config
from platoonlc.models.vehicle import euler_step
from platoonlc.planning.backends import QP_TOL, NLPData, RTIBackend, make_backend
from platoonlc.planning.mpc import Mode, MPCPlanner, PlanRequest

CFG = Config()
N = CFG.planner.horizon
FREE = np.full(N + 1, np.inf)


def recorded(mode: Mode, v0: float, front_ub=FREE) -> NLPData:
    """The NLP data a planner hands to its backend for one request."""
    out = []
    planner = MPCPlanner(dataclasses.replace(CFG.planner, solver="ipopt"), CFG.vehicle)
    planner.recorder = lambda mode, data: out.append(data)
    planner.solve(PlanRequest(z0=np.array([0.0, 0.0, 0.0, v0]), u_prev=np.zeros(2), mode=mode,
                              y_des=3.8 if mode is Mode.LC else 0.0, v_des=16.0,
                              kappa=np.zeros(N), front_ub=front_ub, ey_lb=-0.9, ey_ub=4.7))
    return out[0]


def leader_bound(v0: float) -> np.ndarray:
    k = np.arange(N + 1) * CFG.planner.dt
    ub = 25.0 + 10.0 * k - 6.47
    ub[N] += 10.0**2 / (2 * CFG.planner.terminal_brake)
    return ub


CASES = {
    "LK free road": (Mode.LK, 12.0, FREE),
    "LK behind a slower leader": (Mode.LK, 14.0, leader_bound(14.0)),
    "LC from a standing start of the manoeuvre": (Mode.LC, 15.0, FREE),
}


#: The fast backend iterated to convergence: it must find IPOPT's solution of the same NLP
#: (its QPs solved to QP_TOL too: at planner.qp_tol_comp a plan is optimal only within
#: the duality gap that tolerance leaves).
CONVERGED = dataclasses.replace(CFG.planner, rti_tol=1e-6, rti_max_iter=50)
U0 = slice(6, 8)  # [a_0, delta_0] in w


@pytest.mark.parametrize("case", CASES)
def test_fast_iterated_to_convergence_finds_the_ipopt_solution(case):
    data = dataclasses.replace(recorded(*CASES[case]), qp_tol_comp=QP_TOL)
    ref = make_backend(CFG.planner, "ipopt").solve(data)
    fast = RTIBackend(CONVERGED).solve(data)
    assert ref.converged and fast.converged, fast.status
    assert np.max(np.abs(fast.w[U0] - ref.w[U0])) < 1e-3
    assert abs(fast.f - ref.f) <= 1e-4 * max(abs(ref.f), 1.0)


@pytest.mark.parametrize("mode, y_des", [(Mode.LK, 0.0), (Mode.LC, 3.8)])
def test_real_time_closed_loop_tracks_the_ipopt_closed_loop(mode, y_des):
    """With the default real-time settings (few SQP steps per solve), the closed loop follows
    the converged IPOPT closed loop closely."""
    runs = {}
    for solver in ("ipopt", "fast"):
        planner = MPCPlanner(dataclasses.replace(CFG.planner, solver=solver), CFG.vehicle)
        z, u, traj = np.array([0.0, 0.3, 0.0, 12.0]), np.zeros(2), []
        for _ in range(60):
            res = planner.solve(PlanRequest(z0=z, u_prev=u, mode=mode, y_des=y_des,
                                            v_des=15.0, kappa=np.zeros(N), front_ub=FREE,
                                            ey_lb=-0.9, ey_ub=4.7))
            assert res.success, (solver, res.status)
            u = res.inputs[0]
            z = euler_step(z, u, 0.0, CFG.planner.dt, CFG.vehicle.l_f, CFG.vehicle.l_r)
            traj.append(z)
        runs[solver] = np.array(traj)
    gap = np.abs(runs["fast"] - runs["ipopt"]).max(axis=0)
    assert gap[0] < 0.1 and gap[1] < 0.05 and gap[2] < 0.01 and gap[3] < 0.05, gap


def test_fast_results_do_not_depend_on_earlier_solves():
    """The QP interface keeps state between buffered calls unless handled; a reused
    backend must give exactly what a fresh one gives."""
    a, b = recorded(Mode.LK, 12.0), recorded(Mode.LC, 15.0)
    shared = RTIBackend(CFG.planner)
    first_a = shared.solve(a)
    shared.solve(b)
    again_a = shared.solve(a)
    fresh_b = RTIBackend(CFG.planner).solve(b)
    np.testing.assert_array_equal(first_a.w, again_a.w)
    np.testing.assert_allclose(shared.solve(b).w, fresh_b.w, rtol=0, atol=1e-12)


@pytest.mark.parametrize("tol", [QP_TOL, CFG.planner.qp_tol_comp], ids=["tight", "default"])
def test_one_iteration_from_a_converged_plan_is_enough(tol):
    data = dataclasses.replace(recorded(Mode.LK, 12.0), qp_tol_comp=tol)
    fast = make_backend(CFG.planner, "fast")
    sol = fast.solve(data)
    again = fast.solve(dataclasses.replace(data, w0=sol.w))
    assert again.converged and again.iterations == 1
    if tol == QP_TOL:
        np.testing.assert_allclose(again.w, sol.w, atol=1e-3)
    else:
        # A QP solved to a complementarity tolerance tol stops within the duality gap it
        # allows: at most tol for each finite bound and row side.
        sides = sum(int(np.isfinite(b).sum()) for b in (data.lbx, data.ubx, data.lbg, data.ubg))
        assert abs(again.f - sol.f) <= tol * sides


def test_the_rescues_sqp_finds_ipopts_plan():
    """planner.rti_rescue_sqp: an LK solve right after an aborted lane change (heading
    out of the lane at 12 m/s) whose QP fails goes to the rescue; the fast backend's own
    SQP on the rescue's problem converges to the plan IPOPT's rescue finds, and the plan
    is taken without calling IPOPT."""
    cfg = preset_config("default")
    n = cfg.planner.horizon
    req = PlanRequest(z0=np.array([0.0, -0.85, -0.12, 12.0]), u_prev=np.array([0.4, 0.0]),
                      ddelta_prev=0.0, mode=Mode.LK, y_des=0.0, v_des=10.0,
                      kappa=np.zeros(n), front_ub=np.full(n + 1, np.inf), ey_lb=-0.95,
                      ey_ub=0.95)
    out = {k: MPCPlanner(dataclasses.replace(cfg.planner, rti_rescue_sqp=k),
                         cfg.vehicle).solve(req) for k in (0, 15)}
    assert out[0].status == "rescued" and out[0].success
    assert out[15].status == "rescued_sqp" and out[15].success
    np.testing.assert_allclose(out[15].states, out[0].states, rtol=0, atol=1e-3)
    np.testing.assert_allclose(out[15].inputs, out[0].inputs, rtol=0, atol=1e-3)


def test_a_rescue_does_not_depend_on_the_rescues_before_it():
    """The rescue's SQP solves in an HPIPM instance of its own each time: one that has run
    into rescues whose QPs blow up (the problems below, heading out of the lane at 8 m/s)
    failed the next rescue that a fresh one solves (IPOPT then took it)."""
    cfg = preset_config("default")
    n = cfg.planner.horizon

    def lk(e_y, e_psi, v):
        return PlanRequest(z0=np.array([0.0, e_y, e_psi, v]), u_prev=np.array([0.4, 0.0]),
                           ddelta_prev=0.0, mode=Mode.LK, y_des=0.0, v_des=10.0,
                           kappa=np.zeros(n), front_ub=np.full(n + 1, np.inf), ey_lb=-0.95,
                           ey_ub=0.95)

    good = lk(-0.85, -0.12, 12.0)
    first = MPCPlanner(cfg.planner, cfg.vehicle).solve(good)
    for e_psi in (-0.17, -0.12, -0.08):
        MPCPlanner(cfg.planner, cfg.vehicle).solve(lk(-0.93, e_psi, 8.0))
    MPCPlanner(cfg.planner, cfg.vehicle).solve(lk(-0.9, -0.17, 8.0))
    again = MPCPlanner(cfg.planner, cfg.vehicle).solve(good)
    assert first.status == again.status == "rescued_sqp"
    np.testing.assert_array_equal(again.states, first.states)


def test_a_rescue_margin_gives_the_lateral_funnel_an_interior():
    """planner.rti_rescue_margin: right after an aborted lane change (heading out of the
    lane, 4.9 m/s) the LK funnel touches the turn-back rollout; the QP and IPOPT's rescue
    both fail on it, and the rescue with e_y widened by 1 cm converges, to a plan back
    into the lane that keeps the problem's own bounds within rti_tol."""
    cfg = preset_config("default")
    n = cfg.planner.horizon
    req = PlanRequest(z0=np.array([0.0, -0.93, -0.17, 4.9]), u_prev=np.array([0.4, -0.02]),
                      ddelta_prev=0.0, mode=Mode.LK, y_des=0.0, v_des=10.0,
                      kappa=np.zeros(n), front_ub=np.full(n + 1, np.inf), ey_lb=-0.95,
                      ey_ub=0.95)
    out = {m: MPCPlanner(dataclasses.replace(cfg.planner, rti_rescue_margin=m),
                         cfg.vehicle).solve(req) for m in (0.0, 0.01)}
    assert out[0.0].status == "rescue_failed" and not out[0.0].success
    assert out[0.01].status == "rescued" and out[0.01].success
    e_y = out[0.01].states[:, 1]
    assert e_y[-1] > -0.95 and e_y[-1] > e_y.min()  # back into the lane
