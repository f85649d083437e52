"""The kinematic bicycle model in the Frenet frame (paper eq. 1) and its Euler step (eq. 2).

One definition serves both the numpy simulator and the CasADi planner: the functions take
the math backend (``numpy`` or ``casadi``) as an argument, so the two can never drift apart.

State ``z = [s, e_y, e_psi, v]``: arc length [m], lateral offset [m], heading error [rad],
speed at the centre of gravity [m/s]. Input ``u = [a, delta]``: acceleration [m/s^2] and
front steering angle [rad].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoonlc.errors import ConfigError

#: Indices of the state vector z.
S, EY, EPSI, V = 0, 1, 2, 3
#: Indices of the input vector u.
A, DELTA = 0, 1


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
        da_min: lower bound of the acceleration rate [m/s^3].
        da_max: upper bound of the acceleration rate [m/s^3].
        ddelta_min: lower bound of the steering rate [rad/s].
        ddelta_max: upper bound of the steering rate [rad/s].
    """

    l_f: float = 2.235
    l_r: float = 2.235
    width: float = 2.0
    v_min: float = 1.0
    v_max: float = 32.0
    a_min: float = -3.0
    a_max: float = 2.0
    delta_min: float = -0.4
    delta_max: float = 0.4
    da_min: float = -2.0
    da_max: float = 2.0
    ddelta_min: float = -0.3
    ddelta_max: float = 0.3

    def __post_init__(self) -> None:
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
        if self.l_f <= 0 or self.l_r <= 0 or self.width <= 0:
            raise ConfigError("vehicle.l_f, vehicle.l_r and vehicle.width must be > 0")

    @property
    def wheelbase(self) -> float:
        """l_f + l_r [m]; also taken as the CAV's body length (as the paper's d_safe does)."""
        return self.l_f + self.l_r

    @property
    def length(self) -> float:
        """Body length of a CAV [m] (= wheelbase, as in the paper's d_safe = 2 + l_f + l_r)."""
        return self.wheelbase


def bicycle_rhs(z, u, kappa, l_f, l_r, lib=np):
    """Time derivative of the Frenet kinematic bicycle, paper eq. (1).

    Args:
        z: state [s, e_y, e_psi, v] (rows; numpy arrays of shape (4,) or (4, n), or CasADi).
        u: input [a, delta].
        kappa: curvature of the reference line at s [1/m].
        l_f, l_r: axle distances [m].
        lib: ``numpy`` or ``casadi`` (the math backend).

    Returns:
        [ds/dt, de_y/dt, de_psi/dt, dv/dt] in the backend's array type.
    """
    s_dot_den = 1 - z[EY] * kappa
    ds = z[V] * lib.cos(z[EPSI]) / s_dot_den
    dey = z[V] * lib.sin(z[EPSI])
    depsi = z[V] * (lib.tan(u[DELTA]) / (l_f + l_r) - kappa * lib.cos(z[EPSI]) / s_dot_den)
    dv = u[A]
    if lib is np:
        return np.stack([ds, dey, depsi, dv * np.ones_like(ds)])
    return lib.vertcat(ds, dey, depsi, dv)


def euler_step(z, u, kappa, dt, l_f, l_r, lib=np):
    """One forward-Euler step of eq. (1) with sampling time ``dt`` [s], paper eq. (2)."""
    return z + dt * bicycle_rhs(z, u, kappa, l_f, l_r, lib)

