"""The kinematic bicycle model in the Frenet frame (paper eq. 1) and its Euler step (eq. 2).

One definition serves the numpy simulator, the CasADi planner and the planner's scalar
rollouts: the functions take the math backend (``numpy``, ``casadi`` or ``math``) as an
argument, so they can never drift apart.

State ``z = [s, e_y, e_psi, v]``: arc length [m], lateral offset [m], heading error [rad],
speed at the centre of gravity [m/s]. Input ``u = [a, delta]``: acceleration [m/s^2] and
front steering angle [rad].
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from platoonlc.errors import ConfigError
from platoonlc.numerics import rebound

#: Indices of the state vector z.
S, EY, EPSI, V = 0, 1, 2, 3
#: Indices of the input vector u.
A, DELTA = 0, 1


#: Readings of Table 2's input-rate bounds (see :class:`VehicleParams`).
RATE_BOUND_READINGS = ("per_step", "per_second")


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle parameters of the CAVs (paper, Table 2).

    Attributes:
        l_f: distance from the centre of gravity to the front axle [m].
        l_r: distance from the centre of gravity to the rear axle [m].
        width: vehicle width [m].
        v_min: lowest speed the planner may plan [m/s].
        v_max: highest speed the planner may plan [m/s].
        a_min: strongest braking [m/s^2] (negative).
        a_max: strongest acceleration [m/s^2].
        delta_min: smallest steering angle [rad].
        delta_max: largest steering angle [rad].
        da_min: lower bound of the change of a between steps (Table 2's Delta a_min)
            [m/s^2 per step, or m/s^3 with ``rate_bounds = "per_second"``].
        da_max: upper bound of that change.
        ddelta_min: lower bound of the change of delta between steps (Table 2's
            Delta delta_min) [rad per step, or rad/s with ``rate_bounds = "per_second"``].
        ddelta_max: upper bound of that change.
        rate_bounds: how Table 2's input-rate bounds are read: ``per_step`` (the default:
            |delta_k - delta_{k-1}| <= 0.3 rad, the reading under which the paper's
            congested-traffic lane changes are feasible within its 2 s horizon) or
            ``per_second`` (the units printed in Table 2 and the DESIGN-NOTES reading: the
            bound times dt per step). See docs/deviations.md.
        lat_accel_max: largest lateral acceleration of a plan, |v^2 tan(delta) / L| [m/s^2]
            (ISO 11270's 3 m/s^2, as openpilot applies it); inf: none (the paper). It bounds
            delta at each stage by the speed of the stage (:meth:`steer_limits`).
        lat_jerk_max: largest lateral jerk from steering, v^2 |d delta/dt| / L [m/s^3]
            (ISO 11270's 5 m/s^3, openpilot); inf: none. The steering-rate bound so falls
            with the square of the speed: 0.3 rad/s holds only below about 8.6 m/s for
            L = 4.47 m.
        v_lat_floor: speed below which the lateral limits no longer loosen the steering
            bounds [m/s] (at a standstill they would allow any steering).
        steer_accel_max: largest steering acceleration of a plan, |d^2 delta/dt^2| (road
            wheel) [rad/s^2]; inf: none (the paper). At the centre of gravity the lateral
            acceleration has the side-slip term v d(beta)/dt, beta ~ l_r delta / L, so a
            steering rate that reverses within a step is a step of v (l_r / L) 2 d delta/dt
            in lateral acceleration: the lateral jerk bound above, on v^2 d delta/dt / L,
            cannot see it (docs/deviations.md#steer-accel).
    """

    l_f: float = 2.235
    l_r: float = 2.235
    width: float = 2.0
    v_min: float = 0.0
    v_max: float = 32.0
    a_min: float = -3.0
    a_max: float = 2.0
    delta_min: float = -0.4
    delta_max: float = 0.4
    da_min: float = -2.0
    da_max: float = 2.0
    ddelta_min: float = -0.3
    ddelta_max: float = 0.3
    rate_bounds: str = "per_step"
    lat_accel_max: float = math.inf
    lat_jerk_max: float = math.inf
    v_lat_floor: float = 2.0
    steer_accel_max: float = math.inf

    def __post_init__(self) -> None:
        if self.rate_bounds not in RATE_BOUND_READINGS:
            raise ConfigError(f"vehicle.rate_bounds must be one of "
                              f"{', '.join(RATE_BOUND_READINGS)}, got {self.rate_bounds!r}")
        for lo, hi in (
            ("v_min", "v_max"),
            ("a_min", "a_max"),
            ("delta_min", "delta_max"),
            ("da_min", "da_max"),
            ("ddelta_min", "ddelta_max"),
        ):
            if not getattr(self, lo) < getattr(self, hi):
                raise ConfigError(
                    f"vehicle.{lo} ({getattr(self, lo)!r}) must be below "
                    f"vehicle.{hi} ({getattr(self, hi)!r})"
                )
        for f in ("lat_accel_max", "lat_jerk_max", "v_lat_floor", "steer_accel_max"):
            if not getattr(self, f) > 0:
                raise ConfigError(f"vehicle.{f} must be > 0, got {getattr(self, f)!r}")
        if self.l_f <= 0 or self.l_r <= 0 or self.width <= 0:
            raise ConfigError("vehicle.l_f, vehicle.l_r and vehicle.width must be > 0")

    def step_rate_bounds(self, dt: float) -> tuple[float, float, float, float]:
        """(da_lo, da_hi, ddelta_lo, ddelta_hi): bounds on the input change per step of
        length ``dt`` [s], in m/s^2 and rad."""
        f = dt if self.rate_bounds == "per_second" else 1.0
        return self.da_min * f, self.da_max * f, self.ddelta_min * f, self.ddelta_max * f

    def steer_limits(self, v, dt: float, delta_now: float | None = None,
                     ddelta_now: float | None = None):
        """(bound on |delta| [rad], bound on |delta_k - delta_{k-1}| [rad per step of
        ``dt`` s]) at speed ``v`` [m/s] (array over the next steps, or float): Table 2's
        limits, tightened by the lateral acceleration and lateral jerk limits at that
        speed. With ``delta_now`` [rad] the bound on |delta| of step k is never tighter
        than where the steering can get to from ``delta_now`` at the rate bound; with a
        steering-acceleration bound and ``ddelta_now`` (the last steering change [rad per
        step]) neither bound is tighter than where a steering that is still turning at
        ``ddelta_now`` can get to (:func:`steer_toward`)."""
        speeds = np.atleast_1d(np.asarray(v, float))
        wb = self.wheelbase
        _, _, dd_lo, dd_hi = self.step_rate_bounds(dt)
        par = np.array([self.v_lat_floor, self.lat_accel_max * wb,
                        dt * self.lat_jerk_max * wb, min(-self.delta_min, self.delta_max),
                        min(-dd_lo, dd_hi), self.steer_accel_step(dt)])
        if delta_now is None:
            now, change, mode = 0.0, 0.0, _LIMITS_ONLY
        elif self.steer_accel_limited and ddelta_now is not None:
            now, change, mode = float(delta_now), float(ddelta_now), _LIMITS_STEERING_BACK
        else:
            now, change, mode = float(delta_now), 0.0, _LIMITS_AT_RATE
        d_max, rate = np.empty(speeds.size), np.empty(speeds.size)
        _steer_limits_into(d_max, rate, np.zeros(speeds.size), speeds, par, now, change, mode)
        if np.ndim(v) == 0:
            return d_max[0], rate[0]
        return d_max, rate

    @property
    def steer_accel_limited(self) -> bool:
        """Whether the steering acceleration is bounded (the plan then carries its last
        steering change as a state, :class:`~platoonlc.planning.problem.Layout`)."""
        return math.isfinite(self.steer_accel_max)

    def steer_accel_step(self, dt: float) -> float:
        """Bound on the change of the steering change between steps of ``dt`` [s],
        |(delta_k - delta_{k-1}) - (delta_{k-1} - delta_{k-2})| [rad]."""
        return self.steer_accel_max * dt * dt

    @property
    def lateral_limited(self) -> bool:
        """Whether a lateral acceleration or jerk limit is set."""
        return math.isfinite(self.lat_accel_max) or math.isfinite(self.lat_jerk_max)

    @property
    def wheelbase(self) -> float:
        """l_f + l_r [m]."""
        return self.l_f + self.l_r

    @property
    def length(self) -> float:
        """Body length of the paper's car [m] (= wheelbase, as its d_safe = 2 + l_f + l_r
        counts it); the scene sources give every CAV this body and ``width``."""
        return self.wheelbase

    def with_body(self, l_f: float, l_r: float, width: float) -> VehicleParams:
        """These limits on another body: a CAV's own axle distances [m] and width [m]."""
        return dataclasses.replace(self, l_f=float(l_f), l_r=float(l_r), width=float(width))


def bicycle_rhs(z, u, kappa, l_f, l_r, lib=np):
    """Time derivative of the Frenet kinematic bicycle, paper eq. (1).

    Args:
        z: state [s, e_y, e_psi, v] (rows; numpy arrays of shape (4,) or (4, n), or CasADi).
        u: input [a, delta].
        kappa: curvature of the reference line at s [1/m].
        l_f, l_r: axle distances [m].
        lib: ``numpy``, ``casadi`` or ``math`` (the math backend; ``math`` takes and gives
            sequences of floats).

    Returns:
        [ds/dt, de_y/dt, de_psi/dt, dv/dt] in the backend's array type.
    """
    ds, dey, depsi = _rates_of(lib)(z[EY], z[EPSI], z[V], u[DELTA], kappa, l_f, l_r)
    dv = u[A]
    if lib is np:
        return np.stack([ds, dey, depsi, dv * np.ones_like(ds)])
    if lib is math:
        return (ds, dey, depsi, dv)
    return lib.vertcat(ds, dey, depsi, dv)


#: The functions :func:`_rates` computes with: each backend's copy of it binds its own
#: module to this name (:func:`_rates_of`).
_lib = math


def _rates(ey, epsi, v, delta, kappa, l_f, l_r):
    """ds/dt, de_y/dt and de_psi/dt of eq. (1) (dv/dt is the input a), in the numbers of
    the backend bound to ``_lib``: the one definition of the model, which the numpy,
    CasADi and math forms and the compiled form (:data:`rates_kernel`) share."""
    s_dot_den = 1 - ey * kappa
    ds = v * _lib.cos(epsi) / s_dot_den
    dey = v * _lib.sin(epsi)
    depsi = v * (_lib.tan(delta) / (l_f + l_r) - kappa * _lib.cos(epsi) / s_dot_den)
    return ds, dey, depsi


_RATES: dict[Any, Callable] = {math: _rates}


def _rates_of(lib) -> Callable:
    """:func:`_rates` computing with the module ``lib`` (numpy, casadi or math)."""
    f = _RATES.get(lib)
    if f is None:
        f = _RATES[lib] = rebound(_rates, _lib=lib)
    return f


#: :func:`_rates` on floats, compiled by numba (the libm functions Python's math calls).
rates_kernel: Callable = numba.njit(cache=True)(_rates)


#: The rates :func:`_euler_floats` steps with (:data:`rates_kernel` in its compiled form).
_rates_floats = _rates


def _euler_floats(s, ey, epsi, v, a, delta, kappa, dt, l_f, l_r):
    """One forward-Euler step of eq. (1) on floats (:func:`euler_step` with ``math``)."""
    ds, dey, depsi = _rates_floats(ey, epsi, v, delta, kappa, l_f, l_r)
    return s + dt * ds, ey + dt * dey, epsi + dt * depsi, v + dt * a


#: :func:`_euler_floats` compiled by numba, over :data:`rates_kernel`.
euler_kernel: Callable = numba.njit(cache=True)(rebound(_euler_floats,
                                                        _rates_floats=rates_kernel))


def steer_toward(delta: float, change: float, target: float, rate_lo: float,
                 rate_hi: float, accel: float) -> tuple[float, float]:
    """One step of a steering that turns from ``delta`` [rad], last changed by ``change``
    [rad per step], towards ``target`` [rad] as fast as the rate bounds [rate_lo, rate_hi]
    and the bound ``accel`` on the change of the change [rad per step^2] allow, easing off
    in time not to overshoot: a change c then c - accel, c - 2 accel, ... covers about
    c^2 / (2 accel) + c / 2, so c is at most the root of that at the error. Returns (new
    delta, new change)."""
    err = target - delta
    reach = abs(err)
    if math.isfinite(accel):
        reach = min(reach, accel * (math.sqrt(0.25 + 2.0 * abs(err) / accel) - 0.5))
    want = math.copysign(reach, err)
    new = min(max(want, change - accel, rate_lo), change + accel, rate_hi)
    return delta + new, new


#: :func:`steer_toward` compiled by numba (numba's min and max pick as Python's do, signed
#: zeros included).
steer_toward_kernel: Callable = numba.njit(cache=True)(steer_toward)


@numba.njit(cache=True)
def _steer_back(path, rate, delta, change, q):
    """The steering angle of each step into ``path`` [rad] while it goes back to 0 from
    ``delta`` [rad], last changed by ``change`` [rad per step], as fast as the rate bound
    ``rate`` [rad per step] of each step and ``q`` [rad per step^2] allow
    (:func:`steer_toward`); 0 from where it is straight and still."""
    for k in range(rate.size):
        if delta == 0.0 and change == 0.0:
            break  # straight and still: it stays so (steer_toward of (0, 0) to 0)
        r = rate[k]
        delta, change = steer_toward_kernel(delta, change, 0.0, -r, r, q)
        path[k] = delta


#: What :func:`_steer_limits_into` computes: the limits alone; never tighter than where the
#: steering gets to at the rate bound; never tighter than where a steering still turning
#: gets to (a steering-acceleration bound).
_LIMITS_ONLY, _LIMITS_AT_RATE, _LIMITS_STEERING_BACK = range(3)


@numba.njit(cache=True)
def _steer_limits_into(d_max, rate, path, v, par, delta_now, change, mode):
    """The arithmetic of :meth:`VehicleParams.steer_limits`, compiled: the bounds on
    |delta| into ``d_max`` and on its change into ``rate`` at the speeds ``v`` [m/s];
    ``par`` is (v_lat_floor [m/s], lat_accel_max * wheelbase, dt * lat_jerk_max *
    wheelbase, Table 2's bound on |delta| [rad], on its change [rad per step], the bound on
    the change of the change [rad per step^2]); ``path`` (zeros) is scratch."""
    floor, c_acc, c_jerk, d_cap, r_cap, q = par[0], par[1], par[2], par[3], par[4], par[5]
    for k in range(v.size):
        speed = max(v[k], floor)
        v2 = speed * speed
        d_max[k] = min(math.atan(c_acc / v2), d_cap)
        rate[k] = min(c_jerk / v2, r_cap)
    if mode == _LIMITS_AT_RATE:
        reach = 0.0
        for k in range(v.size):
            reach = rate[k] if k == 0 else reach + rate[k]  # numpy's cumsum
            d_max[k] = max(d_max[k], abs(delta_now) - reach)
    elif mode == _LIMITS_STEERING_BACK:
        for k in range(v.size):
            rate[k] = max(rate[k], abs(change) - q * (k + 1))
        _steer_back(path, rate, delta_now, change, q)  # back to 0 as fast as it may go
        for k in range(v.size):
            d_max[k] = max(d_max[k], abs(path[k]))


def euler_step(z, u, kappa, dt, l_f, l_r, lib=np):
    """One forward-Euler step of eq. (1) with sampling time ``dt`` [s], paper eq. (2)."""
    if lib is math:
        (s, ey, epsi, v), (a, delta) = z, u
        return _euler_floats(s, ey, epsi, v, a, delta, kappa, dt, l_f, l_r)
    rhs = bicycle_rhs(z, u, kappa, l_f, l_r, lib)
    return z + dt * rhs


def stopping_distance(v, a, brake: float, jerk: float, lib=np):
    """Distance [m] a vehicle at speed v [m/s] with acceleration a [m/s^2] needs to stop
    when it brakes at ``brake`` [m/s^2], built up at ``jerk`` [m/s^3] (at once if 0).

    The ramp from a to -brake takes t = (a + brake) / jerk; the result is exact while the
    vehicle still moves at the ramp's end, and under 0.2 m short below 1 m/s (for brake 3,
    jerk 2), where it stops during the ramp. ``lib`` is numpy or casadi.
    """
    b = brake
    dist = v ** 2 / (2 * b)
    if jerk > 0:
        t = lib.fmax(a + b, 0) / jerk
        dist = (dist + v * t * (a + b) / (2 * b)
                + t ** 2 * ((2 * a - b) / 6 + (a - b) ** 2 / (8 * b)))
    return dist


def rss_stopping_distance(v, a, response: float, brake: float, lib=np):
    """Distance [m] a vehicle at speed v [m/s] covers until it stops when, for the response
    time ``response`` [s], it keeps accelerating at a [m/s^2] (if a > 0; the RSS worst case
    of the rear car, Shalev-Shwartz, Shammah and Shashua 2017) and then brakes at
    ``brake`` [m/s^2]: v rho + a+ rho^2 / 2 + (v + rho a+)^2 / (2 brake). ``lib`` is numpy
    or casadi."""
    a_pos = lib.fmax(a, 0)
    v_r = v + response * a_pos
    return v * response + 0.5 * a_pos * response ** 2 + v_r ** 2 / (2 * brake)
