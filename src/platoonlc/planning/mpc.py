"""The MPC path planner of paper eq. (6), one instance per CAV, CasADi + IPOPT.

Formulation (multiple shooting, stage-wise variables ``x0 u0 x1 u1 ... x_{N-1} u_{N-1} xN``):

* state ``x = [s, e_y, e_psi, v, a_prev, delta_prev]``: the Frenet bicycle state of eq. (1)
  plus the previous input, so that the input-rate bounds (6c) are stage-local;
* input ``u = [a, delta, eps]``: acceleration, steering and the ACC slack eps of (6i)-(6j);
* dynamics (6b): ``x_{k+1} = F(x_k, u_k)``, forward Euler of eq. (1) (eq. 2), from the one
  model definition in :mod:`platoonlc.models.vehicle`;
* cost (6a): ``sum_k ||Q (z_k - z_des)||^2 + c_s eps_k + ||R_u u_k||^2 + ||R_du du_k||^2``,
  with ``Q = diag(0, c_y, c_psi, c_v, c_d)`` and the gap ``d_k = s_ref_k - s_k``;
* the ACC row of the last input stage also counts the own braking distance
  ``v^2 / (2 b_term)`` (terminal safe-stopping condition, not in the paper);
* mode-specific parts enter through bounds only, so one solver serves all three modes:
  LC terminal set (6g) is a bound on ``e_y, e_psi`` at stage N; the TL free-space constraint
  (6h) is a bound on ``s_k``; the slacked ACC constraint (6i) is a bound on ``s_k - eps_k``.

The solver is built once per parameter set (``functools.lru_cache``) and reused by every
planner instance, every step, every mode and every scene.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field
from functools import lru_cache

import casadi as ca
import numpy as np

from platoonlc.config import PlannerParams
from platoonlc.models.vehicle import VehicleParams, euler_step

NX = 6  #: planner state size [s, e_y, e_psi, v, a_prev, delta_prev]
NU = 3  #: planner input size [a, delta, eps]
NP_FIXED = 4  #: fixed parameters [v_des, y_des, w_d, d_des]
#: Largest constraint violation accepted in a returned plan [m or m/s or rad].
FEASIBILITY_TOL = 1e-4


class Mode(enum.StrEnum):
    """Planner / FSM modes of the paper: Lane Keeping, Lane Change, Gap Regulation."""

    LK = "LK"
    LC = "LC"
    GR = "GR"


@dataclass(frozen=True)
class PlanRequest:
    """Everything one solve of eq. (6) needs, k = 0..N.

    Attributes:
        z0: current state [s, e_y, e_psi, v] (SI units).
        u_prev: input applied in the previous step [a, delta] (m/s^2, rad).
        mode: planner mode.
        y_des: desired lateral position e_y [m] (TL centre in LC, the current lane otherwise).
        v_des: desired speed [m/s].
        kappa: road curvature at each stage k = 0..N-1 [1/m], shape (N,).
        front_ub: upper bound on s_k - eps_k from the vehicles ahead, E[s_front] - d_safe [m],
            shape (N+1,); +inf where there is none (6i). Entry N-1 bounds
            s + v^2 / (2 b_term) instead (terminal safe stopping; see :func:`front_bound`).
        tl_lb, tl_ub: hard bounds on s_k from the TL rear and front vehicles (6h) [m],
            shape (N+1,); -inf / +inf where there is none. Used in LC mode only.
        s_ref: reference positions for the gap d_k = s_ref_k - s_k [m], shape (N+1,) (GR).
        d_des: desired gap d^i_des [m] (GR).
        ey_lb, ey_ub: lateral bounds on e_y_k, k >= 1 [m] (the set Z): the road in LC mode,
            the CAV's own lane in LK and GR mode; both already shrunk by half the width.
    """

    z0: np.ndarray
    u_prev: np.ndarray
    mode: Mode
    y_des: float
    v_des: float
    kappa: np.ndarray
    front_ub: np.ndarray
    tl_lb: np.ndarray | None = None
    tl_ub: np.ndarray | None = None
    s_ref: np.ndarray | None = None
    d_des: float = 0.0
    ey_lb: float = -np.inf
    ey_ub: float = np.inf


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one solve.

    Attributes:
        success: the solver converged and the plan meets every constraint.
        states: planned states, shape (N+1, 4): s [m], e_y [m], e_psi [rad], v [m/s].
        inputs: planned inputs, shape (N, 2): a [m/s^2], delta [rad].
        slack: ACC slack eps_k [m], shape (N,).
        cost: optimal cost [-] (nan if failed).
        solve_ms: wall time of the solve [ms].
        status: solver return status.
        iterations: solver iterations [-].
        w: the raw decision vector (the next warm start), None if failed.
    """

    success: bool
    states: np.ndarray
    inputs: np.ndarray
    slack: np.ndarray
    cost: float
    solve_ms: float
    status: str
    iterations: int
    w: np.ndarray | None = field(default=None, repr=False, compare=False)


@dataclass(frozen=True)
class _Layout:
    """Index bookkeeping of the stage-wise decision vector."""

    n: int

    @property
    def nw(self) -> int:
        return (self.n + 1) * NX + self.n * NU

    def x_idx(self, k: int) -> slice:
        start = k * (NX + NU)
        return slice(start, start + NX)

    def u_idx(self, k: int) -> slice:
        start = k * (NX + NU) + NX
        return slice(start, start + NU)

    def x_rows(self) -> np.ndarray:
        """Indices into w of every state, shape (N+1, NX)."""
        return np.array([np.arange(self.x_idx(k).start, self.x_idx(k).stop)
                         for k in range(self.n + 1)])

    def u_rows(self) -> np.ndarray:
        """Indices into w of every input, shape (N, NU)."""
        return np.array([np.arange(self.u_idx(k).start, self.u_idx(k).stop)
                         for k in range(self.n)])


#: Constraint rows per stage k < N: dynamics (NX), then rate of a, rate of delta, ACC.
NG_STAGE = NX + 3


def _symbolic_problem(pp: PlannerParams, vp: VehicleParams):
    """The NLP of eq. (6) as CasADi SX expressions: (w, p, f, g)."""
    n = pp.horizon
    lay = _Layout(n)
    w = ca.SX.sym("w", lay.nw)
    p = ca.SX.sym("p", NP_FIXED + n + (n + 1))
    v_des, y_des, w_d, d_des = p[0], p[1], p[2], p[3]
    kappa = p[NP_FIXED:NP_FIXED + n]
    s_ref = p[NP_FIXED + n:]
    f = 0
    g = []
    for k in range(n + 1):
        x = w[lay.x_idx(k)]
        # Speed is tracked along the road (ds/dt), so weaving cannot "save" speed error.
        kap = kappa[min(k, n - 1)]
        v_road = x[3] * ca.cos(x[2]) / (1 - x[1] * kap)
        f += (pp.c_y**2 * (x[1] - y_des) ** 2 + pp.c_psi**2 * x[2] ** 2
              + pp.c_v**2 * (v_road - v_des) ** 2 + w_d * (s_ref[k] - x[0] - d_des) ** 2)
        if k == n:
            break
        u = w[lay.u_idx(k)]
        f += (pp.c_s * u[2] + pp.c_s_quad * u[2] ** 2
              + pp.r_a**2 * u[0] ** 2 + pp.r_delta**2 * u[1] ** 2
              + pp.r_da**2 * (u[0] - x[4]) ** 2 + pp.r_ddelta**2 * (u[1] - x[5]) ** 2)
        z_next = euler_step(x[:4], u[:2], kappa[k], pp.dt, vp.l_f, vp.l_r, lib=ca)
        x_next = w[lay.x_idx(k + 1)]
        g.append(x_next - ca.vertcat(z_next, u[0], u[1]))
        g.append(u[0] - x[4])
        g.append(u[1] - x[5])
        if k < n - 1:
            g.append(x[0] - u[2])
        else:
            # Terminal safe-stopping condition: own braking distance counted in.
            g.append(x[0] + x[3] ** 2 / (2 * pp.terminal_brake) - u[2])
    return w, p, f, ca.vertcat(*g)


@lru_cache(maxsize=8)
def build_ipopt_solver(pp: PlannerParams, vp: VehicleParams) -> ca.Function:
    """IPOPT through a prebuilt ``nlpsol`` Function (``expand=True``), cached."""
    w, p, f, g = _symbolic_problem(pp, vp)
    opts = {
        "expand": True,
        "print_time": False,
        "error_on_fail": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": pp.max_iter,
        "ipopt.tol": pp.tol,
        "ipopt.acceptable_tol": 1e-4,
        "ipopt.acceptable_iter": 5,
        "ipopt.mu_strategy": "adaptive",
    }
    return ca.nlpsol("mpc_ipopt", "ipopt", {"x": w, "p": p, "f": f, "g": g}, opts)


class MPCPlanner:
    """One CAV's MPC path planner: holds the warm start, calls the shared solver.

    Lifecycle: construct once per CAV, then call :meth:`solve` every step. The previous
    solution, shifted one step, is the initial guess of the next solve.
    """

    def __init__(self, planner: PlannerParams, vehicle: VehicleParams):
        self.pp = planner
        self.vp = vehicle
        self.n = planner.horizon
        self._lay = _Layout(self.n)
        self._xi = self._lay.x_rows()
        self._ui = self._lay.u_rows()
        self._solver = build_ipopt_solver(planner, vehicle)
        self._w_prev: np.ndarray | None = None
        self._lbx_base, self._ubx_base = self._base_bounds()
        ng = self.n * NG_STAGE
        self._lbg_base = np.zeros(ng)
        self._ubg_base = np.zeros(ng)
        rows = np.arange(self.n) * NG_STAGE + NX
        dt = planner.dt
        self._lbg_base[rows] = vehicle.da_min * dt
        self._ubg_base[rows] = vehicle.da_max * dt
        self._lbg_base[rows + 1] = vehicle.ddelta_min * dt
        self._ubg_base[rows + 1] = vehicle.ddelta_max * dt
        self._lbg_base[rows + 2] = -np.inf
        self._ubg_base[rows + 2] = np.inf
        self._acc_rows = rows + 2

    def _base_bounds(self):
        lb = np.full(self._lay.nw, -np.inf)
        ub = np.full(self._lay.nw, np.inf)
        vp = self.vp
        xi, ui = self._xi, self._ui
        lb[xi[1:, 3]], ub[xi[1:, 3]] = vp.v_min, vp.v_max
        lb[ui[:, 0]], ub[ui[:, 0]] = vp.a_min, vp.a_max
        lb[ui[:, 1]], ub[ui[:, 1]] = vp.delta_min, vp.delta_max
        lb[ui[:, 2]] = 0.0
        return lb, ub

    def reset(self) -> None:
        """Forget the warm start (e.g. at the start of a new scene)."""
        self._w_prev = None

    def _initial_guess(self, x0: np.ndarray, s0: float) -> np.ndarray:
        if self._w_prev is not None:
            w = self._w_prev.copy()
            w[self._xi[:, 0]] -= s0
            xs = w[self._xi]
            us = w[self._ui]
            xs[:-1] = xs[1:]
            us[:-1] = us[1:]
            w[self._xi] = xs
            w[self._ui] = us
            w[self._xi[0]] = x0
            return w
        w = np.zeros(self._lay.nw)
        k = np.arange(self.n + 1)
        xs = np.tile(x0, (self.n + 1, 1))
        xs[:, 0] = x0[0] + k * self.pp.dt * x0[3]
        w[self._xi] = xs
        us = np.zeros((self.n, NU))
        us[:, 0], us[:, 1] = x0[4], x0[5]
        w[self._ui] = us
        return w

    def solve(self, req: PlanRequest, commit: bool = True) -> PlanResult:
        """Solve eq. (6) for ``req``.

        Args:
            req: the problem data of this step.
            commit: keep the solution as the next warm start if it succeeds (a trial
                LC solve that is not adopted passes False).
        """
        n = self.n
        # Work relative to the current position: s is shifted by s0 in and out.
        s0 = float(req.z0[0])
        x0 = np.concatenate([np.asarray(req.z0, float), np.asarray(req.u_prev, float)])
        x0[0] = 0.0
        lbx, ubx = self._lbx_base.copy(), self._ubx_base.copy()
        xi = self._xi
        lbx[xi[0]] = x0
        ubx[xi[0]] = x0
        v0 = x0[3]
        lbx[xi[1:, 1]] = min(req.ey_lb, x0[1])
        ubx[xi[1:, 1]] = max(req.ey_ub, x0[1])
        lbx[xi[1:, 3]] = min(self.vp.v_min, v0)
        ubx[xi[1:, 3]] = max(self.vp.v_max, v0)
        ubg = self._ubg_base.copy()
        ubg[self._acc_rows] = req.front_ub[:n] - s0
        if req.mode is Mode.LC:
            lbx[xi[n, 1]] = ubx[xi[n, 1]] = req.y_des
            lbx[xi[n, 2]] = ubx[xi[n, 2]] = 0.0
            # delta_{N-1} = 0 makes the terminal set an equilibrium (control invariant).
            lbx[xi[n, 5]] = ubx[xi[n, 5]] = 0.0
            if req.tl_lb is not None:
                lbx[xi[1:, 0]] = req.tl_lb[1:] - s0
            if req.tl_ub is not None:
                ubx[xi[1:, 0]] = req.tl_ub[1:] - s0
        if np.any(lbx > ubx):
            return self._failure("infeasible_bounds")
        if req.mode is Mode.GR and req.s_ref is not None:
            w_d, s_ref = self.pp.q_d**2, np.asarray(req.s_ref, float) - s0
        else:
            w_d, s_ref = 0.0, np.zeros(n + 1)
        p = np.concatenate([[req.v_des, req.y_des, w_d, req.d_des],
                            np.broadcast_to(req.kappa, (n,)), s_ref])
        w0 = self._initial_guess(x0, s0)
        t0 = time.perf_counter()
        sol = self._solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=self._lbg_base, ubg=ubg)
        solve_ms = 1e3 * (time.perf_counter() - t0)
        stats = self._solver.stats()
        w = np.asarray(sol["x"]).ravel()
        gval = np.asarray(sol["g"]).ravel()
        viol = max(
            float(np.max(np.maximum(self._lbg_base - gval, 0.0), initial=0.0)),
            float(np.max(np.maximum(gval - ubg, 0.0), initial=0.0)),
            float(np.max(np.maximum(lbx - w, 0.0))),
            float(np.max(np.maximum(w - ubx, 0.0))),
        )
        ok = bool(stats.get("success", False)) and viol <= FEASIBILITY_TOL
        w[xi[:, 0]] += s0
        if ok and commit:
            self._w_prev = w
        return PlanResult(
            success=ok,
            states=w[xi[:, :4]],
            inputs=w[self._ui[:, :2]],
            slack=w[self._ui[:, 2]],
            cost=float(sol["f"]) if ok else float("nan"),
            solve_ms=solve_ms,
            status=str(stats.get("return_status", "unknown")),
            iterations=int(stats.get("iter_count", -1)),
            w=w if ok else None,
        )

    def adopt(self, res: PlanResult) -> None:
        """Make a plan found by a trial solve (``commit=False``) the next warm start."""
        if res.success and res.w is not None:
            self._w_prev = res.w

    def _failure(self, status: str) -> PlanResult:
        n = self.n
        return PlanResult(False, np.full((n + 1, 4), np.nan), np.full((n, 2), np.nan),
                          np.full(n, np.nan), float("nan"), 0.0, status, 0)

