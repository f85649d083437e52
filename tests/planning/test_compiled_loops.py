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
from platoonlc.planning.mpc import MPCPlanner

from .python_forms import rollout, steer_limits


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
