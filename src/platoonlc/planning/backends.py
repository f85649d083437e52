"""Solver backends for the NLP of :mod:`platoonlc.planning.problem`.

Two backends solve the same problem behind one interface (:meth:`solve` on an
:class:`NLPData`, returning a :class:`BackendResult`):

* ``ipopt``, the reference: IPOPT through a prebuilt ``nlpsol`` (``expand=True``), exact
  Hessian, solved to convergence.
* ``fast``, real-time iterations: sequential quadratic programming with the Gauss-Newton
  Hessian ``2 J_r^T J_r`` of the least-squares cost (plus the curvature of the lane-speed
  residual in the heading, :attr:`SymbolicProblem.curvature`), each QP solved by HPIPM (a Riccati
  interior-point solver for optimal-control QPs) with the stage structure given explicitly.
  A solve starts from the shifted previous plan and takes one SQP step; it takes another
  (at most ``planner.rti_max_iter``) while the nonlinear constraints (dynamics and the
  safe-stopping ACC rows) are violated by more than ``planner.rti_tol``, or while the line
  search had to shorten the last step. Steps are damped by a
  backtracking line search on an L1 merit function. A solve that still misses the tolerance
  after ``rti_max_iter`` steps (rare; squeezed CAVs on curved roads) is handed to IPOPT,
  started from the last iterate (``planner.rti_rescue``); an infeasible QP is not (it is how
  an infeasible lane change shows up, and IPOPT would only spend longer saying so).

Both backends are built once per parameter set (``functools.lru_cache``) and reused by every
planner, step, mode and scene. Python-to-CasADi marshalling dominates a sub-millisecond solve,
so the fast backend evaluates its CasADi Functions through zero-copy buffers bound to
preallocated numpy arrays.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

import casadi as ca
import numba
import numpy as np

from platoonlc import interrupt
from platoonlc.config import PlannerParams
from platoonlc.numerics import np_max, np_sum
from platoonlc.planning import codegen, hpipm
from platoonlc.planning.problem import NU, Layout, SymbolicProblem, symbolic_problem

#: Largest constraint violation accepted in an IPOPT plan [m or m/s or rad].
IPOPT_FEASIBILITY_TOL = 1e-4

#: HPIPM's residual tolerances of the fast backend's QPs (stationarity, equality,
#: inequality, complementarity). An LK or GR QP may have a looser complementarity
#: tolerance (planner.qp_tol_comp, ``NLPData.qp_tol_comp``); an LC QP keeps this one,
#: since whether it converges is LC_feasible's answer.
QP_TOL = 1e-6

#: HPIPM's initial barrier parameter on both QP paths (tuned on the QPs of the built-in
#: scene, docs/solver.md). Whether an LC QP converges within its iterations is
#: LC_feasible's answer, and the barrier's start moves that answer: with HPIPM's default
#: the plugin found 7 of 1,626 LC problems infeasible that the native path solves, and 1
#: the other way; with this one, 2 and 2 (session 31).
QP_MU0 = 100.0

#: HPIPM settings of the fast backend: ``speed_abs`` (absolute residual tests, no
#: predictor-corrector safeguards) with residual tolerances 1e-6 converges in 6-10
#: interior-point iterations on this problem; 30 iterations bound the time spent on an
#: infeasible QP (which is how an infeasible lane change shows up).
HPIPM_OPTIONS: dict[str, Any] = {"mode": "speed_abs", "iter_max": 30, "mu0": QP_MU0,
                                 "res_g_max": QP_TOL, "res_b_max": QP_TOL,
                                 "res_d_max": QP_TOL, "res_m_max": QP_TOL}


#: HPIPM settings of the native QP path (platoonlc.planning.hpipm): the plugin's mode,
#: iteration limit (LC_feasible's), tolerance and barrier start, and partial condensing to
#: 20 stages.
NATIVE_QP_OPTIONS: dict[str, Any] = {"mode": HPIPM_OPTIONS["mode"],
                                     "iter_max": HPIPM_OPTIONS["iter_max"], "tol": QP_TOL,
                                     "mu0": QP_MU0, "cond_stages": 20}

#: How far the native path widens the box bounds of a QP that failed, for a second try [m,
#: rad, m/s]: nine orders of magnitude below the SQP's feasibility tolerance.
NATIVE_QP_WIDEN = 1e-8

#: How far beyond the widening a failed QP must be infeasible for its second try to be
#: skipped, per unit of the certificate's multipliers (``OcpQP.infeasibility``): every box
#: bound, row and dynamics equation relaxed by ten times the QP's tolerance. HPIPM's
#: ``speed_abs`` mode stops on the complementarity alone, and it does converge on a QP
#: that is infeasible by less than its tolerance (a step that misses a constraint by that
#: much; tests/planning/test_native_qp.py). A QP with no solution so relaxed has none
#: with its bounds widened by NATIVE_QP_WIDEN either, so the second try could only fail
#: again (session 32).
NATIVE_QP_INFEASIBLE_MARGIN = 10 * QP_TOL

#: Most HPIPM instances (patterns of finite box bounds) one backend keeps.
MAX_NATIVE_PATTERNS = 16

#: The rescue's SQP (planner.rti_rescue_sqp): interior-point iterations its QPs may take
#: (the rescued problems are the hard ones: with 30 it solves 61 of the 92 captured
#: rescues that IPOPT solves, with 100 87), and the largest move of any variable in the
#: full step that ends it [m, rad, m/s, m/s^2]: the step that stops a real-time iteration
#: may be large, so a converged rescue is one whose next step changes the plan by less
#: than this.
RESCUE_QP_ITER_MAX = 100
RESCUE_STEP_TOL = 1e-3

#: Line search of the fast backend: merit weight = MERIT_MARGIN x the largest QP
#: multiplier, at most LINE_SEARCH_STEPS halvings of the step.
MERIT_MARGIN = 2.0
LINE_SEARCH_STEPS = 3


@dataclass(frozen=True)
class NLPData:
    """Numeric data of one solve: initial guess, parameters and bounds (numpy, float64)."""

    w0: np.ndarray
    p: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    #: a second initial guess, built only when needed: a solve from ``w0`` that is not
    #: accepted is tried once more from it (the planner passes its turn-back rollout in LK
    #: and GR, see ``MPCPlanner._funnel``).
    retry_w0: Callable[[], np.ndarray] | None = None
    #: hand a solve whose QP failed to IPOPT too (the ``fast`` backend's rescue, which
    #: otherwise takes only solves that ran out of SQP steps; planner.rti_rescue_qp)
    rescue_qp: bool = False
    #: the caller's warm-start buffers of the native QP path, one per HPIPM instance (the
    #: backend fills it; planner.qp_warm_start); None: every QP starts cold
    qp_warm: dict[bytes, np.ndarray] | None = None
    #: the complementarity tolerance of the ``fast`` backend's QPs in this solve (its
    #: other residual tolerances are QP_TOL; the rescue's QPs keep QP_TOL throughout)
    qp_tol_comp: float = QP_TOL


@dataclass(frozen=True)
class BackendResult:
    """What a backend returns.

    Attributes:
        w: decision vector found.
        f: cost (6a) at ``w`` [-].
        g: constraint rows at ``w``.
        converged: the solver reports success.
        violation: largest violation of any bound or constraint row at ``w``.
        status: solver status text.
        iterations: solver iterations (IPOPT iterations, or SQP steps) [-].
        solve_ms: wall time of the backend call, numpy in to numpy out [ms].
    """

    w: np.ndarray
    f: float
    g: np.ndarray
    converged: bool
    violation: float
    status: str
    iterations: int
    solve_ms: float

    def accepted(self, tol: float) -> bool:
        """The solver converged and no bound or row is violated by more than ``tol``."""
        return self.converged and self.violation <= tol


def constraint_violation(w: np.ndarray, g: np.ndarray, d: NLPData) -> float:
    """Largest violation of ``lbx <= w <= ubx`` and ``lbg <= g <= ubg``."""
    return float(max(np.max(d.lbg - g, initial=0.0), np.max(g - d.ubg, initial=0.0),
                     np.max(d.lbx - w, initial=0.0), np.max(w - d.ubx, initial=0.0)))


class Backend(Protocol):
    """A solver for eq. (6)."""

    name: str
    #: violation above which a returned plan is rejected
    feasibility_tol: float

    def solve(self, data: NLPData) -> BackendResult: ...


def solve_with_retry(solve_once: Callable[[NLPData], BackendResult], data: NLPData,
                     tol: float) -> BackendResult:
    """``solve_once(data)``, and once more from ``data.retry_w0()`` if that is not accepted
    (violation above ``tol``); the times and iterations of both attempts add up."""
    first = solve_once(data)
    if data.retry_w0 is None or first.accepted(tol):
        return first
    second = solve_once(dataclasses.replace(data, w0=data.retry_w0(), retry_w0=None))
    return dataclasses.replace(second, status=f"retried: {second.status}",
                               iterations=first.iterations + second.iterations,
                               solve_ms=first.solve_ms + second.solve_ms)


class IpoptBackend:
    """IPOPT through a prebuilt ``nlpsol`` with ``expand=True`` (the reference);
    ``max_iter``: its iteration limit, if not planner.max_iter (the fast backend's rescue)."""

    name = "ipopt"
    feasibility_tol = IPOPT_FEASIBILITY_TOL

    def __init__(self, pp: PlannerParams, steer_accel: bool = False,
                 max_iter: int | None = None):
        prob = symbolic_problem(pp, steer_accel)
        opts: dict[str, Any] = {
            "expand": True,
            "print_time": False,
            "error_on_fail": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": pp.max_iter if max_iter is None else max_iter,
            "ipopt.tol": pp.tol,
            "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 5,
            "ipopt.mu_strategy": "adaptive",
        }
        self._solver = ca.nlpsol("mpc_ipopt", "ipopt",
                                 {"x": prob.w, "p": prob.p, "f": prob.f, "g": prob.g}, opts)

    def solve(self, data: NLPData) -> BackendResult:
        return solve_with_retry(self._solve, data, self.feasibility_tol)

    def _solve(self, data: NLPData) -> BackendResult:
        t0 = time.perf_counter()
        sol = self._solver(x0=data.w0, p=data.p, lbx=data.lbx, ubx=data.ubx,
                           lbg=data.lbg, ubg=data.ubg)
        interrupt.check()  # a Ctrl-C or SIGTERM that IPOPT took for a failed solve
        w = np.asarray(sol["x"]).ravel()
        g = np.asarray(sol["g"]).ravel()
        f = float(sol["f"])
        solve_ms = 1e3 * (time.perf_counter() - t0)
        stats = self._solver.stats()
        return BackendResult(w=w, f=f, g=g, converged=bool(stats.get("success", False)),
                             violation=constraint_violation(w, g, data),
                             status=str(stats.get("return_status", "unknown")),
                             iterations=int(stats.get("iter_count", -1)), solve_ms=solve_ms)


class _Buffered:
    """A CasADi Function evaluated through zero-copy buffers on preallocated arrays."""

    def __init__(self, fun: ca.Function, inputs: list[np.ndarray] | None = None):
        self.fun = fun
        self.inputs: list[np.ndarray] = inputs if inputs is not None else [
            np.zeros(fun.sparsity_in(i).nnz()) for i in range(fun.n_in())]
        self.outputs: list[np.ndarray] = [np.zeros(fun.sparsity_out(i).nnz())
                                          for i in range(fun.n_out())]
        self.buf, self._eval = self._bind()

    def _bind(self):
        buf, ev = self.fun.buffer()
        # (CasADi's stubs want a size and a Buffer; set_arg takes both from the array.)
        for i, a in enumerate(self.inputs):
            buf.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]
        for i, a in enumerate(self.outputs):
            buf.set_res(i, memoryview(a))  # type: ignore[call-arg, arg-type]
        return buf, ev

    def __call__(self) -> None:
        self._eval()


# The merit's violations, compiled (numba, cached on disk): as numpy operations on the
# preallocated parts they cost about 12 us a call (8 us compiled), twice an SQP step, most
# of it the calls. With numpy's maximum and its pairwise sum (platoonlc.numerics), the same numbers
# to the bit, so that the line search's ties fall the same way
# (tests/planning/test_compiled_loops.py compares the numpy form).


@numba.njit(cache=True)
def _violations(lbg, g, ubg, lbx, w, ubx, lo):
    """Into ``lo``: how far each row lies below and above its bounds, then each variable,
    clipped at 0 (in that order); returns (their sum, the largest, at least 0)."""
    ng, nw = g.size, w.size
    for i in range(ng):
        lo[i] = np_max(lbg[i] - g[i], 0.0)
        lo[ng + i] = np_max(g[i] - ubg[i], 0.0)
    for i in range(nw):
        lo[2 * ng + i] = np_max(lbx[i] - w[i], 0.0)
        lo[2 * ng + nw + i] = np_max(w[i] - ubx[i], 0.0)
    worst = 0.0
    for i in range(lo.size):
        worst = np_max(worst, lo[i])
    return np_sum(lo, 0, lo.size), worst


class RTIBackend:
    """Real-time SQP iterations, Gauss-Newton Hessian, HPIPM on the stage structure."""

    name = "fast"

    def __init__(self, pp: PlannerParams, steer_accel: bool = False):
        self.feasibility_tol = pp.rti_tol
        self.max_iter = pp.rti_max_iter
        self._pp = pp
        self._steer_accel = steer_accel
        #: the IPOPT rescue's iteration limit
        self._rescue_ipopt_iter = pp.rti_rescue_ipopt_iter or pp.max_iter
        n = pp.horizon
        q = _QPSymbols.of(pp, steer_accel)
        lay, prob, w, p, g = q.lay, q.prob, q.w, q.p, q.g
        #: indices into w of e_y at stages 1..N (the rescue's margin)
        self._ey_rows = lay.x_rows()[1:, 1]
        #: the merit's violations: below and above each row, below and above each bound
        self._violations = np.zeros(2 * (lay.ng + lay.nw))
        lbx, ubx, lbg, ubg, hess, grad, jg = q.lbx, q.ubx, q.lbg, q.ubg, q.hess, q.grad, q.jg
        eval_fg = ca.Function("rti_fg", [w, p], [prob.f, g])
        self.qp_solver = resolve_qp_solver(pp.qp_solver)
        self.compiled = False
        #: the complementarity tolerance of the solve's QPs (NLPData.qp_tol_comp)
        self._tol_comp = QP_TOL
        #: one HPIPM instance per pattern of finite box bounds (a few: LK/GR, LC), on the
        #: native path
        self._native: dict[bytes, hpipm.OcpQP] | None = None
        self._native_qp: hpipm.OcpQP | None = None
        #: the solve's warm-start buffer for that instance, or None (a cold start)
        self._native_warm: np.ndarray | None = None
        if self.qp_solver == "native":
            # The QP in HPIPM's stage form: the blocks of every stage (native/ocp_qp.c),
            # generated as C and compiled where a compiler is (planning/codegen.py).
            fun = None
            if pp.codegen and codegen.compiler() is not None:
                mapped = codegen.mapped_blocks(pp, steer_accel, _small_blocks(steer_accel))
                built = codegen.compiled(mapped) if mapped is not None else None
                if built is not None and built is not mapped:
                    fun, self.compiled = built, True
                    eval_fg = codegen.compiled(eval_fg)
            if fun is None:
                fun = q.blocks_function("rti_qp_blocks")
            self._blocks = _Buffered(fun)
            (self._w, self._p, self._lbx, self._ubx, self._lbg,
             self._ubg) = self._blocks.inputs
            self._records = self._blocks.outputs[0].reshape(
                n + 1, hpipm.stage_size(lay.nx, NU, lay.n_path))
            self._fg = _Buffered(eval_fg, inputs=[self._w, self._p])
            self._step_to_w = step_permutation(lay)
            self._step = np.zeros(self._step_to_w.size)
            self._dx = np.zeros(lay.nw)
            self._lay = lay
            self._native = {}
            return
        # The QP in the step dw: min 1/2 dw'H dw + grad'dw, lbg - g <= Jg dw <= ubg - g,
        # lbx - w <= dw <= ubx - w.
        # f and g at the linearisation point come along, for the merit there.
        qp_data = ca.Function("rti_qp_data", [w, p, lbx, ubx, lbg, ubg],
                              [hess, grad, jg, lbg - g, ubg - g, lbx - w, ubx - w, prob.f, g])
        structure: dict[str, Any] = {"N": n, "nx": [lay.nx] * (n + 1), "nu": [NU] * n + [0],
                     "ng": [lay.n_path] * n + [0]}
        qp_sparsity = {"h": hess.sparsity(), "a": jg.sparsity()}

        def conic(name: str, **hpipm_options) -> ca.Function:
            return ca.conic(name, "hpipm", qp_sparsity,
                            {**structure, "error_on_fail": False,
                             "hpipm": {**HPIPM_OPTIONS, **hpipm_options}})
        self._conic = conic
        self._qp = conic("rti_qp")
        #: the plugin's QP solvers by complementarity tolerance (NLPData.qp_tol_comp)
        self._qp_by_tol = {QP_TOL: self._qp}
        self._data = _Buffered(qp_data)
        self._w, self._p, self._lbx, self._ubx, self._lbg, self._ubg = self._data.inputs
        self._fg = _Buffered(eval_fg, inputs=[self._w, self._p])
        qp_inputs = {name: np.zeros(self._qp.sparsity_in(i).nnz())
                     for i, name in enumerate(self._qp.name_in())}
        qp_names = ("h", "g", "a", "lba", "uba", "lbx", "ubx")
        for name, arr in zip(qp_names, self._data.outputs[:len(qp_names)], strict=True):
            qp_inputs[name] = arr
        #: the conic of the solve now: the rescue's SQP has its own (RESCUE_QP_ITER_MAX)
        self._qp_active = self._qp
        self._qp_rescue = self._qp
        if pp.rti_rescue_sqp > 0:
            self._qp_rescue = conic("rti_qp_rescue", iter_max=RESCUE_QP_ITER_MAX)
        self._qp_inputs = [qp_inputs[name] for name in self._qp.name_in()]
        self._qp_outputs = [np.zeros(self._qp.sparsity_out(i).nnz())
                            for i in range(self._qp.n_out())]
        self._qp_x = self._qp_outputs[self._qp.name_out().index("x")]

    def _qp_step(self) -> tuple[bool, np.ndarray, float, list[np.ndarray]]:
        """Linearise at the current iterate and solve the QP: (success, step dw, largest
        multiplier of a bound or row, (f, g) at the iterate)."""
        if self._native is not None:
            self._blocks()
            self._fg()
            qp = self._native_qp
            if qp is None:
                raise RuntimeError("no HPIPM instance bound for this solve")
            ok = qp.solve(warm=self._native_warm, tol_comp=self._tol_comp) == 0
            self._dx[self._step_to_w] = self._step
            if not ok and qp.infeasibility(NATIVE_QP_WIDEN,
                                           NATIVE_QP_INFEASIBLE_MARGIN) >= 0:
                # An interior-point method needs a feasible set with an interior, and the
                # lateral funnel builds bounds that the turn-back rollout meets exactly (a
                # QP linearised along it is feasible, but only just): once more with the
                # box bounds widened, the step projected back onto them. Not where the
                # failed iterations prove the QP infeasible beyond the widening (most of
                # the failing lane-change trials): that try could only fail again.
                ok = qp.solve(NATIVE_QP_WIDEN) == 0
                self._dx[self._step_to_w] = self._step
                np.clip(self._w + self._dx, self._lbx, self._ubx, out=self._dx)
                self._dx -= self._w
            return ok, self._dx, float(qp.info[0]), self._fg.outputs
        self._data()
        ok = self._solve_qp()
        lam_a = self._qp_outputs[self._qp.name_out().index("lam_a")]
        lam_x = self._qp_outputs[self._qp.name_out().index("lam_x")]
        lam = max(float(np.max(np.abs(lam_a), initial=0.0)),
                  float(np.max(np.abs(lam_x), initial=0.0)))
        return ok, self._qp_x, lam, self._data.outputs[-2:]

    def _boxed(self, data: NLPData) -> np.ndarray:
        """Which of HPIPM's variables have a finite box bound on either side in ``data``."""
        idx = self._step_to_w
        return np.isfinite(data.lbx[idx]) | np.isfinite(data.ubx[idx])

    def _native_for(self, data: NLPData) -> tuple[hpipm.OcpQP, np.ndarray | None]:
        """The HPIPM instance for the pattern of finite box bounds of ``data``, and the
        caller's warm-start buffer for it (None without ``data.qp_warm``)."""
        if self._native is None:
            raise RuntimeError("the native QP path is off")
        boxed = self._boxed(data)
        key = boxed.tobytes()
        qp = self._native.get(key)
        if qp is None:
            if len(self._native) >= MAX_NATIVE_PATTERNS:
                self._native.pop(next(iter(self._native)))
            qp = hpipm.OcpQP(self._lay.n, self._lay.nx, NU, self._lay.n_path,
                             self._records, self._step, boxed, **NATIVE_QP_OPTIONS)
            self._native[key] = qp
        if data.qp_warm is None:
            return qp, None
        warm = data.qp_warm.get(key)
        if warm is None:
            warm = data.qp_warm[key] = qp.new_warm()
        return qp, warm

    def _plugin_qp(self, tol_comp: float) -> ca.Function:
        """The plugin's QP solver with this complementarity tolerance (made at first use)."""
        qp = self._qp_by_tol.get(tol_comp)
        if qp is None:
            qp = self._qp_by_tol[tol_comp] = self._conic(f"rti_qp_{len(self._qp_by_tol)}",
                                                          res_m_max=tol_comp)
        return qp

    def _solve_qp(self) -> bool:
        # A fresh buffer per call: the HPIPM interface accumulates into its outputs and
        # relies on zeroed work memory, which only a newly made buffer guarantees.
        buf, ev = self._qp_active.buffer()
        # (CasADi's stubs want a size and a Buffer; set_arg takes both from the array.)
        for i, a in enumerate(self._qp_inputs):
            buf.set_arg(i, memoryview(a))  # type: ignore[call-arg, arg-type]
        for i, a in enumerate(self._qp_outputs):
            a.fill(0.0)
            buf.set_res(i, memoryview(a))  # type: ignore[call-arg, arg-type]
        ev()
        return bool(buf.stats().get("success", False))

    def _merit(self, data: NLPData, mu: float, f=None, g=None) -> tuple[float, float]:
        """Exact L1 merit ``f + mu * (total violation)`` at the current iterate, and the
        largest violation; ``f`` and ``g`` are evaluated unless given."""
        if g is None:
            self._fg()
            f, g = self._fg.outputs
        total, worst = _violations(data.lbg, g, data.ubg, data.lbx, self._w, data.ubx,
                                   self._violations)
        return float(f[0]) + mu * total, worst

    def solve(self, data: NLPData) -> BackendResult:
        return solve_with_retry(self._solve, data, self.feasibility_tol)

    def _rescue_bounds(self, data: NLPData) -> tuple[np.ndarray, np.ndarray]:
        """The rescue's box bounds: the e_y bounds of stages 1..N that are not equalities
        widened by planner.rti_rescue_margin (the lateral funnel given an interior)."""
        margin = self._pp.rti_rescue_margin
        if margin <= 0:
            return data.lbx, data.ubx
        lbx, ubx = data.lbx.copy(), data.ubx.copy()
        ey = self._ey_rows[lbx[self._ey_rows] < ubx[self._ey_rows]]
        lbx[ey] -= margin
        ubx[ey] += margin
        return lbx, ubx

    def _sqp(self, data: NLPData, max_iter: int,
             step_tol: float = np.inf) -> tuple[bool, str, int, float]:
        """SQP steps from the current iterate (``self._w``) on the bounds of ``data``, at
        most ``max_iter``: (converged, status, steps, violation). Converged: a full step
        that leaves every row and bound within ``rti_tol`` and moves no variable by more
        than ``step_tol``."""
        converged, status, iterations, viol = False, "max_iter", 0, np.inf
        while iterations < max_iter:
            iterations += 1
            ok, step, lam, fg = self._qp_step()
            if not ok:
                status = "qp_failed"
                break
            # Backtracking on the L1 merit function (weight above the largest multiplier):
            # a full Gauss-Newton step is taken whenever it does not increase the merit,
            # which is almost always; damping stops the rare two-cycles of an undamped
            # iteration on the weakly non-convex parts of the problem.
            mu = MERIT_MARGIN * max(lam, 1.0)
            phi0, _ = self._merit(data, mu, *fg)
            dx = step.copy()
            alpha = 1.0
            self._w += dx
            phi, viol = self._merit(data, mu)
            for _ in range(LINE_SEARCH_STEPS):
                if phi <= phi0:
                    break
                alpha *= 0.5
                self._w -= alpha * dx
                phi, viol = self._merit(data, mu)
            # Converged only after a full step: a damped step stops short of the QP's
            # minimiser, so its iterate is feasible but not optimal (accepting it made
            # the closed loop chatter: the next solve starts from a different point).
            if viol <= self.feasibility_tol and alpha == 1.0 \
                    and (step_tol == np.inf or float(np.max(np.abs(dx))) <= step_tol):
                converged, status = True, "ok"
                break
        return converged, status, iterations, viol

    def _rescue_sqp(self, rescue: NLPData, data: NLPData
                    ) -> tuple[np.ndarray, float, np.ndarray, float, int] | None:
        """The rescue's problem ``rescue`` (``data`` with the rescue's bounds) solved by
        this backend's SQP to convergence from ``rescue.w0`` before IPOPT is called: at
        most planner.rti_rescue_sqp steps, each QP cold with up to RESCUE_QP_ITER_MAX
        interior-point iterations, converged when a full step moves no variable by more
        than RESCUE_STEP_TOL. (w, f, g, violation of ``data``'s own bounds, steps) of a
        plan within rti_tol of them, or None (then IPOPT takes the problem)."""
        self._w[:] = rescue.w0
        self._lbx[:] = rescue.lbx
        self._ubx[:] = rescue.ubx
        if self._native is not None:
            # A new HPIPM instance for each rescue (0.22 ms; a rescue takes 3-26 ms):
            # one that has run into a QP whose multipliers blew up (they reach 1e250
            # within these iterations) fails on the QPs after it, so a kept one would
            # make a rescue depend on the rescues before it.
            self._native_qp = hpipm.OcpQP(
                self._lay.n, self._lay.nx, NU, self._lay.n_path, self._records, self._step,
                self._boxed(rescue), **{**NATIVE_QP_OPTIONS, "iter_max": RESCUE_QP_ITER_MAX})
            self._native_warm = None
            self._tol_comp = QP_TOL
        else:
            self._qp_active = self._qp_rescue
        try:
            converged, _status, steps, _viol = self._sqp(rescue, self._pp.rti_rescue_sqp,
                                                         RESCUE_STEP_TOL)
        finally:
            if self._native is None:
                self._qp_active = self._qp
        if not converged:
            return None
        # (f, g) at the iterate: a converged SQP ends on a full step, after which the
        # merit evaluated them there.
        g = self._fg.outputs[1].copy()
        viol = constraint_violation(self._w, g, data)
        if viol > self.feasibility_tol:
            return None
        return self._w.copy(), float(self._fg.outputs[0][0]), g, viol, steps

    def load(self, data: NLPData) -> None:
        """Make ``data``'s initial guess the iterate, its parameters and bounds the
        problem's and its QP tolerance the QPs' (what a solve starts from;
        scripts/qp_bench.py and qp_floor.py replay QPs from there)."""
        self._tol_comp = data.qp_tol_comp
        if self._native is None:
            self._qp_active = self._plugin_qp(data.qp_tol_comp)
        self._w[:] = data.w0
        self._p[:] = data.p
        self._lbx[:] = data.lbx
        self._ubx[:] = data.ubx
        self._lbg[:] = data.lbg
        self._ubg[:] = data.ubg

    def _solve(self, data: NLPData) -> BackendResult:
        t0 = time.perf_counter()
        self.load(data)
        if self._native is not None:
            self._native_qp, self._native_warm = self._native_for(data)
        converged, status, iterations, viol = self._sqp(data, self.max_iter)
        if status == "qp_failed":
            self._fg()
            viol = constraint_violation(self._w, self._fg.outputs[1], data)
        w = self._w.copy()
        g = self._fg.outputs[1].copy()
        f = float(self._fg.outputs[0][0])
        if (status == "max_iter" or (status == "qp_failed" and data.rescue_qp)) \
                and self._pp.rti_rescue:
            lbx, ubx = self._rescue_bounds(data)
            rescue = NLPData(w0=w, p=data.p, lbx=lbx, ubx=ubx, lbg=data.lbg, ubg=data.ubg)
            sqp = self._rescue_sqp(rescue, data) if self._pp.rti_rescue_sqp > 0 else None
            if sqp is not None:
                w, f, g, viol, steps = sqp
                iterations += steps
                converged, status = True, "rescued_sqp"
            else:
                ref = rescue_backend(self._pp, self._steer_accel,
                                     self._rescue_ipopt_iter).solve(rescue)
                if lbx is not data.lbx:  # judged by the problem's own bounds
                    ref = dataclasses.replace(
                        ref, violation=constraint_violation(ref.w, ref.g, data))
                w, f, g, viol = ref.w, ref.f, ref.g, ref.violation
                converged = ref.accepted(self.feasibility_tol)
                status = "rescued" if converged else "rescue_failed"
        solve_ms = 1e3 * (time.perf_counter() - t0)
        return BackendResult(w=w, f=f, g=g, converged=converged, violation=viol,
                             status=status, iterations=iterations, solve_ms=solve_ms)


def resolve_qp_solver(name: str) -> str:
    """``native`` or ``casadi`` for planner.qp_solver (``auto``: native where available);
    ``native`` where it cannot be used raises
    :class:`~platoonlc.planning.hpipm.NativeUnavailable`."""
    if name == "casadi":
        return name
    reason = hpipm.unavailable_reason()
    if reason is None:
        return "native"
    if name == "native":
        raise hpipm.NativeUnavailable(f"planner.qp_solver = 'native': the native QP path "
                                      f"is {reason}")
    return "casadi"


def stage_blocks(lay: Layout, hess, grad, jg, w, g, lbx, ubx, lbg, ubg) -> ca.SX:
    """The QP of one SQP step in HPIPM's stage form, as one SX column: per stage k = 0..N
    the record of native/ocp_qp.c (A, B, b, Q, S, R, q, r, C, D, lg, ug, lbx, ubx, lbu, ubu,
    column-major), zeros where a stage has no such block. Checks that the problem has the
    stage structure the form assumes: a stage-wise block-diagonal Hessian, dynamics rows
    ``x_{k+1} - F(x_k, u_k)``, path rows on stage k alone."""
    n, nx, npath = lay.n, lay.nx, lay.n_path
    z = lambda r, c: ca.SX.zeros(r, c)  # noqa: E731
    blk = lambda m, rows, cols: ca.vec(ca.densify(m[rows, cols]))  # noqa: E731
    lo_g, hi_g, lo_x, hi_x = lbg - g, ubg - g, lbx - w, ubx - w
    parts, nnz_h, nnz_j = [], 0, 0
    for k in range(n + 1):
        xs = list(range(lay.x_idx(k).start, lay.x_idx(k).stop))
        if k < n:
            us = list(range(lay.u_idx(k).start, lay.u_idx(k).stop))
            dyn = list(range(k * lay.ng_stage, k * lay.ng_stage + nx))
            path = list(range(k * lay.ng_stage + nx, (k + 1) * lay.ng_stage))
            parts += [-blk(jg, dyn, xs), -blk(jg, dyn, us), lo_g[dyn]]
            nnz_j += jg[dyn, xs + us].nnz() + jg[path, xs + us].nnz() + nx
        else:
            us, path = [], []
            parts += [z(nx * nx, 1), z(nx * NU, 1), z(nx, 1)]
        parts += [blk(hess, xs, xs)]
        nnz_h += hess[xs + us, xs + us].nnz()
        if k < n:
            parts += [blk(hess, us, xs), blk(hess, us, us), grad[xs], grad[us],
                      blk(jg, path, xs), blk(jg, path, us), lo_g[path], hi_g[path],
                      lo_x[xs], hi_x[xs], lo_x[us], hi_x[us]]
        else:
            parts += [z(NU * nx, 1), z(NU * NU, 1), grad[xs], z(NU, 1),
                      z(npath * nx, 1), z(npath * NU, 1), z(npath, 1), z(npath, 1),
                      lo_x[xs], hi_x[xs], z(NU, 1), z(NU, 1)]
    if nnz_h != hess.nnz() or nnz_j != jg.nnz():
        raise ValueError("the problem does not have the stage structure of HPIPM's form")
    out = ca.densify(ca.vertcat(*parts))
    assert out.shape[0] == (n + 1) * hpipm.stage_size(nx, NU, npath)
    return out


@dataclass(frozen=True)
class _QPSymbols:
    """The SX of the QP of one SQP step: the problem, the bounds as symbols, the
    Gauss-Newton Hessian, the gradient and the constraint Jacobian."""

    lay: Layout
    prob: SymbolicProblem
    w: ca.SX
    p: ca.SX
    g: ca.SX
    lbx: ca.SX
    ubx: ca.SX
    lbg: ca.SX
    ubg: ca.SX
    hess: ca.SX
    grad: ca.SX
    jg: ca.SX

    @staticmethod
    def of(pp: PlannerParams, steer_accel: bool) -> _QPSymbols:
        lay = Layout(pp.horizon, steer_accel)
        prob = symbolic_problem(pp, steer_accel)
        w, g = prob.w, prob.g
        jr = ca.jacobian(prob.residual, w)
        return _QPSymbols(lay=lay, prob=prob, w=w, p=prob.p, g=g,
                          lbx=ca.SX.sym("lbx", lay.nw), ubx=ca.SX.sym("ubx", lay.nw),
                          lbg=ca.SX.sym("lbg", lay.ng), ubg=ca.SX.sym("ubg", lay.ng),
                          hess=2 * ca.mtimes(jr.T, jr) + prob.curvature,
                          grad=ca.gradient(prob.f, w), jg=ca.jacobian(g, w))

    def blocks_function(self, name: str) -> ca.Function:
        """(w, p, lbx, ubx, lbg, ubg) -> the QP in HPIPM's stage form (:func:`stage_blocks`)."""
        blocks = stage_blocks(self.lay, self.hess, self.grad, self.jg, self.w, self.g,
                              self.lbx, self.ubx, self.lbg, self.ubg)
        return ca.Function(name, [self.w, self.p, self.lbx, self.ubx, self.lbg, self.ubg],
                           [blocks])


def _small_blocks(steer_accel: bool):
    """``pp -> the stage-form QP data Function of pp`` (for the mapped, compiled one)."""
    return lambda pp: _QPSymbols.of(pp, steer_accel).blocks_function("rti_qp_blocks_small")


def step_permutation(lay: Layout) -> np.ndarray:
    """Indices into w of HPIPM's step vector ([u_k; x_k] per stage, x_0 left out)."""
    idx: list[int] = []
    for k in range(lay.n + 1):
        if k < lay.n:
            idx += range(lay.u_idx(k).start, lay.u_idx(k).stop)
        if k > 0:
            idx += range(lay.x_idx(k).start, lay.x_idx(k).stop)
    return np.array(idx)


BACKENDS: dict[str, Callable[[PlannerParams, bool], Backend]] = {
    "ipopt": IpoptBackend, "fast": RTIBackend}


@lru_cache(maxsize=8)
def make_backend(pp: PlannerParams, name: str | None = None,
                 steer_accel: bool = False) -> Backend:
    """The backend ``name`` (default ``pp.solver``), built once per parameter set and
    layout (``steer_accel``: with the rows of a steering-acceleration bound).

    One instance is shared by all planners of a process (solves are sequential), whatever
    their vehicles: the axle distances are parameters of the problem.
    """
    return BACKENDS[name or pp.solver](pp, steer_accel)


@lru_cache(maxsize=8)
def rescue_backend(pp: PlannerParams, steer_accel: bool, max_iter: int) -> IpoptBackend:
    """The fast backend's IPOPT rescue: IPOPT with ``max_iter`` iterations, built once per
    parameter set, layout and limit, on the same symbolic problem as the fast backend
    (:func:`~platoonlc.planning.problem.symbolic_problem` is built once per parameter set)."""
    return IpoptBackend(pp, steer_accel, max_iter)
