"""The planner's loops in plain Python: the forms the compiled code in
``platoonlc.planning.mpc`` and ``platoonlc.models.vehicle`` replaced, kept here so that the
tests can check the two give the same numbers to the bit."""

import math

import numpy as np

from platoonlc.models.vehicle import euler_step, steer_toward
from platoonlc.planning.mpc import DDELTA_PREV, NU, SIGMA, V_GUESS_MIN
from tests import libm


def rollout(planner, x0, kappa, t_return, settled, lat=None, a_lo=None):
    """``MPCPlanner._rollout`` as the Python loop it was."""
    vp, pp, n = planner.vp, planner.pp, planner.n
    dt, wb = pp.dt, vp.wheelbase
    da_lo, _, dd_lo, dd_hi = vp.step_rate_bounds(dt)
    xs = np.empty((n + 1, planner._lay.nx))
    us = np.zeros((n, NU))
    xs[0] = x0
    z = (float(x0[0]), float(x0[1]), float(x0[2]), float(x0[3]))
    acc, delta = float(x0[4]), float(x0[5])
    q = vp.steer_accel_step(dt)
    change = float(x0[DDELTA_PREV]) if planner._accel else 0.0
    stop_time = planner._stop_time if pp.smooth_stop else None
    for k in range(n):
        kap = float(kappa[k])
        _, y, h, v = z
        if v > V_GUESS_MIN:
            yaw_rate = kap * v * math.cos(h) / (1.0 - y * kap) - h / t_return
            target = math.atan(wb * yaw_rate / v)
        else:
            target = delta
        d_lo, d_hi, r_lo, r_hi = vp.delta_min, vp.delta_max, dd_lo, dd_hi
        if lat is not None:
            d_cap, r_cap = float(lat[0][k]), float(lat[1][k])
            d_lo, d_hi = max(d_lo, -d_cap), min(d_hi, d_cap)
            r_lo, r_hi = max(r_lo, -r_cap), min(r_hi, r_cap)
        if planner._accel:
            delta, change = steer_toward(delta, change, min(max(target, d_lo), d_hi),
                                         r_lo, r_hi, q)
        else:
            delta = min(max(target, delta + r_lo, d_lo), delta + r_hi, d_hi)
        acc = max(acc + da_lo, vp.a_min if a_lo is None else float(a_lo[k]))
        if stop_time is not None:
            acc = max(acc, -max(v - vp.v_min, 0.0) / stop_time)
        if v + acc * dt < vp.v_min:
            acc = min((vp.v_min - v) / dt, 0.0)
        z = euler_step(z, (acc, delta), kap, dt, vp.l_f, vp.l_r, lib=math)
        us[k, 0], us[k, 1] = acc, delta
        xs[k + 1, :4] = z
        xs[k + 1, 4], xs[k + 1, 5], xs[k + 1, SIGMA] = acc, delta, z[0]
        if planner._accel:
            xs[k + 1, DDELTA_PREV] = change
        if settled is not None and delta == target and abs(z[2]) <= settled:
            xs[k + 2:] = xs[k + 1]
            us[k + 1:] = us[k]
            break
    return xs, us


def steer_limits(vp, v, dt, delta_now=None, ddelta_now=None):
    """``VehicleParams.steer_limits`` as the numpy and the Python loop it was (with the C
    library's arctangent, tests/libm.py)."""
    v2 = np.maximum(np.asarray(v, float), vp.v_lat_floor) ** 2
    wb = vp.wheelbase
    d_max = np.minimum(libm.atan(vp.lat_accel_max * wb / v2), min(-vp.delta_min, vp.delta_max))
    _, _, dd_lo, dd_hi = vp.step_rate_bounds(dt)
    rate = np.minimum(dt * vp.lat_jerk_max * wb / v2, min(-dd_lo, dd_hi))
    if delta_now is None:
        return d_max, rate
    if not (vp.steer_accel_limited and ddelta_now is not None):
        return np.maximum(d_max, abs(float(delta_now)) - np.cumsum(rate)), rate
    q = vp.steer_accel_step(dt)
    rate = np.atleast_1d(rate)
    rate = np.maximum(rate, abs(float(ddelta_now)) - q * np.arange(1, rate.size + 1))
    path = np.zeros(rate.size)
    delta, change = float(delta_now), float(ddelta_now)
    for k, r in enumerate(rate):
        if delta == 0.0 and change == 0.0:
            break
        delta, change = steer_toward(delta, change, 0.0, -r, r, q)
        path[k] = delta
    return np.maximum(d_max, np.abs(path)), rate


def funnel_bounds(slow, fast, hmax, ey_lb, ey_ub):
    """The funnel of ``MPCPlanner._funnel`` from its rollouts, as the numpy it was."""
    ey = fast[1:, 1]
    return np.maximum(np.abs(slow[1:, 2]), hmax), np.minimum(ey, ey_lb), np.maximum(ey, ey_ub)


def impose_funnel(lbx, ubx, w0, ey_rows, psi_rows, psi_max, ey_lo, ey_hi, tol):
    """The funnel imposed and the warm start checked, as the numpy it was."""
    lbx[ey_rows], ubx[ey_rows] = ey_lo, ey_hi
    lbx[psi_rows], ubx[psi_rows] = -psi_max, psi_max
    lat = np.r_[ey_rows, psi_rows]
    return bool((w0[lat] < lbx[lat] - tol).any() or (w0[lat] > ubx[lat] + tol).any())


def smooth_stop_floor(lbx, ubg, a_rows, rate_rows, v_hat, a0, stop_time):
    """The smooth stop's floor on a_k, as the numpy it was."""
    floor = -np.maximum(v_hat, 0.0) / stop_time
    floor = np.minimum(floor, a0 + np.cumsum(ubg[rate_rows]))
    lbx[a_rows] = np.maximum(lbx[a_rows], floor)


def within(lo, hi, rows, cap):
    """The lateral limits imposed, as the numpy it was."""
    lo[rows] = np.maximum(lo[rows], -cap)
    hi[rows] = np.minimum(hi[rows], cap)


def shift_plan(w_prev, xi, ui, x0, s0):
    """The shifted warm start of ``MPCPlanner._shifted_guess``, as the numpy it was."""
    w = w_prev.copy()
    w[xi[:, 0]] -= s0
    w[xi[:, SIGMA]] -= s0
    xs, us = w[xi], w[ui]
    xs[:-1] = xs[1:]
    us[:-1] = us[1:]
    w[xi], w[ui] = xs, us
    w[xi[0]] = x0
    return w


def start_bounds(lbx_base, ubx_base, ubg_base, xi, x0, v_lo, v_hi, acc_rows, front_ub,
                 acc_entries, s0, open_first):
    """A solve's first bounds in ``MPCPlanner.solve``, as the numpy they were."""
    lbx, ubx, ubg = lbx_base.copy(), ubx_base.copy(), ubg_base.copy()
    lbx[xi[0]] = x0
    ubx[xi[0]] = x0
    lbx[xi[1:, 3]] = v_lo
    ubx[xi[1:, 3]] = v_hi
    ubg[acc_rows] = front_ub[acc_entries] - s0
    if open_first:
        ubg[acc_rows[0]] = np.inf
    return lbx, ubx, ubg


def merit_violations(lbg, g, ubg, lbx, w, ubx):
    """backends._violations: (the violations' sum, the largest) as numpy operations on one
    array (below and above each row, then each variable)."""
    lo = np.concatenate([lbg - g, g - ubg, lbx - w, w - ubx])
    np.maximum(lo, 0.0, out=lo)
    return float(lo.sum()), float(lo.max(initial=0.0)), lo
