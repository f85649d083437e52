"""The planner's compiled loops (the funnel's rollouts, the steering path of the lateral
limits, the Euler step on floats) against their Python forms, to the bit."""

import dataclasses
import math

import numpy as np
import pytest

from platoonlc.config import preset_config
from platoonlc.models.vehicle import (
    euler_kernel,
    euler_step,
    steer_toward,
    steer_toward_kernel,
)
from platoonlc.numerics import np_max, np_min, np_sum
from platoonlc.planning import backends, mpc
from platoonlc.planning.mpc import MPCPlanner

from .python_forms import (
    funnel_bounds,
    impose_funnel,
    merit_violations,
    rollout,
    shift_plan,
    smooth_stop_floor,
    start_bounds,
    steer_limits,
    within,
)


def _same(a, b) -> bool:
    """Equal bytes: the same numbers, signed zeros and NaNs included."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def test_the_euler_step_and_the_steering_step_on_floats_compiled_give_pythons_numbers():
    rng = np.random.default_rng(3)
    for _ in range(3000):
        z = tuple(rng.normal(size=4) * [10.0, 1.0, 0.3, 20.0])
        u = tuple(rng.normal(size=2) * [2.0, 0.1])
        kappa = float(rng.normal() * 0.01)
        assert euler_kernel(*z, *u, kappa, 0.05, 1.3, 1.5) == euler_step(
            z, u, kappa, 0.05, 1.3, 1.5, lib=math)
        d, c, t = rng.normal(size=3) * [0.1, 0.01, 0.1]
        r = abs(rng.normal() * 0.01)
        q = abs(rng.normal() * 1e-3) if rng.random() < 0.8 else math.inf
        assert _same(steer_toward_kernel(d, c, t, -r, r, q), steer_toward(d, c, t, -r, r, q))


@pytest.mark.parametrize("preset", ["default", "per-step"])
def test_the_compiled_rollouts_give_the_python_loops_numbers(preset):
    cfg = preset_config(preset)
    rng = np.random.default_rng(11)
    for smooth in (True, False):
        pp = dataclasses.replace(cfg.planner, smooth_stop=smooth)
        planner = MPCPlanner(pp, cfg.vehicle)
        n, nx = planner.n, planner._lay.nx
        for trial in range(60):
            x0 = np.zeros(nx)
            x0[1:4] = rng.normal(size=3) * [1.0, 0.15, 1.0] + [0.0, 0.0, 0.0]
            x0[3] = abs(x0[3]) * 15.0 if trial % 5 else rng.random() * 1.2  # slow ones too
            x0[4], x0[5] = rng.normal() * 2.0, rng.normal() * 0.05
            if nx > 7:
                x0[7] = rng.normal() * 0.005
            kappa = rng.normal(size=n) * 0.005 if trial % 2 else np.zeros(n)
            lat = a_lo = None
            if trial % 3 == 0:
                v = np.full(n, max(x0[3], 1.0))
                lat = planner._lateral_arrays(x0, v)
            if trial % 4 == 1:
                a_lo = -rng.random(n) * 3.0
            for t_return, settled in ((0.5, 0.02), (pp.dt, 1e-4), (pp.dt, None)):
                got = planner._rollout(x0, kappa, t_return, settled, lat, a_lo)
                want = rollout(planner, x0, kappa, t_return, settled, lat, a_lo)
                assert _same(got[0], want[0]) and _same(got[1], want[1]), (trial, settled)


def test_the_compiled_steering_limits_give_the_numpy_forms_numbers():
    rng = np.random.default_rng(5)
    base = preset_config().vehicle
    vehicles = [base, dataclasses.replace(base, steer_accel_max=math.inf),
                dataclasses.replace(base, lat_accel_max=math.inf, lat_jerk_max=math.inf),
                dataclasses.replace(base, rate_bounds="per_step")]
    for trial in range(400):
        vp = vehicles[trial % len(vehicles)]
        v = np.abs(rng.normal(size=40)) * 15.0
        delta = 0.0 if trial % 7 == 0 else float(rng.normal() * 0.1)
        change = 0.0 if trial % 7 == 0 else float(rng.normal() * 0.01)
        for args in ((), (delta,), (delta, change)):
            got, want = vp.steer_limits(v, 0.05, *args), steer_limits(vp, v, 0.05, *args)
            assert _same(got[0], want[0]) and _same(got[1], want[1]), (trial, args)
        got = vp.steer_limits(float(v[0]), 0.05, delta)
        want = steer_limits(vp, float(v[0]), 0.05, delta)
        assert _same(np.ravel(got[0]), np.ravel(want[0]))
        assert _same(np.ravel(got[1]), np.ravel(want[1]))


def _awkward(rng, n):
    """n floats with the values where numpy's and Python's picks part: signed zeros, ties,
    infinities."""
    x = rng.normal(size=n)
    pick = rng.random(n)
    x[pick < 0.15] = 0.0
    x[(pick >= 0.15) & (pick < 0.3)] = -0.0
    x[(pick >= 0.3) & (pick < 0.35)] = np.inf
    x[(pick >= 0.35) & (pick < 0.4)] = -np.inf
    return x


def test_numpys_min_and_max_compiled_pick_as_numpy_does():
    rng = np.random.default_rng(2)
    a, b = _awkward(rng, 4000), _awkward(rng, 4000)
    b[:50] = a[:50]
    a[50:60] = np.nan
    b[60:70] = np.nan
    got_min = np.array([np_min(x, y) for x, y in zip(a, b, strict=True)])
    got_max = np.array([np_max(x, y) for x, y in zip(a, b, strict=True)])
    assert _same(got_min, np.minimum(a, b)) and _same(got_max, np.maximum(a, b))


def test_the_compiled_bounds_of_the_planner_give_the_numpy_forms_numbers():
    rng = np.random.default_rng(8)
    n, nw = 40, 500
    rows = rng.permutation(nw)
    ey_rows, psi_rows, a_rows, r_rows = rows[:4 * n].reshape(4, n)
    for trial in range(200):
        slow, fast = _awkward(rng, 3 * (n + 1)).reshape(n + 1, 3), rng.normal(size=(n + 1, 3))
        fast[rng.random(n + 1) < 0.2, 1] = 0.0
        hmax, ey_lb, ey_ub = 0.05, float(rng.choice([-0.9, 0.0, -0.0])), 0.9
        got = [np.empty(n) for _ in range(3)]
        mpc._funnel_bounds(*got, slow, fast, hmax, ey_lb, ey_ub)
        want = funnel_bounds(slow, fast, hmax, ey_lb, ey_ub)
        assert all(_same(g, w) for g, w in zip(got, want, strict=True))
        lbx, ubx = _awkward(rng, nw), _awkward(rng, nw)
        w0 = rng.normal(size=nw) * (0.3 if trial % 2 else 3.0)
        lb2, ub2 = lbx.copy(), ubx.copy()
        out = mpc._impose_funnel(lbx, ubx, w0, ey_rows, psi_rows, *want, 1e-6)
        assert out == impose_funnel(lb2, ub2, w0, ey_rows, psi_rows, *want, 1e-6)
        assert _same(lbx, lb2) and _same(ubx, ub2)
        ubg = np.abs(rng.normal(size=nw)) * 0.1
        v_hat, a0 = _awkward(rng, n), float(rng.normal())
        lb2 = lbx.copy()
        mpc._smooth_stop_floor(lbx, ubg, a_rows, r_rows, v_hat, a0, 1.5)
        smooth_stop_floor(lb2, ubg, a_rows, r_rows, v_hat, a0, 1.5)
        assert _same(lbx, lb2)
        cap, lb2, ub2 = np.abs(_awkward(rng, n)), lbx.copy(), ubx.copy()
        mpc._within(lbx, ubx, a_rows, cap)
        within(lb2, ub2, a_rows, cap)
        assert _same(lbx, lb2) and _same(ubx, ub2)


def test_the_compiled_warm_start_and_first_bounds_give_the_numpy_forms_numbers():
    cfg = preset_config()
    planner = MPCPlanner(cfg.planner, cfg.vehicle)
    xi, ui, nw = planner._xi, planner._ui, planner._lay.nw
    rng = np.random.default_rng(4)
    for trial in range(100):
        w_prev = _awkward(rng, nw) * 30.0
        x0, s0 = rng.normal(size=xi.shape[1]), float(rng.normal() * 100.0)
        w = np.empty(nw)
        mpc._shift_plan(w, w_prev, xi, ui, x0, s0)
        assert _same(w, shift_plan(w_prev, xi, ui, x0, s0))
        back = w.copy()
        mpc._shift_s(back, xi, s0)
        want = w.copy()
        want[xi[:, 0]] += s0
        want[xi[:, mpc.SIGMA]] += s0
        assert _same(back, want)
        front = _awkward(rng, planner.n + 1) * 50.0
        args = (planner._lbx_base, planner._ubx_base, planner._ubg_base, xi, x0,
                float(rng.normal()), float(rng.normal()) + 30.0, planner._acc_rows, front,
                planner._acc_entries, s0, bool(trial % 2))
        got = [np.empty(nw), np.empty(nw), np.empty(planner._ubg_base.size)]
        mpc._start_bounds(*got, *args)
        assert all(_same(g, w_) for g, w_ in zip(got, start_bounds(*args), strict=True))


def test_numpys_pairwise_sum_compiled_gives_numpys_sums():
    # numpy sums in blocks of 128 with eight running sums and splits longer runs in
    # halves: every length across those thresholds, values of every magnitude.
    rng = np.random.default_rng(4)
    for n in [*range(0, 300), 1000, 1023, 3696, 8191, 8193, 20000]:
        a = rng.normal(size=n) * 10.0 ** rng.uniform(-8.0, 8.0, n)
        assert _same(np_sum(a, 0, n), a.sum()), n
        if n > 8:
            assert _same(np_sum(a, 3, n - 5), a[3:n - 2].sum()), n


def test_the_compiled_merit_violations_give_the_numpy_forms_numbers():
    rng = np.random.default_rng(5)
    for trial in range(200):
        ng, nw = int(rng.integers(1, 900)), int(rng.integers(1, 900))
        g, w = rng.normal(size=ng), rng.normal(size=nw)
        # a third with infinite bounds (the sum is then inf), the others finite
        off = _awkward if trial % 3 == 0 else (lambda rng, n: rng.normal(size=n))
        lbg, ubg = g + off(rng, ng), g + off(rng, ng)
        lbx, ubx = w + off(rng, nw), w + off(rng, nw)
        lbg[:ng // 10], ubx[:nw // 10] = g[:ng // 10], w[:nw // 10]  # ties
        if trial % 20 == 0:
            lbx[0] = np.nan  # a NaN propagates into both
        lo = np.empty(2 * (ng + nw))
        total, worst = backends._violations(lbg, g, ubg, lbx, w, ubx, lo)
        want_total, want_worst, want_lo = merit_violations(lbg, g, ubg, lbx, w, ubx)
        assert _same(total, want_total) and _same(worst, want_worst) and _same(lo, want_lo)
