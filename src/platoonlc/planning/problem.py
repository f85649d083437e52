"""The NLP of paper eq. (6) as CasADi expressions, shared by every solver backend.

Decision vector, stage-wise: ``w = x0 u0 x1 u1 ... x_{N-1} u_{N-1} xN`` with

* state ``x = [s, e_y, e_psi, v, a_prev, delta_prev, sigma]``: the Frenet bicycle state of
  eq. (1), the previous input, so that the input-rate bounds (6c) are stage-local, and
  sigma, the distance driven measured along the lane being tracked
  (``sigma_{k+1} = sigma_k + dt v_k / (1 - kappa_k y_des)``, ``sigma_0 = s_0``), which the
  gap term of GR mode uses in place of s (see :func:`symbolic_problem`);
* input ``u = [a, delta, eps]``: acceleration, steering and the ACC slack eps of (6i)-(6j);
* with a steering-acceleration bound (``vehicle.steer_accel_max``), one more state,
  ``ddelta_prev``, the last steering change ``delta_{k-1} - delta_{k-2}``, and one more row
  per stage, the change of the steering change ``(delta_k - delta_{k-1}) - ddelta_prev``
  (:class:`Layout` ``steer_accel``).

Constraint rows per stage k < N: dynamics (6b) ``x_{k+1} - F(x_k, u_k)`` (NX rows, forward
Euler of eq. (1) from :mod:`platoonlc.models.vehicle`), the rate of a, the rate of delta, and
the ACC row ``s_k - eps_k``. Two ACC rows are safe-stopping rows instead: row 0 bounds
``s_1 + v_1^2 / (2 b_term) - eps_0`` (stop behind every leader that brakes from now) and
the last one ``s_N + v_N^2 / (2 b_term) - eps`` (stop behind the predicted leader, from the
plan's last state; ``planner.safe_stop_terminal = False`` makes it the plain row on s_N);
the terminal slack is scaled so that a metre of it costs ``c_s_terminal``. With
``planner.brake_jerk`` > 0 both stopping distances also count the ramp of the braking
from the stage's acceleration to -b_term (see ``stopping``). The rows bound
s_1 .. s_{N-2} and s_N (s_{N-1} lies between them).

Cost (6a) in least-squares form, ``f = ||r(w, p)||^2 + c_s * sum_k eps_k``: the residual
vector ``r`` holds every weighted tracking, input and input-rate term. IPOPT uses ``f`` with
its exact Hessian; the real-time backend uses the Gauss-Newton Hessian ``2 J_r^T J_r`` plus
``curvature``, the one second-order term of the residuals that Gauss-Newton must not drop
(see :func:`symbolic_problem`).
Parameters ``p = [v_des, y_des, q_d, d_des, l_f, l_r, kappa_0..kappa_{N-1},
s_ref_0..s_ref_N, y_ref_0..y_ref_N, psi_ref_0..psi_ref_N]``: the axle distances are
parameters, so one prebuilt solver plans every CAV with that CAV's own geometry; ``y_ref``
and ``psi_ref`` are the lateral position and heading tracked at each stage (y_des and 0,
except on the timed lane-change path of ``coordination.lc_duration_s``), while ``y_des``
is the lane whose length sigma measures.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from numpy.typing import NDArray  # (Layout.np, its parameter count, shadows numpy there)

from platoonlc.config import PlannerParams
from platoonlc.models.vehicle import euler_step, rss_stopping_distance, stopping_distance

NX = 7  #: planner state size [s, e_y, e_psi, v, a_prev, delta_prev, sigma]
NU = 3  #: planner input size [a, delta, eps]
NP_FIXED = 6  #: fixed parameters [v_des, y_des, q_d, d_des, l_f, l_r]
NG_STAGE = NX + 3  #: constraint rows per stage k < N: dynamics, rate a, rate delta, ACC
NG_PATH = 3  #: the non-dynamics rows of a stage
DDELTA_PREV = NX  #: index of the last steering change, the state of a steering-acceleration bound


@dataclass(frozen=True)
class Layout:
    """Index bookkeeping of the stage-wise decision vector for horizon ``n``; with
    ``steer_accel`` the state has ``ddelta_prev`` (index DDELTA_PREV) and each stage a row
    on the change of the steering change, after its ACC row."""

    n: int
    steer_accel: bool = False

    @property
    def nx(self) -> int:
        """State size."""
        return NX + int(self.steer_accel)

    @property
    def n_path(self) -> int:
        """Non-dynamics rows per stage."""
        return NG_PATH + int(self.steer_accel)

    @property
    def ng_stage(self) -> int:
        """Constraint rows per stage k < N."""
        return self.nx + self.n_path

    @property
    def nw(self) -> int:
        """Number of decision variables."""
        return (self.n + 1) * self.nx + self.n * NU

    @property
    def ng(self) -> int:
        """Number of constraint rows."""
        return self.n * self.ng_stage

    @property
    def np(self) -> int:
        """Number of parameters."""
        return NP_FIXED + self.n + 3 * (self.n + 1)

    def x_idx(self, k: int) -> slice:
        start = k * (self.nx + NU)
        return slice(start, start + self.nx)

    def u_idx(self, k: int) -> slice:
        start = k * (self.nx + NU) + self.nx
        return slice(start, start + NU)

    def x_rows(self) -> NDArray:
        """Indices into w of every state, shape (N+1, nx)."""
        return np.array([np.arange(self.x_idx(k).start, self.x_idx(k).stop)
                         for k in range(self.n + 1)])

    def u_rows(self) -> NDArray:
        """Indices into w of every input, shape (N, NU)."""
        return np.array([np.arange(self.u_idx(k).start, self.u_idx(k).stop)
                         for k in range(self.n)])

    def dynamics_rows(self) -> NDArray:
        """Indices into g of the dynamics rows (6b), shape (N * nx,)."""
        return (np.arange(self.n)[:, None] * self.ng_stage
                + np.arange(self.nx)[None, :]).ravel()


@dataclass(frozen=True)
class SymbolicProblem:
    """Eq. (6) as SX expressions: decision vector, parameters, residuals, cost, constraints."""

    w: ca.SX
    p: ca.SX
    residual: ca.SX
    linear_cost: ca.SX | float
    g: ca.SX
    #: positive semidefinite correction of the Gauss-Newton Hessian (nw x nw, diagonal)
    curvature: ca.SX

    @property
    def f(self) -> ca.SX:
        """The cost (6a): ``||r||^2 + c_s * sum eps``."""
        return ca.dot(self.residual, self.residual) + self.linear_cost


@lru_cache(maxsize=8)
def symbolic_problem(pp: PlannerParams, steer_accel: bool = False) -> SymbolicProblem:
    """Build eq. (6) for the planner parameters (the vehicle's axles are in ``p``); with
    ``steer_accel`` the rows of a steering-acceleration bound (:class:`Layout`). Built
    once per parameter set and layout (about 0.2 s at N = 80): the fast backend and its
    IPOPT rescue share it (CasADi's expressions are immutable)."""
    n = pp.horizon
    lay = Layout(n, steer_accel)
    w = ca.SX.sym("w", lay.nw)
    p = ca.SX.sym("p", lay.np)
    v_des, y_des, q_d, d_des, l_f, l_r = (p[i] for i in range(NP_FIXED))
    kappa = p[NP_FIXED:NP_FIXED + n]
    s_ref = p[NP_FIXED + n:NP_FIXED + 2 * n + 1]
    y_ref = p[NP_FIXED + 2 * n + 1:NP_FIXED + 3 * n + 2]
    psi_ref = p[NP_FIXED + 3 * n + 2:]
    res = []
    lin: ca.SX | float = 0
    g = []
    curv = ca.SX(lay.nw, lay.nw)
    sqrt_cs_quad = float(np.sqrt(pp.c_s_quad))

    def stopping(v, a):
        """The CAV's stopping distance [m]: at b_term, built up at planner.brake_jerk, or
        by the RSS rule (planner.safe_distance = "rss")."""
        if pp.rss:
            return rss_stopping_distance(v, a, pp.response_time + pp.rss_margin_s,
                                         pp.rss_brake, lib=ca)
        return stopping_distance(v, a, pp.terminal_brake, pp.brake_jerk, lib=ca)
    for k in range(n + 1):
        x = w[lay.x_idx(k)]
        # Speed is tracked along the lane (v cos e_psi), so weaving cannot "save" speed
        # error (planner.track_lane_speed; False tracks v, as the paper). (Not ds/dt: its
        # factor 1 / (1 - e_y kappa) would reward the inside of a curve, and a CAV short of
        # speed would bang between its lane edges.)
        v_lane = x[3] * ca.cos(x[2]) if pp.track_lane_speed else x[3]
        if pp.track_lane_speed:
            # The lane-speed residual is the only nonlinear residual, and its curvature in
            # e_psi is large exactly when the CAV is held below v_des (a leader ahead): the
            # exact Hessian of c_v^2 (v cos e_psi - v_des)^2 has 2 c_v^2 (v_des - v cos
            # e_psi) v cos e_psi on the e_psi diagonal, which Gauss-Newton drops. Without
            # it the GN model of a plan held 10 m/s below v_des is almost flat in e_psi
            # while its gradient is not, so each real-time step overshoots to the
            # mirror-image weave and the closed loop steers left-right at every step. Only
            # the non-negative part is kept, so the Hessian stays positive semidefinite.
            i_psi = lay.x_idx(k).start + 2
            curv[i_psi, i_psi] = (2 * pp.c_v**2 * ca.fmax(v_des - v_lane, 0)
                                  * ca.fmax(v_lane, 0))
        # The gap d = s_ref - sigma counts the distance driven, not the progress along the
        # road: with s, any heading "lost" progress (1 - cos e_psi) that a CAV falling back
        # to its slot is paid for, and GR plans wove inside the horizon, left and right on
        # alternate steps (the steering chatter of docs/solver.md). Driving along the lane,
        # sigma = s.
        res += [pp.c_y * (x[1] - y_ref[k]), pp.c_psi * (x[2] - psi_ref[k]),
                pp.c_v * (v_lane - v_des),
                q_d * (s_ref[k] - (x[6] if pp.gap_on_distance_driven else x[0]) - d_des)]
        if k == n:
            break
        u = w[lay.u_idx(k)]
        res += [sqrt_cs_quad * u[2], pp.r_a * u[0], pp.r_delta * u[1],
                pp.r_da * (u[0] - x[4]), pp.r_ddelta * (u[1] - x[5])]
        lin += pp.c_s * u[2]
        z_next = euler_step(x[:4], u[:2], kappa[k], pp.dt, l_f, l_r, lib=ca)
        x_next = w[lay.x_idx(k + 1)]
        sigma_next = x[6] + pp.dt * x[3] / (1 - kappa[k] * y_des)
        carried = [u[1] - x[5]] if steer_accel else []
        g.append(x_next - ca.vertcat(z_next, u[0], u[1], sigma_next, *carried))
        g.append(u[0] - x[4])
        g.append(u[1] - x[5])
        if k == 0:
            # Safe stopping after this step against every leader braking from now: with
            # x_0 fixed, s_1 and v_1 = v_0 + dt a_0 depend on stage 0 only.
            g.append(z_next[0] + stopping(z_next[3], u[0]) - u[2])
        elif k < n - 1:
            # With the RSS rows every stage keeps the rule from its own state (the plan sees
            # the rule coming and eases off within its jerk bound, instead of meeting it at
            # the brake-now row with an acceleration it cannot shed in time).
            # The RSS rows bound the distance driven, sigma, not the progress s: a plan
            # that must slow faster than its jerk bound allows would otherwise "brake" by
            # weaving (progress is v cos e_psi, the stopping distance counts v); sigma >= s
            # driving along the lane, so the row is the same straight ahead and no looser.
            g.append(x[6] + stopping(x[3], u[0]) - u[2] if pp.rss else x[0] - u[2])
        elif pp.safe_stop_terminal:
            # Terminal safe-stopping condition on the plan's last state x_N = F(x_{N-1},
            # u_{N-1}) (stage-local through F): own braking distance counted in. Its slack
            # is scaled so that one metre of it costs c_s_terminal while the cost gradient
            # stays c_s (a 40x larger linear cost doubled the QP time).
            s_end = sigma_next if pp.rss else z_next[0]
            g.append(s_end + stopping(z_next[3], u[0])
                     - u[2] * (pp.c_s / pp.c_s_terminal))
        else:
            g.append(z_next[0] - u[2])  # the paper's ACC row, on s_N
        if steer_accel:
            g.append(u[1] - x[5] - x[DDELTA_PREV])  # the change of the steering change
    return SymbolicProblem(w=w, p=p, residual=ca.vertcat(*res), linear_cost=lin,
                           g=ca.vertcat(*g), curvature=curv)
