"""The MPC path planner of paper eq. (6), one instance per CAV.

The problem (stage-wise multiple shooting, least-squares cost, slacked ACC rows) is built in
:mod:`platoonlc.planning.problem`; the solver behind it is a backend of
:mod:`platoonlc.planning.backends` (``planner.solver``: ``fast`` real-time SQP iterations
with HPIPM, or the ``ipopt`` reference). Mode-specific parts enter through bounds only, so one
prebuilt solver serves all three modes:

* LC terminal set (6g): bounds on ``e_y, e_psi`` (and ``delta_{N-1} = 0``) at stage N;
* TL free-space constraint (6h): bounds on ``s_k``;
* slacked ACC constraint (6i): the upper bound of the row ``s_k - eps_k``;
* the lateral set Z: bounds on ``e_y_k``.

The planner works in ``s`` relative to the CAV's current position and keeps the previous plan,
shifted one step, as the next initial guess.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np

from platoonlc.config import PlannerParams
from platoonlc.models.vehicle import VehicleParams, euler_kernel, steer_toward_kernel
from platoonlc.numerics import np_max, np_min
from platoonlc.planning.backends import QP_TOL, NLPData, make_backend
from platoonlc.planning.problem import DDELTA_PREV, NU, NX, Layout

#: An LC solve whose warm start ends farther than this from the TL centre starts from a
#: quintic lane-change guess instead [m].
LC_GUESS_TOL = 0.5
#: Floor of the speed used to build that guess [m/s] and bound of its heading [-] (sin).
V_GUESS_MIN = 1.0
PSI_GUESS_MAX = 0.5
#: Factor on the release rate of the brake that just lets a CAV braking too hard for its
#: speed stay at v >= v_min (:meth:`MPCPlanner._stop_release`) [-].
STOP_RELEASE_MARGIN = 1.5
#: Index of sigma, the distance driven along the lane, in the planner state.
SIGMA = NX - 1
#: Time constant of the heading return of the reference rollout behind the LK/GR heading
#: funnel [s].
HEADING_RETURN_TIME = 0.5
#: A rollout's heading counts as returned below this [rad].
HEADING_SETTLED = 1e-4
#: A warm start counts as outside the LK/GR funnel only beyond this [m or rad]: a plan
#: that rides a funnel bound sits on it up to the solver's tolerance.
FUNNEL_TOL = 1e-6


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
        ddelta_prev: the steering change of the previous step, delta_{-1} - delta_{-2}
            [rad] (read with a steering-acceleration bound, vehicle.steer_accel_max).
        mode: planner mode.
        y_des: desired lateral position e_y [m] (TL centre in LC, the current lane otherwise).
        v_des: desired speed [m/s].
        kappa: road curvature at each stage k = 0..N-1 [1/m], shape (N,).
        front_ub: upper bound on s_k - eps_k from the vehicles ahead, E[s_front] - d_safe [m],
            shape (N+1,); +inf where there is none (6i). Entry 0 bounds s_1 + v_1^2 / (2 b_term)
            against every leader braking from now, entry N bounds s_N + v_N^2 / (2 b_term)
            against the predicted leaders (safe stopping; see :func:`front_bound`); entry
            N-1 is not used.
        tl_lb, tl_ub: hard bounds on s_k from the TL rear and front vehicles (6h) [m],
            shape (N+1,); -inf / +inf where there is none. Used in LC mode only.
        s_ref: reference positions for the gap d_k = s_ref_k - sigma_k (sigma: the distance
            driven, or s with planner.gap_on_distance_driven = False) [m], shape (N+1,) (GR,
            and LC of a follower that keeps its slot, coordination.lc_keeps_slot).
        d_des: desired gap d^i_des [m] (where s_ref is given).
        ey_lb, ey_ub: lateral bounds on e_y_k, k >= 1 [m] (the set Z): the road in LC mode,
            the CAV's own lane in LK and GR mode; both already shrunk by half the width.
        y_ref, psi_ref: lateral position [m] and heading [rad] tracked at each stage, shape
            (N+1,); None: y_des and 0 (a timed lane-change path sets them,
            coordination.lc_duration_s).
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
    y_ref: np.ndarray | None = None
    psi_ref: np.ndarray | None = None
    ddelta_prev: float = 0.0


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


def release_step(a0: float, v0: float, dt: float, da_hi: float) -> float:
    """The bound on the increase of a per step [m/s^2] for a car braking at ``a0`` [m/s^2]
    at ``v0`` [m/s] above the lowest speed: from a < 0 at jerk j the car loses a^2 / (2 j)
    of speed before a reaches 0, so below v = a^2 / (2 j) it could not stay at v >= v_min
    (a car coming to a stop releases its brakes at once). ``da_hi`` [m/s^2 per step],
    widened to the jerk that just avoids it, with STOP_RELEASE_MARGIN, where needed."""
    if a0 >= 0 or not np.isfinite(da_hi):
        return da_hi
    if v0 <= 0:
        need = -a0
    else:
        # speed lost while a climbs from a0 at the bound: a0^2 dt / (2 da) (+ one step)
        need = a0 * a0 * dt / (2.0 * max(v0 + a0 * dt, 1e-3))
    return STOP_RELEASE_MARGIN * need if need > da_hi else da_hi


#: Entries of the parameter array of :func:`_rollout_into`.
(_DT, _WB, _LF, _LR, _DA_LO, _DD_LO, _DD_HI, _Q, _D_MIN, _D_MAX, _A_MIN, _V_MIN, _T_RETURN,
 _SETTLED, _STOP_TIME) = range(15)


@numba.njit(cache=True)
def _rollout_into(xs, us, x0, kappa, d_cap, r_cap, a_lo, par, accel):
    """The loop of :meth:`MPCPlanner._rollout`, compiled: writes the states ``xs`` (every
    row) and the inputs ``us`` (columns a and delta; the caller zeroes them). ``d_cap``,
    ``r_cap`` (the lateral limits) and ``a_lo`` are empty where not given; in ``par`` the
    settled heading and the smooth stop's time constant are NaN where not given."""
    n = us.shape[0]
    dt, wb, l_f, l_r = par[_DT], par[_WB], par[_LF], par[_LR]
    da_lo, dd_lo, dd_hi, q = par[_DA_LO], par[_DD_LO], par[_DD_HI], par[_Q]
    a_min, v_min, t_return = par[_A_MIN], par[_V_MIN], par[_T_RETURN]
    settled, stop_time = par[_SETTLED], par[_STOP_TIME]
    has_settled, has_stop = not math.isnan(settled), not math.isnan(stop_time)
    xs[0] = x0
    s, y, h, v = x0[0], x0[1], x0[2], x0[3]
    acc, delta = x0[4], x0[5]
    change = x0[DDELTA_PREV] if accel else 0.0
    for k in range(n):
        kap = kappa[k]
        if v > V_GUESS_MIN:
            yaw_rate = kap * v * math.cos(h) / (1.0 - y * kap) - h / t_return
            target = math.atan(wb * yaw_rate / v)
        else:
            target = delta
        d_lo, d_hi, r_lo, r_hi = par[_D_MIN], par[_D_MAX], dd_lo, dd_hi
        if d_cap.size:
            d_lo, d_hi = max(d_lo, -d_cap[k]), min(d_hi, d_cap[k])
            r_lo, r_hi = max(r_lo, -r_cap[k]), min(r_hi, r_cap[k])
        if accel:
            # at the steering-acceleration bound too, easing off not to overshoot
            delta, change = steer_toward_kernel(delta, change, min(max(target, d_lo), d_hi),
                                                r_lo, r_hi, q)
        else:
            delta = min(max(target, delta + r_lo, d_lo), delta + r_hi, d_hi)
        acc = max(acc + da_lo, a_lo[k] if a_lo.size else a_min)
        if has_stop:
            # the smooth stop at its own speed: the plan cannot stop more abruptly
            acc = max(acc, -max(v - v_min, 0.0) / stop_time)
        if v + acc * dt < v_min:
            acc = min((v_min - v) / dt, 0.0)
        s, y, h, v = euler_kernel(s, y, h, v, acc, delta, kap, dt, l_f, l_r)
        us[k, 0], us[k, 1] = acc, delta
        xs[k + 1, 0], xs[k + 1, 1], xs[k + 1, 2], xs[k + 1, 3] = s, y, h, v
        xs[k + 1, 4], xs[k + 1, 5], xs[k + 1, SIGMA] = acc, delta, s
        if accel:
            xs[k + 1, DDELTA_PREV] = change
        if has_settled and delta == target and abs(h) <= settled:
            for j in range(k + 2, n + 1):
                xs[j] = xs[k + 1]
            for j in range(k + 1, n):
                us[j] = us[k]
            break


@numba.njit(cache=True)
def _shift_plan(w, w_prev, xi, ui, x0, s0):
    """The plan ``w_prev`` shifted one stage into ``w`` (the last stage kept), its s and
    sigma made relative to ``s0`` [m], and stage 0's state ``x0``; ``xi`` and ``ui`` are
    the rows of the states and the inputs."""
    w[:] = w_prev
    for k in range(xi.shape[0]):
        w[xi[k, 0]] -= s0
        w[xi[k, SIGMA]] -= s0
    for k in range(xi.shape[0] - 1):
        for j in range(xi.shape[1]):
            w[xi[k, j]] = w[xi[k + 1, j]]
    for k in range(ui.shape[0] - 1):
        for j in range(ui.shape[1]):
            w[ui[k, j]] = w[ui[k + 1, j]]
    for j in range(xi.shape[1]):
        w[xi[0, j]] = x0[j]


@numba.njit(cache=True)
def _shift_s(w, xi, s0):
    """s and sigma of every stage of the plan ``w`` moved by ``s0`` [m]."""
    for k in range(xi.shape[0]):
        w[xi[k, 0]] += s0
        w[xi[k, SIGMA]] += s0


@numba.njit(cache=True)
def _start_bounds(lbx, ubx, ubg, lbx_base, ubx_base, ubg_base, xi, x0, v_lo, v_hi,
                  acc_rows, front_ub, acc_entries, s0, open_first):
    """A solve's bounds before its mode's: the bases, stage 0's state fixed at ``x0``, the
    speed of stages 1..N within [``v_lo``, ``v_hi``], the ACC rows' upper bounds from
    ``front_ub`` [m] relative to ``s0`` (the first one open with ``open_first``)."""
    lbx[:] = lbx_base
    ubx[:] = ubx_base
    ubg[:] = ubg_base
    for j in range(xi.shape[1]):
        lbx[xi[0, j]] = x0[j]
        ubx[xi[0, j]] = x0[j]
    for k in range(1, xi.shape[0]):
        lbx[xi[k, 3]] = v_lo
        ubx[xi[k, 3]] = v_hi
    for k in range(acc_rows.size):
        ubg[acc_rows[k]] = front_ub[acc_entries[k]] - s0
    if open_first:
        ubg[acc_rows[0]] = np.inf


@numba.njit(cache=True)
def _funnel_bounds(psi_max, ey_lo, ey_hi, slow, fast, hmax, ey_lb, ey_ub):
    """The funnel of :meth:`MPCPlanner._funnel` from its two rollouts' states (stages
    1..N): |e_psi| within the slow rollout's heading or ``hmax``, e_y within the lane
    [``ey_lb``, ``ey_ub``] widened to the fast one's e_y."""
    for k in range(psi_max.size):
        psi_max[k] = np_max(abs(slow[k + 1, 2]), hmax)
        ey = fast[k + 1, 1]
        ey_lo[k] = np_min(ey, ey_lb)
        ey_hi[k] = np_max(ey, ey_ub)


@numba.njit(cache=True)
def _impose_funnel(lbx, ubx, w0, ey_rows, psi_rows, psi_max, ey_lo, ey_hi, tol):
    """The funnel's bounds into ``lbx`` and ``ubx`` at the e_y and e_psi rows of stages
    1..N; returns whether the warm start ``w0`` leaves them by more than ``tol``."""
    for k in range(ey_rows.size):
        lbx[ey_rows[k]], ubx[ey_rows[k]] = ey_lo[k], ey_hi[k]
        lbx[psi_rows[k]], ubx[psi_rows[k]] = -psi_max[k], psi_max[k]
    outside = False
    for rows in (ey_rows, psi_rows):
        for i in rows:
            if w0[i] < lbx[i] - tol or w0[i] > ubx[i] + tol:
                outside = True
    return outside


@numba.njit(cache=True)
def _smooth_stop_floor(lbx, ubg, a_rows, rate_rows, v_hat, a0, stop_time):
    """The floor of :meth:`MPCPlanner._smooth_stop` on a_k (the entries ``a_rows`` of
    ``lbx``): -max(v_hat_k, 0) / stop_time, never above a0 plus the rate bounds (the
    entries ``rate_rows`` of ``ubg``) summed up to stage k."""
    reach = 0.0
    for k in range(a_rows.size):
        # numpy's cumsum: its first term as it is (0.0 + -0.0 would be 0.0)
        reach = ubg[rate_rows[k]] if k == 0 else reach + ubg[rate_rows[k]]
        floor = np_min(-np_max(v_hat[k], 0.0) / stop_time, a0 + reach)
        lbx[a_rows[k]] = np_max(lbx[a_rows[k]], floor)


@numba.njit(cache=True)
def _within(lo, hi, rows, cap):
    """Tighten the bounds ``lo``, ``hi`` at ``rows`` to [-cap, cap] (entry by entry)."""
    for k in range(rows.size):
        i = rows[k]
        lo[i] = np_max(lo[i], -cap[k])
        hi[i] = np_min(hi[i], cap[k])


class MPCPlanner:
    """One CAV's MPC path planner: holds the warm start, calls the shared solver.

    Lifecycle: construct once per CAV, then call :meth:`solve` every step. The previous
    solution, shifted one step, is the initial guess of the next solve. ``vehicle`` holds
    this CAV's own axle distances and width (:meth:`VehicleParams.with_body`), the same ones
    the simulator moves it with.
    """

    def __init__(self, planner: PlannerParams, vehicle: VehicleParams):
        self.pp = planner
        self.vp = vehicle
        self.n = planner.horizon
        self._accel = vehicle.steer_accel_limited
        self._lay = Layout(self.n, self._accel)
        self._xi = self._lay.x_rows()
        self._ui = self._lay.u_rows()
        self._backend = make_backend(planner, steer_accel=self._accel)
        self._w_prev: np.ndarray | None = None
        #: this CAV's warm-start buffers of the native QP path (planner.qp_warm_start)
        self._qp_warm: dict[bytes, np.ndarray] = {}
        #: called as ``recorder(mode, nlp_data)`` before every solve (``bench-solver``)
        self.recorder: Callable[[Mode, NLPData], None] | None = None
        self._lbx_base, self._ubx_base = self._base_bounds()
        lay = self._lay
        self._lbg_base = np.zeros(lay.ng)
        self._ubg_base = np.zeros(lay.ng)
        rows = np.arange(self.n) * lay.ng_stage + lay.nx
        da_lo, da_hi, dd_lo, dd_hi = vehicle.step_rate_bounds(planner.dt)
        self._lbg_base[rows] = da_lo
        self._ubg_base[rows] = da_hi
        self._lbg_base[rows + 1] = dd_lo
        self._ubg_base[rows + 1] = dd_hi
        self._lbg_base[rows + 2] = -np.inf
        self._ubg_base[rows + 2] = np.inf
        self._acc_rows = rows + 2
        if self._accel:
            q = vehicle.steer_accel_step(planner.dt)
            self._lbg_base[rows + 3], self._ubg_base[rows + 3] = -q, q
        #: the rate rows of a and of delta
        self._rate_a_rows, self._rate_delta_rows = rows, rows + 1
        #: the smooth stop's time constant T = -a_min / j [s] at the jerk j the brakes are
        #: released at (:meth:`_smooth_stop`, :meth:`_rollout`); None without a finite j
        jerk = da_hi / planner.dt
        self._stop_time = -vehicle.a_min / jerk if np.isfinite(jerk) and jerk > 0 else None
        #: the front_ub entry of each ACC row
        self._acc_entries = np.r_[np.arange(self.n - 1), self.n]
        #: the parameters of :func:`_rollout_into` by (t_return, settled), and its empty
        #: array (a limit not given)
        self._rollout_par: dict[tuple[float, float | None], np.ndarray] = {}
        self._none = np.empty(0)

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

    def _shifted_guess(self, x0: np.ndarray, s0: float) -> np.ndarray:
        """The previous plan shifted one step, else constant speed straight ahead."""
        if self._w_prev is not None:
            w = np.empty_like(self._w_prev)
            _shift_plan(w, self._w_prev, self._xi, self._ui, x0, s0)
            return w
        w = np.zeros(self._lay.nw)
        k = np.arange(self.n + 1)
        xs = np.tile(x0, (self.n + 1, 1))
        xs[:, 0] = xs[:, SIGMA] = x0[0] + k * self.pp.dt * x0[3]
        if self._accel:
            xs[1:, DDELTA_PREV] = 0.0
        w[self._xi] = xs
        us = np.zeros((self.n, NU))
        us[:, 0], us[:, 1] = x0[4], x0[5]
        w[self._ui] = us
        return w

    def _funnel(self, x0: np.ndarray, kappa: np.ndarray, ey_lb: float,
                ey_ub: float, lat=None,
                a_lo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bounds of e_psi_k and e_y_k, k = 1..N, in LK and GR: (psi_max, ey_lo, ey_hi), a
        funnel from the CAV's current state into the lane and down to ``heading_max``.

        A fixed +-heading_max, or the lane as the bound of e_y, is infeasible right after a
        lane change or an abort, when the heading or the steering is still large: the CAV
        cannot help leaving the lane before it has turned back. Two reference rollouts of
        the model (:meth:`_rollout`) give the funnel. The bound on |e_psi_k| is the larger
        of heading_max and the heading of a rollout that returns the heading to 0 with
        time constant HEADING_RETURN_TIME. The bounds on e_y_k are the lane's, widened to
        the e_y_k of a rollout that turns back as fast as the steering limits allow (the
        least lateral excursion there is), so that a CAV can leave its lane only by what
        it cannot avoid, and never step by step. The fast rollout satisfies both bounds,
        so they are feasible together, and they reach heading_max and the lane within the
        horizon. There is no margin on top: a margin would let a plan that rides the bound
        move it by that much at every step. (A heading bound that only widened with the
        current heading let a CAV that must slow faster than a_min keep "braking" by
        weaving, forward speed being v cos e_psi.) ``a_lo`` is the plan's own lower bound
        on a_k (the smooth stop's floor, :meth:`_smooth_stop`): the rollouts brake no
        harder, since a rollout slower than any plan can be turns back within less road
        sideways than any plan can, and its funnel would be out of the plan's reach.
        """
        hmax = self.pp.heading_max
        slow, _ = self._rollout(x0, kappa, HEADING_RETURN_TIME, hmax, lat, a_lo)
        fast, _ = self._rollout(x0, kappa, self.pp.dt, HEADING_SETTLED, lat, a_lo)
        psi_max, ey_lo, ey_hi = np.empty(self.n), np.empty(self.n), np.empty(self.n)
        _funnel_bounds(psi_max, ey_lo, ey_hi, slow, fast, hmax, ey_lb, ey_ub)
        return psi_max, ey_lo, ey_hi

    def _rollout(self, x0: np.ndarray, kappa: np.ndarray, t_return: float,
                 settled: float | None, lat=None,
                 a_lo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(states (N+1, NX), inputs (N, NU)) of the model driven from ``x0`` by a steering
        law that returns the heading to 0 with time constant ``t_return`` [s] (one step:
        as fast as the steering allows), at the rate limits, braking towards a_min at the
        rate limit (the lowest speed, hence the least yaw authority, the CAV can have), no
        harder than ``a_lo`` [m/s^2] per stage (the plan's own floor) where given, and with
        planner.smooth_stop easing off into the stop as a plan must (|a| <= (v - v_min) j /
        |a_min| at the rollout's own speed; a rollout that stood still at once broke the
        jerk bound, and its funnel was a few millimetres out of any plan's reach). With
        ``settled`` [rad] it stops once the steering is no longer rate-limited and
        |e_psi| <= settled, and the later rows repeat the last state. ``lat`` is the
        (bound on |delta_k|, bound on its rate) per stage of the lateral limits
        (:meth:`_lateral_arrays`), the same the solve then imposes, or None."""
        n = self.n
        xs = np.empty((n + 1, self._lay.nx))
        us = np.zeros((n, NU))
        par = self._rollout_par.get((t_return, settled))
        if par is None:
            vp, dt = self.vp, self.pp.dt
            da_lo, _, dd_lo, dd_hi = vp.step_rate_bounds(dt)
            stop_time = self._stop_time if self.pp.smooth_stop else None
            par = self._rollout_par[(t_return, settled)] = np.array([
                dt, vp.wheelbase, vp.l_f, vp.l_r, da_lo, dd_lo, dd_hi, vp.steer_accel_step(dt),
                vp.delta_min, vp.delta_max, vp.a_min, vp.v_min, t_return,
                math.nan if settled is None else settled,
                math.nan if stop_time is None else stop_time])
        none = self._none
        _rollout_into(xs, us, np.asarray(x0, float), np.asarray(kappa, float),
                      none if lat is None else np.asarray(lat[0], float),
                      none if lat is None else np.asarray(lat[1], float),
                      none if a_lo is None else np.asarray(a_lo, float), par, self._accel)
        return xs, us

    def reset(self) -> None:
        """Forget the warm start (e.g. at the start of a new scene)."""
        self._w_prev = None

    def _initial_guess(self, x0: np.ndarray, s0: float, req: PlanRequest) -> np.ndarray:
        w = self._shifted_guess(x0, s0)
        if req.mode is Mode.LC and abs(w[self._xi[self.n, 1]] - req.y_des) > LC_GUESS_TOL:
            self._lateral_guess(w, x0, req.y_des)
        return w

    def _lateral_guess(self, w: np.ndarray, x0: np.ndarray, y_des: float) -> None:
        """Overwrite the lateral part of ``w`` with a quintic lane change to ``y_des``.

        A lane-keeping plan is a poor linearisation point for a lane change: at zero heading
        and steering the model's lateral motion does not depend on the speed (the products
        v sin(e_psi) and v tan(delta) lose their speed terms), so a real-time iteration from
        it misses that a little acceleration makes a tight lane change feasible.
        """
        n, dt, xi, ui = self.n, self.pp.dt, self._xi, self._ui
        tau = np.arange(n + 1) / n
        span = y_des - x0[1]
        ey = x0[1] + span * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        ey_rate = span / (n * dt) * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)
        v = np.maximum(w[xi[:, 3]], V_GUESS_MIN)
        psi = np.arcsin(np.clip(ey_rate / v, -PSI_GUESS_MAX, PSI_GUESS_MAX))
        delta = np.arctan(self.vp.wheelbase * np.diff(psi) / (dt * v[:-1]))
        w[xi[1:, 1]] = ey[1:]
        w[xi[1:, 2]] = psi[1:]
        w[ui[:, 1]] = delta
        w[xi[1:, 5]] = delta
        if self._accel:
            w[xi[1:, DDELTA_PREV]] = np.diff(np.r_[x0[5], delta])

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
        x0 = np.concatenate([np.asarray(req.z0, float), np.asarray(req.u_prev, float), [0.0],
                             [req.ddelta_prev] if self._accel else []])
        x0[0] = 0.0
        lbx, ubx = np.empty_like(self._lbx_base), np.empty_like(self._ubx_base)
        ubg = np.empty_like(self._ubg_base)
        xi = self._xi
        v0 = x0[3]
        # The bases; x_0 fixed; the speed within [v_min, v_max], widened to v0. Row k < N-1
        # of the ACC rows bounds s_k (row 0: the brake-now row on s_1, v_1), row N-1 s_N.
        _start_bounds(lbx, ubx, ubg, self._lbx_base, self._ubx_base, self._ubg_base, xi,
                      x0, min(self.vp.v_min, v0), max(self.vp.v_max, v0), self._acc_rows,
                      np.asarray(req.front_ub, float), self._acc_entries, s0,
                      not self.pp.safe_stop_now)
        w0 = self._initial_guess(x0, s0, req)
        # The speed of each stage k < N for the speed-dependent bounds: the warm start's, or
        # the current speed where it is higher (a plan rarely speeds up much faster than
        # the previous one did).
        v_stage = np.maximum(w0[xi[:-1, 3]], x0[3])
        steer_lim = (self._lateral_arrays(x0, v_stage)
                     if self.vp.lateral_limited or self._accel else None)
        if req.mode is Mode.LC:
            lbx[xi[1:, 1]] = min(req.ey_lb, x0[1])
            ubx[xi[1:, 1]] = max(req.ey_ub, x0[1])
            lbx[xi[n, 1]] = ubx[xi[n, 1]] = req.y_des
            lbx[xi[n, 2]] = ubx[xi[n, 2]] = 0.0
            if self.pp.lc_terminal_steer:
                # The steering that holds the TL centre line (0 on a straight road) makes
                # the terminal set an equilibrium: e_psi stays 0 after stage N.
                kap = float(req.kappa[-1])
                lbx[xi[n, 5]] = ubx[xi[n, 5]] = math.atan(
                    self.vp.wheelbase * kap / (1.0 - kap * req.y_des))
            if req.tl_lb is not None:
                lbx[xi[1:, 0]] = req.tl_lb[1:] - s0
            if req.tl_ub is not None:
                ubx[xi[1:, 0]] = req.tl_ub[1:] - s0
        if (lbx > ubx).any():
            return self._failure("infeasible_bounds")
        if req.mode is not Mode.LK and req.s_ref is not None:
            q_d, s_ref = self.pp.q_d, np.asarray(req.s_ref, float) - s0
        else:
            q_d, s_ref = 0.0, np.zeros(n + 1)
        p = np.concatenate([[req.v_des, req.y_des, q_d, req.d_des, self.vp.l_f, self.vp.l_r],
                            req.kappa if np.shape(req.kappa) == (n,)
                            else np.broadcast_to(req.kappa, (n,)), s_ref,
                            np.full(n + 1, req.y_des) if req.y_ref is None else req.y_ref,
                            np.zeros(n + 1) if req.psi_ref is None else req.psi_ref])
        lbg = self._lbg_base
        if steer_lim is not None:
            lbg = lbg.copy()
            self._lateral_limits(steer_lim, lbx, ubx, lbg, ubg)
        self._stop_release(x0, ubg)
        if self.pp.smooth_stop:
            self._smooth_stop(x0, v_stage, lbx, ubg)
        retry: Callable[[], np.ndarray] | None = None
        if req.mode is not Mode.LC:
            # After the input bounds: the funnel's rollouts keep them (a_lo, steer_lim).
            a_lo = lbx[self._ui[:, 0]]
            funnel = self._funnel(x0, req.kappa, req.ey_lb, req.ey_ub, steer_lim, a_lo)
            # The turn-back rollout rides the funnel, so a QP linearised along it is
            # feasible; linearised elsewhere the funnel can be out of the QP's reach. Start
            # from it if the warm start leaves the funnel, else keep it for a retry.
            outside = _impose_funnel(lbx, ubx, w0, xi[1:, 1], xi[1:, 2], *funnel, FUNNEL_TOL)

            def turn_back() -> np.ndarray:
                w = np.empty_like(w0)
                w[xi], w[self._ui] = self._rollout(x0, req.kappa, self.pp.dt, None,
                                                   steer_lim, a_lo)
                return w

            retry = turn_back
            if outside:
                w0, retry = turn_back(), None
        data = NLPData(w0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg,
                       rescue_qp=self.pp.rti_rescue_qp and req.mode is not Mode.LC,
                       retry_w0=retry,
                       qp_warm=self._qp_warm if commit and self.pp.qp_warm_start else None,
                       # An LC QP's convergence is LC_feasible's answer: its tolerance stays.
                       qp_tol_comp=QP_TOL if req.mode is Mode.LC else self.pp.qp_tol_comp)
        if self.recorder is not None:
            self.recorder(req.mode, data)
        out = self._backend.solve(data)
        ok = out.accepted(self._backend.feasibility_tol)
        w = out.w
        _shift_s(w, xi, s0)
        if ok and commit:
            self._w_prev = w
        return PlanResult(
            success=ok,
            states=w[xi[:, :4]],
            inputs=w[self._ui[:, :2]],
            slack=w[self._ui[:, 2]],
            cost=out.f if ok else float("nan"),
            solve_ms=out.solve_ms,
            status=out.status,
            iterations=out.iterations,
            w=w if ok else None,
        )

    def _lateral_arrays(self, x0: np.ndarray,
                        v_stage: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(bound on |delta_k| [rad], bound on |delta_k - delta_{k-1}| [rad]), k < N: the
        lateral acceleration and lateral jerk limits (vehicle.lat_accel_max,
        lat_jerk_max) at ``v_stage``, the speed of stage k [m/s], from the current
        steering angle on (:meth:`VehicleParams.steer_limits`): a CAV that sped up with the
        wheels turned straightens them as fast as it may. The funnel's rollouts keep the
        same bounds, so the funnel stays within the plan's reach.
        """
        return self.vp.steer_limits(v_stage, self.pp.dt, delta_now=x0[5],
                                    ddelta_now=x0[DDELTA_PREV] if self._accel else None)

    def _stop_release(self, x0: np.ndarray, ubg: np.ndarray) -> None:
        """Let a CAV that brakes too hard for its speed release the brake faster than the
        jerk bound (:func:`release_step`)."""
        rows = self._rate_a_rows
        da_hi = self._ubg_base[rows[0]]
        need = release_step(float(x0[4]), float(x0[3]) - self.vp.v_min, self.pp.dt, da_hi)
        if need > da_hi:
            ubg[rows] = np.maximum(ubg[rows], need)

    def _smooth_stop(self, x0: np.ndarray, v_stage: np.ndarray, lbx: np.ndarray,
                     ubg: np.ndarray) -> None:
        """planner.smooth_stop: at each stage brake no harder than a car at the stage's
        speed ``v_stage`` [m/s] can ease off from at the jerk bound before it stops,
        |a_k| <= (v_k - v_min) j / |a_min|. A plan braking at a_min to a standstill would
        otherwise meet v >= v_min with its brakes still on, and stop with a jolt. No stage's bound
        excludes what the rate bound (or the brake release) lets a_k reach from a_prev."""
        ui = self._ui
        rows = self._rate_a_rows
        if self._stop_time is None:
            return
        v_hat = v_stage - self.vp.v_min
        # |a| <= v / T with T = -a_min / j: a braking car's speed then decays with time
        # constant T into the stop, its deceleration falling at |a| / T <= j, within the
        # jerk bound, and the brakes are off when it stands (the square root sqrt(2 j v)
        # of a stop at constant jerk is looser above 2 j T^2 and leaves a last step of
        # jerk at 20 Hz). Never above what a_k can reach from a_0 at the rate bound (or
        # the brake release).
        _smooth_stop_floor(lbx, ubg, ui[:, 0], rows, v_hat, float(x0[4]), self._stop_time)

    def _lateral_limits(self, lat, lbx: np.ndarray, ubx: np.ndarray, lbg: np.ndarray,
                        ubg: np.ndarray) -> None:
        """Impose the per-stage steering bounds ``lat`` (:meth:`_lateral_arrays`)."""
        d_max, rate = lat
        _within(lbx, ubx, self._ui[:, 1], d_max)
        _within(lbg, ubg, self._rate_delta_rows, rate)

    def adopt(self, res: PlanResult) -> None:
        """Make a plan found by a trial solve (``commit=False``) the next warm start."""
        if res.success and res.w is not None:
            self._w_prev = res.w

    def _failure(self, status: str) -> PlanResult:
        n = self.n
        return PlanResult(False, np.full((n + 1, 4), np.nan), np.full((n, 2), np.nan),
                          np.full(n, np.nan), float("nan"), 0.0, status, 0)

