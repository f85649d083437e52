"""The constraint rows of eq. (6) as built, evaluated at known points (no solver)."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.planning.problem import NG_STAGE, NX, Layout, symbolic_problem

CFG = Config()


def brake_now_row(**planner) -> float:
    """Row 0 (the brake-now row) at x0 = (s 0, v 10 m/s, straight), a0 = 1 m/s^2, eps 0."""
    pp = dataclasses.replace(CFG.planner, **planner)
    prob = symbolic_problem(pp)
    lay = Layout(pp.horizon)
    w = np.zeros(lay.nw)
    w[lay.x_idx(0)] = [0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0]
    w[lay.u_idx(0)] = [1.0, 0.0, 0.0]
    p = np.zeros(lay.np)
    p[4:6] = CFG.vehicle.l_f, CFG.vehicle.l_r
    g = ca.Function("g", [prob.w, prob.p], [prob.g])(w, p).full().ravel()
    return float(g[NX + 2])  # stage 0: NX dynamics rows, two rate rows, then the ACC row


def test_the_stopping_distance_counts_the_braking_ramp_only_with_a_brake_jerk():
    assert NG_STAGE == NX + 3
    s1, v1, b = 0.05 * 10.0, 10.0 + 0.05 * 1.0, CFG.planner.terminal_brake
    assert brake_now_row() == pytest.approx(s1 + v1**2 / (2 * b))
    # Built up at 2 m/s^3 from +1 m/s^2 to -3 m/s^2 it takes 2 s: 2 v1 - 2 m (a: +1 to -3
    # over 2 s, so s = v1 t + t^2/2 - t^3/3) to the ramp's end, at v1 - 2 m/s, then the
    # stop at 3 m/s^2.
    t = 2.0
    ramp = v1 * t + 1.0 * t**2 / 2 - 2.0 * t**3 / 6
    v_r = v1 + 1.0 * t - 2.0 * t**2 / 2
    assert brake_now_row(brake_jerk=2.0) == pytest.approx(s1 + ramp + v_r**2 / (2 * b))
