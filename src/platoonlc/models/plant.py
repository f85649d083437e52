"""The CAVs' plant: a single-track model with tyres and actuator lag, not the planner's model.

The planner plans with the kinematic bicycle of :mod:`platoonlc.models.vehicle` (eq. 1), as
on a real car; the simulated car it commands is this model:

* **Body.** A planar single-track (bicycle) model with the states speed v of the centre of
  gravity [m/s], side-slip angle beta [rad] and yaw rate r [rad/s], driven by the tyre
  forces of each axle (Althoff and Wuersching, *CommonRoad: Vehicle Models*, 2020, the
  single-track equations of their drift model without its wheel-spin states). Its pose is
  integrated in the road's Frenet frame: ``ds/dt = v cos(e_psi + beta) / (1 - kappa e_y)``,
  ``de_y/dt = v sin(e_psi + beta)``, ``de_psi/dt = r - kappa ds/dt``.
* **Tyres.** The lateral force of each axle is Pacejka's Magic Formula with the tyre
  coefficients and the axle loads (with load transfer from the centre-of-gravity height) of
  a CommonRoad parameter set, taken from the ``commonroad-vehicle-models`` package
  (``vehiclemodels``), its peak friction scaled to ``mu``. The longitudinal force of an
  axle (the brake split and the driven axle of the set) is bounded by mu F_z, and the
  lateral force is reduced to what the friction circle leaves,
  ``F_y = F_y0 sqrt(1 - (F_x / (mu F_z))^2)``.
* **Actuators.** The commanded acceleration and steering angle reach the car through
  first-order lags (``tau_accel``, ``tau_steer``); the steering rate and the acceleration are
  further bounded by the set's own limits (``vehiclemodels``' ``steering_constraints`` and
  ``acceleration_constraints``).
* **Low speed.** Below ``V_BLEND_LO`` the tyre model is singular (slip angles from v), so
  beta and r are blended into their kinematic values, fully kinematic below ``V_BLEND_LO``
  and fully dynamic above ``V_BLEND_HI``.

The geometry (l_f, l_r) is the vehicle's own, the one the planner plans with
(:meth:`platoonlc.scenarios.scene.VehicleSpec.axles`); mass, centre-of-gravity height,
tyres and actuator limits come from the parameter set, and the yaw inertia keeps the set's
dynamic index I_z / (m l_f l_r). Integration: classic Runge-Kutta of order 4 with
``substeps`` steps per control step.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np
from vehiclemodels.utils import tire_model as _cr_tire
from vehiclemodels.utils.acceleration_constraints import acceleration_constraints
from vehiclemodels.utils.steering_constraints import steering_constraints
from vehiclemodels.utils.tire_model import formula_lateral

from platoonlc.errors import ConfigError
from platoonlc.models.vehicle import euler_step
from platoonlc.numerics import rebound

#: Plant models (``plant.model``): the planner's own kinematic bicycle (eq. 1, forward
#: Euler, the paper's simulator), or the single-track model with tyres of this module.
PLANT_MODELS = ("kinematic", "single_track")
#: CommonRoad parameter sets of passenger cars (1: Ford Escort, 2: BMW 320i, 3: VW Vanagon).
PARAMETER_SETS = (1, 2, 3)
#: Speed below which beta and r follow the kinematic model, and above which the tyre model
#: alone acts [m/s] (between them, a linear blend).
V_BLEND_LO, V_BLEND_HI = 1.0, 3.0
#: Gravity [m/s^2].
G = 9.81

#: Indices of the plant state: the Frenet pose and speed (as the planner's z), then the
#: side slip, the yaw rate and the actuators' outputs.
S, EY, EPSI, V, BETA, R, ACC, STEER = range(8)
NXP = 8


@dataclass(frozen=True)
class PlantParams:
    """The simulated CAV (``[plant]``).

    Attributes:
        model: ``single_track`` (tyres, actuator lag) or ``kinematic`` (the planner's
            model, applied as commanded: the paper's simulator).
        parameter_set: CommonRoad vehicle parameter set of mass, centre-of-gravity height,
            yaw inertia (as a dynamic index), tyres and actuator limits [-] (2: BMW 320i).
        mu: tyre-road friction coefficient [-] (dry asphalt 0.8-0.9; the Magic Formula's
            peak is scaled to it).
        tau_accel: time constant of the drive and brake actuators [s] (production cars
            about 0.2-0.3 s).
        tau_steer: time constant of the steering actuator [s] (about 0.1 s).
        substeps: Runge-Kutta steps per control step [-].
        accel_feedforward: the CAV's low-level acceleration controller inverts the known
            first-order lag of the drive/brake actuator over one control step (the input
            held over the step that brings the delivered acceleration to the commanded one
            at the step's end), bounded by mu g either way, and makes up for the cornering
            resistance it measures (the part of dv/dt that the tyres' side forces take,
            dv/dt - a at the step's start), as a controller that tracks the measured
            acceleration does: without it the speed lags the plan in a lane change and
            catches up after it at 2.8 m/s^3 with the plan at 2. Emergency braking
            bypasses it and acts through the lag. False: the command goes to the actuator
            as it is.
        steer_feedforward: the same for the steering actuator's lag (the steering rate
            stays bounded by the parameter set's own limit). Off: it sharpens every reversal
            of the steering rate, and the side slip turns that into lateral jerk (12 m/s^3
            on synthetic-0002, 6.4 without it).
    """

    model: str = "kinematic"
    parameter_set: int = 2
    mu: float = 0.9
    tau_accel: float = 0.25
    tau_steer: float = 0.1
    substeps: int = 5
    accel_feedforward: bool = True
    steer_feedforward: bool = False

    def __post_init__(self) -> None:
        if self.model not in PLANT_MODELS:
            raise ConfigError(f"plant.model must be one of {', '.join(PLANT_MODELS)}, "
                              f"got {self.model!r}")
        if self.parameter_set not in PARAMETER_SETS:
            raise ConfigError(f"plant.parameter_set must be one of "
                              f"{', '.join(map(str, PARAMETER_SETS))}, "
                              f"got {self.parameter_set!r}")
        if not 0 < self.mu <= 1.5:
            raise ConfigError(f"plant.mu must be in (0, 1.5], got {self.mu!r}")
        for f in ("tau_accel", "tau_steer"):
            if not 0 < getattr(self, f) <= 2.0:
                raise ConfigError(f"plant.{f} must be in (0, 2] s, got {getattr(self, f)!r}")
        if not 1 <= self.substeps <= 100:
            raise ConfigError(f"plant.substeps must be in [1, 100], got {self.substeps!r}")


@functools.cache
def vehicle_set(parameter_set: int):
    """The CommonRoad parameter set ``parameter_set`` (``vehiclemodels``)."""
    from vehiclemodels.vehicle_parameters import setup_vehicle_parameters

    return setup_vehicle_parameters(vehicle_id=parameter_set)


# The plant runs in compiled code (numba, cached on disk), commonroad's own tyre and
# actuator-limit functions compiled with it: a CAV's step is about 200 Python-level calls
# of the right-hand side otherwise, 8 % of a closed-loop run. The arithmetic is written as
# the Python it replaced, operation for operation, so the numbers are the same to the bit
# (tests/models/test_plant.py checks the compiled step against the Python of the same
# functions, commonroad's included).
def _compiled(f: Callable, **bindings: Any) -> Any:
    """numba's compiled form of the function ``f``, its global names ``bindings`` bound to
    compiled functions (commonroad's helpers call each other by global name)."""
    return numba.njit(rebound(f, **bindings) if bindings else f)


_sign = _compiled(_cr_tire.sign)
_formula_lateral = _compiled(formula_lateral, sign=_sign)
_steering_constraints = _compiled(steering_constraints)
_acceleration_constraints = _compiled(acceleration_constraints)


class _Tire(NamedTuple):
    """The Magic Formula coefficients of the lateral force that ``formula_lateral`` reads."""

    p_hy1: float
    p_hy3: float
    p_vy1: float
    p_vy3: float
    p_dy1: float
    p_dy3: float
    p_cy1: float
    p_ey1: float
    p_ky1: float


class _Steering(NamedTuple):
    """The steering limits ``steering_constraints`` reads [rad, rad/s]."""

    min: float
    max: float
    v_min: float
    v_max: float


class _Longitudinal(NamedTuple):
    """The longitudinal limits ``acceleration_constraints`` reads [m/s, m/s^2]."""

    v_switch: float
    a_max: float
    v_min: float
    v_max: float


class _Car(NamedTuple):
    """What the right-hand side needs of one car, SI units (an immutable tuple of floats,
    the form compiled code takes)."""

    l_f: float
    l_r: float
    m: float
    i_z: float
    h_s: float
    mu: float
    brake_front: float  #: share of the braking force on the front axle [-]
    drive_front: float  #: share of the driving force on the front axle [-]
    tau_accel: float
    tau_steer: float
    tire: _Tire  #: vehiclemodels tyre coefficients, peak friction scaled to mu
    steering: _Steering  #: vehiclemodels steering limits
    longitudinal: _Longitudinal  #: vehiclemodels longitudinal limits


def _fields(cls, obj):
    """The named tuple ``cls`` of the same-named attributes of ``obj``, as floats."""
    return cls(*(float(getattr(obj, f)) for f in cls._fields))


def make_car(params: PlantParams, l_f: float, l_r: float) -> _Car:
    """The plant of a CAV with axle distances ``l_f``, ``l_r`` [m] (its planner's)."""
    p = vehicle_set(params.parameter_set)
    scale = params.mu / p.tire.p_dy1  # the peak friction scaled to mu
    tire = _fields(_Tire, p.tire)._replace(p_dy1=float(p.tire.p_dy1 * scale))
    dyn_index = p.I_z / (p.m * p.a * p.b)
    return _Car(l_f=float(l_f), l_r=float(l_r), m=float(p.m),
                i_z=float(dyn_index * p.m * l_f * l_r), h_s=float(p.h_s), mu=params.mu,
                brake_front=float(p.T_sb), drive_front=float(p.T_se),
                tau_accel=params.tau_accel, tau_steer=params.tau_steer,
                tire=tire, steering=_fields(_Steering, p.steering),
                longitudinal=_fields(_Longitudinal, p.longitudinal))


@numba.njit(cache=True)
def _axle_forces(car, alpha, f_z, f_x):
    """(F_x, F_y) of one axle [N]: the longitudinal force bounded by mu F_z, the Magic
    Formula lateral force reduced to what the friction circle leaves."""
    cap = car.mu * max(f_z, 0.0)
    f_x = min(max(f_x, -cap), cap)
    f_y0 = _formula_lateral(alpha, 0.0, f_z, car.tire)[0] if f_z > 0 else 0.0
    share = math.sqrt(max(1.0 - (f_x / cap) ** 2, 0.0)) if cap > 0 else 0.0
    return f_x, f_y0 * share


@numba.njit(cache=True)
def front_slip_angle(x, car):
    """Front tyre slip angle [rad] of the plant state ``x`` (0 below V_BLEND_LO)."""
    v, beta, r, steer = x[V], x[BETA], x[R], x[STEER]
    if v <= V_BLEND_LO:
        return 0.0
    return math.atan((v * math.sin(beta) + r * car.l_f) / (v * math.cos(beta))) - steer


@numba.njit(cache=True)
def rhs(x, a_cmd, delta_cmd, car, k):
    """Time derivative (an array of NXP) of one car's plant state ``x`` (see the module
    docstring) under the commands ``a_cmd`` [m/s^2] and ``delta_cmd`` [rad] on a road of
    curvature ``k`` [1/m]."""
    v, beta, r, acc, steer = x[V], x[BETA], x[R], x[ACC], x[STEER]
    d_steer = _steering_constraints(steer, (delta_cmd - steer) / car.tau_steer, car.steering)
    d_acc = (a_cmd - acc) / car.tau_accel
    a = _acceleration_constraints(v, acc, car.longitudinal) if v > 0 or acc > 0 else 0.0
    l_f, l_r, m = car.l_f, car.l_r, car.m
    wb = l_f + l_r
    f_zf = m * (-a * car.h_s + G * l_r) / wb
    f_zr = m * (a * car.h_s + G * l_f) / wb
    front = car.brake_front if a < 0 else car.drive_front
    f_xf_dem, f_xr_dem = front * m * a, (1.0 - front) * m * a
    den = 1.0 - k * x[EY]
    if v > V_BLEND_LO:
        alpha_f = front_slip_angle(x, car)
        alpha_r = math.atan((v * math.sin(beta) - r * l_r) / (v * math.cos(beta)))
        f_xf, f_yf = _axle_forces(car, alpha_f, f_zf, f_xf_dem)
        f_xr, f_yr = _axle_forces(car, alpha_r, f_zr, f_xr_dem)
        d_v = (-f_yf * math.sin(steer - beta) + f_yr * math.sin(beta)
               + f_xr * math.cos(beta) + f_xf * math.cos(steer - beta)) / m
        d_r = (f_yf * math.cos(steer) * l_f - f_yr * l_r + f_xf * math.sin(steer) * l_f) / car.i_z
        d_beta = -r + (f_yf * math.cos(steer - beta) + f_yr * math.cos(beta)
                       - f_xr * math.sin(beta) + f_xf * math.sin(steer - beta)) / (m * v)
    else:
        d_v, d_r, d_beta = a, 0.0, 0.0  # beta and r are set kinematically (blend_low_speed)
    ds = v * math.cos(x[EPSI] + beta) / den
    out = np.empty(NXP)
    out[S], out[EY], out[EPSI], out[V] = ds, v * math.sin(x[EPSI] + beta), r - k * ds, d_v
    out[BETA], out[R], out[ACC], out[STEER] = d_beta, d_r, d_acc, d_steer
    return out


@numba.njit(cache=True)
def kinematic_slip(v, steer, car):
    """(beta, r) of the kinematic single-track model at the centre of gravity."""
    beta = math.atan(car.l_r * math.tan(steer) / (car.l_f + car.l_r))
    return beta, v * math.cos(beta) * math.tan(steer) / (car.l_f + car.l_r)


@numba.njit(cache=True)
def blend_low_speed(x, car):
    """Blend beta and r of ``x`` into their kinematic values at low speed (module
    docstring), in place."""
    v = x[V]
    if v >= V_BLEND_HI:
        return
    w = min(max((v - V_BLEND_LO) / (V_BLEND_HI - V_BLEND_LO), 0.0), 1.0)
    beta_k, r_k = kinematic_slip(v, x[STEER], car)
    x[BETA] = w * x[BETA] + (1.0 - w) * beta_k
    x[R] = w * x[R] + (1.0 - w) * r_k


@numba.njit(cache=True)
def step(x, a_cmd, delta_cmd, car, k, dt, substeps):
    """One control step ``dt`` [s] of one car from ``x`` on a road of curvature ``k``:
    ``substeps`` Runge-Kutta-4 steps; a new state. The speed does not go below 0 (the car
    stops, it does not reverse)."""
    h = dt / substeps
    x = x.copy()
    y = np.empty(NXP)
    for _ in range(substeps):
        k1 = rhs(x, a_cmd, delta_cmd, car, k)
        for i in range(NXP):
            y[i] = x[i] + 0.5 * h * k1[i]
        k2 = rhs(y, a_cmd, delta_cmd, car, k)
        for i in range(NXP):
            y[i] = x[i] + 0.5 * h * k2[i]
        k3 = rhs(y, a_cmd, delta_cmd, car, k)
        for i in range(NXP):
            y[i] = x[i] + h * k3[i]
        k4 = rhs(y, a_cmd, delta_cmd, car, k)
        for i in range(NXP):
            x[i] = x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
        if x[V] < 0:
            x[V] = 0.0
        blend_low_speed(x, car)
    return x


@numba.njit(cache=True)
def lag_feedforward(a_cmd, a_now, tau, dt, cap):
    """The actuator input [m/s^2], held for ``dt`` [s], that takes a first-order lag of time
    constant ``tau`` [s] from ``a_now`` to ``a_cmd`` at the end of the step, within
    [-cap, cap]."""
    decay = math.exp(-dt / tau)
    u = (a_cmd - a_now * decay) / (1.0 - decay)
    return min(max(u, -cap), cap)


def _flat(car: _Car) -> list[float]:
    """``car`` as one row of floats (:func:`_car` reads it back)."""
    return [*car[:10], *car.tire, *car.steering, *car.longitudinal]


@numba.njit(cache=True)
def _car(r):
    """The :class:`_Car` of a row of :func:`_flat` (compiled code takes a float array
    faster than a tuple of named tuples)."""
    return _Car(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8], r[9],
                _Tire(r[10], r[11], r[12], r[13], r[14], r[15], r[16], r[17], r[18]),
                _Steering(r[19], r[20], r[21], r[22]),
                _Longitudinal(r[23], r[24], r[25], r[26]))


@numba.njit(cache=True)
def _step_cars(xs, u, direct, cars, kappa, dt, substeps, accel_ff, steer_ff):
    """:meth:`Plant.step` of every car: ``xs`` (cars, NXP) in place; ``cars``: their
    :func:`_flat` rows."""
    for i in range(xs.shape[0]):
        car, x = _car(cars[i]), xs[i]
        a_cmd = u[0, i]
        if accel_ff and not direct[i]:
            # What the road and the air take of the actuator's acceleration; none for a
            # car standing on its brakes (it is held, and its missing deceleration is not
            # a resistance to make up for: that kept the brakes on after a stop).
            held = x[V] <= 0.0 and x[ACC] <= 0.0
            resistance = 0.0 if held else (
                rhs(x, a_cmd, u[1, i], car, kappa[i])[V] - x[ACC])
            a_cmd = lag_feedforward(a_cmd - resistance, x[ACC], car.tau_accel, dt,
                                    car.mu * G)
        d_cmd = u[1, i]
        if steer_ff:
            d_cmd = lag_feedforward(d_cmd, x[STEER], car.tau_steer, dt, car.steering.max)
        xs[i] = step(x, a_cmd, d_cmd, car, kappa[i], dt, substeps)


class Plant:
    """The plants of a run's CAVs: their extra states (side slip, yaw rate, actuators) and
    the step that moves them.

    Args:
        params: the plant.
        axles: (l_f, l_r) [m] of each CAV, the planner's geometry.
        z0: the CAVs' initial Frenet states, shape (4, n_cav) [m, m, rad, m/s].
        a0: their initial acceleration [m/s^2], shape (n_cav,).
    """

    def __init__(self, params: PlantParams, axles, z0: np.ndarray, a0: np.ndarray):
        self.params = params
        self.cars = tuple(make_car(params, lf, lr) for lf, lr in axles)
        self._rows = np.array([_flat(car) for car in self.cars]).reshape(len(self.cars), -1)
        #: the plant state of each CAV, (n_cav, NXP)
        self.x = np.zeros((len(self.cars), NXP))
        for i, car in enumerate(self.cars):
            self.x[i, :4] = z0[:4, i]
            self.x[i, ACC] = a0[i]
            blend_low_speed(self.x[i], car)

    def step(self, u: np.ndarray, kappa, dt: float,
             direct: np.ndarray | None = None) -> np.ndarray:
        """Move every CAV one step under the commands ``u`` (2, n_cav) [m/s^2, rad];
        returns the new Frenet states (4, n_cav). ``kappa(s)`` is the road's curvature
        [1/m], taken at each CAV's position at the step's start (the road's curvature is
        constant, :class:`~platoonlc.models.road.Road`). ``direct`` marks the CAVs whose
        acceleration command goes to the actuator without the feedforward (emergency
        braking)."""
        n = len(self.cars)
        k = np.ascontiguousarray(np.broadcast_to(np.asarray(kappa(self.x[:, S]), float), (n,)))
        _step_cars(self.x, np.ascontiguousarray(u, float),
                   np.zeros(n, bool) if direct is None else np.asarray(direct, bool),
                   self._rows, k, float(dt), self.params.substeps,
                   self.params.accel_feedforward, self.params.steer_feedforward)
        return self.x[:, :4].T.copy()

    def actual(self) -> np.ndarray:
        """What the actuators deliver now, (2, n_cav): acceleration [m/s^2] and steering
        angle [rad]."""
        return np.array([self.x[:, ACC], self.x[:, STEER]])

    def slip(self) -> np.ndarray:
        """Side slip beta [rad] and yaw rate r [rad/s] of each CAV, (2, n_cav)."""
        return np.array([self.x[:, BETA], self.x[:, R]])


class VehicleMotion:
    """Every vehicle's motion over one step of the closed loop: the kinematic bicycle of
    eq. (1) (:func:`platoonlc.models.vehicle.euler_step`, no reversing) for all, and the
    CAVs moved by their :class:`Plant` where the run has one.

    Args:
        l_f, l_r: every vehicle's axle distances [m].
        cav_rows: the CAVs' rows.
        plant: the CAVs' plant, or None (the planner's own model moves them).
        curvature: the road's constant curvature [1/m] (the plant's).
    """

    def __init__(self, l_f: np.ndarray, l_r: np.ndarray, cav_rows: list[int],
                 plant: Plant | None, curvature: float):
        self.l_f, self.l_r, self.cav_rows = l_f, l_r, cav_rows
        self.plant, self.curvature = plant, curvature

    def step(self, z: np.ndarray, u: np.ndarray, kappa: np.ndarray, dt: float,
             direct: np.ndarray) -> np.ndarray:
        """The states after one step of ``dt`` [s] from ``z`` (4, vehicles) under ``u``
        (2, vehicles) on the curvature ``kappa`` at each vehicle [1/m]; ``direct`` marks
        the CAVs whose braking goes to the actuator without feedforward (:meth:`Plant.step`)."""
        z = euler_step(z, u, kappa, dt, self.l_f, self.l_r)
        z[3] = np.maximum(z[3], 0.0)
        if self.plant is not None:
            rows, curvature = self.cav_rows, self.curvature
            z[:, rows] = self.plant.step(u[:, rows], lambda _s: curvature, dt, direct=direct)
        return z
