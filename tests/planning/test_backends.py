"""The fast backend (real-time SQP + HPIPM) against the IPOPT reference on the same NLPs."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.planning.backends import NLPData, RTIBackend, make_backend
from platoonlc.planning.mpc import Mode, MPCPlanner, PlanRequest

CFG = Config()
N = CFG.planner.horizon
FREE = np.full(N + 1, np.inf)


def recorded(mode: Mode, v0: float, front_ub=FREE) -> NLPData:
    """The NLP data a planner hands to its backend for one request."""
    out = []
    planner = MPCPlanner(dataclasses.replace(CFG.planner, solver="ipopt"), CFG.vehicle)
    planner.recorder = out.append
    planner.solve(PlanRequest(z0=np.array([0.0, 0.0, 0.0, v0]), u_prev=np.zeros(2), mode=mode,
                              y_des=3.8 if mode is Mode.LC else 0.0, v_des=16.0,
                              kappa=np.zeros(N), front_ub=front_ub, ey_lb=-0.9, ey_ub=4.7))
    return out[0]


def leader_bound(v0: float) -> np.ndarray:
    k = np.arange(N + 1) * CFG.planner.dt
    ub = 25.0 + 10.0 * k - 6.47
    ub[N - 1] += 10.0**2 / (2 * CFG.planner.terminal_brake)
    return ub


CASES = {
    "LK free road": (Mode.LK, 12.0, FREE),
    "LK behind a slower leader": (Mode.LK, 14.0, leader_bound(14.0)),
    "LC from a standing start of the manoeuvre": (Mode.LC, 15.0, FREE),
}


@pytest.mark.parametrize("case", CASES)
def test_fast_agrees_with_ipopt(case):
    data = recorded(*CASES[case])
    ref = make_backend(CFG.planner, CFG.vehicle, "ipopt").solve(data)
    fast = make_backend(CFG.planner, CFG.vehicle, "fast").solve(data)
    assert ref.converged and fast.converged
    lay_u0 = slice(6, 8)  # [a_0, delta_0]
    assert np.max(np.abs(fast.w[lay_u0] - ref.w[lay_u0])) < 5e-3
    assert abs(fast.f - ref.f) <= 1e-2 * max(abs(ref.f), 1.0)
    assert fast.violation <= CFG.planner.rti_tol


def test_fast_results_do_not_depend_on_earlier_solves():
    """The QP interface keeps state between buffered calls unless handled; a reused
    backend must give exactly what a fresh one gives."""
    a, b = recorded(Mode.LK, 12.0), recorded(Mode.LC, 15.0)
    shared = RTIBackend(CFG.planner, CFG.vehicle)
    first_a = shared.solve(a)
    shared.solve(b)
    again_a = shared.solve(a)
    fresh_b = RTIBackend(CFG.planner, CFG.vehicle).solve(b)
    np.testing.assert_array_equal(first_a.w, again_a.w)
    np.testing.assert_allclose(shared.solve(b).w, fresh_b.w, rtol=0, atol=1e-12)


def test_one_iteration_from_a_converged_plan_is_enough():
    data = recorded(Mode.LK, 12.0)
    fast = make_backend(CFG.planner, CFG.vehicle, "fast")
    sol = fast.solve(data)
    again = fast.solve(dataclasses.replace(data, w0=sol.w))
    assert again.converged and again.iterations == 1
    np.testing.assert_allclose(again.w, sol.w, atol=1e-3)
