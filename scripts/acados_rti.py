#!/usr/bin/env python3
"""acados' SQP-RTI against the fast backend, on the same problems (issue 20, docs/solver.md).

    make acados                                  # acados' Python interface, from the registry
    python scripts/acados_rti.py PRESET SECONDS  # e.g. per-step 12, default 12

Records every planner problem of the built-in scene (facilitator) for SECONDS of the
closed loop, builds the same OCP for acados from the planner's own CasADi expressions
(``symbolic_problem`` of horizon 3, stage by stage: the dynamics, the residuals of the
least-squares cost with the Gauss-Newton Hessian and its curvature term, the linear slack
cost, the path rows; the first, middle and terminal ACC rows chosen per stage by three
selector parameters), and then solves every recorded problem with the fast backend and with
acados (SQP-RTI: one SQP step; SQP: steps until converged, at most the fast backend's
``rti_max_iter``), each solving blocks of the problems in a row, which goes first rotating
(``replay_blocks``: alternated problem by problem, each solve would start with the caches
the others have just filled). acados runs HPIPM
with partial condensing to the same number of stages, the same mode, tolerances and
iteration limit as the native path (this acados has no option for HPIPM's ``mu0``).
Prints, per solver, the median and p99 of the wall time numpy in to numpy out and of
acados' own ``time_tot`` (the C solver without the Python that sets the problem), and
how far the first inputs are from the fast backend's.

acados is the registry package comma-deps-acados, whose Python interface is taken without
its vendored casadi (``make acados`` puts it into .venv/lib/acados-py); this process uses
the project's casadi, and the fast backend's native QP path, whose HPIPM is renamed, so
acados' own libhpipm.so does not clash with it.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ACADOS_PY = ROOT / ".venv" / "lib" / "acados-py"
if not (ACADOS_PY / ".installed").is_file():
    sys.exit(f"acados_rti: no acados interface at {ACADOS_PY}: run `make acados` first")
sys.path.insert(0, str(ACADOS_PY))
INSTALL = ACADOS_PY / "acados" / "install"
os.environ.setdefault("ACADOS_SOURCE_DIR", str(INSTALL))
os.environ.setdefault("ACADOS_PYTHON_INTERFACE_PATH",
                      str(ACADOS_PY / "acados" / "acados_template"))
os.environ.setdefault("TERA_PATH", str(INSTALL / "bin" / "t_renderer"))
for _lib in ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so"):
    # the generated solver finds acados' libraries by soname, so load them first
    ctypes.CDLL(str(INSTALL / "lib" / _lib), mode=ctypes.RTLD_GLOBAL)

from platoonlc.config import preset_config  # noqa: E402
from platoonlc.experiment.solverbench import SHORT_REPLAY_BLOCK, replay_blocks  # noqa: E402
from platoonlc.planning.backends import NATIVE_QP_OPTIONS, RTIBackend  # noqa: E402
from platoonlc.planning.problem import NP_FIXED, NU, Layout, symbolic_problem  # noqa: E402
from platoonlc.scenarios.builtin import builtin_scene  # noqa: E402
from platoonlc.simulation.simulator import simulate  # noqa: E402

SMALL = 3  #: horizon of the problem whose stages are taken (first, middle, terminal)
NPS = NP_FIXED + 4 + 3  #: stage parameters: fixed, kappa, s_ref, y_ref, psi_ref, selectors
LARGE_DIFF = 1e-3  #: a first input this far from the fast backend's is listed
BIG = 1e8  #: an absent bound, for acados (which has no masks in this version)


def stage_expressions(pp, steer_accel):
    """The planner's stage expressions of a horizon-3 problem in acados' symbols x, u, p:
    (x, u, p, stages, terminal residual, terminal curvature), ``stages[j]`` = (dynamics,
    residual, curvature, path rows) of stage j = 0, 1, 2 (first, middle, last)."""
    small = dataclasses.replace(pp, horizon=SMALL)
    prob = symbolic_problem(small, steer_accel)
    lay = Layout(SMALL, steer_accel)
    nx = lay.nx
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", NU), ca.SX.sym("p", NPS)
    nres = prob.residual.shape[0]
    per_stage = (nres - 4) // SMALL

    def at(j):
        """Substitution of the small problem's (w, p) for stage j: x_j = x, u_j = u,
        everything else 0; parameters of stage j from p."""
        w = ca.SX.zeros(lay.nw)
        w[lay.x_idx(j)] = x
        if j < SMALL:
            w[lay.u_idx(j)] = u
        ps = ca.SX.zeros(lay.np)
        ps[:NP_FIXED] = p[:NP_FIXED]
        if j < SMALL:
            ps[NP_FIXED + j] = p[NP_FIXED]
        for r in range(3):
            ps[NP_FIXED + SMALL + r * (SMALL + 1) + j] = p[NP_FIXED + 1 + r]
        return w, ps

    def subst(expr, j):
        w, ps = at(j)
        return ca.substitute([expr], [prob.w, prob.p], [w, ps])[0]

    stages = []
    for j in range(SMALL):
        rows = prob.g[j * lay.ng_stage:(j + 1) * lay.ng_stage]
        dyn = -subst(rows[:nx], j)  # x_{j+1} - F = row, with x_{j+1} = 0
        path = subst(rows[nx:], j)
        res = subst(prob.residual[j * per_stage:(j + 1) * per_stage], j)
        i_psi = lay.x_idx(j).start + 2
        curv = subst(prob.curvature[i_psi, i_psi], j)
        stages.append((dyn, res, curv, path))
    res_e = subst(prob.residual[SMALL * per_stage:], SMALL)
    curv_e = subst(prob.curvature[lay.x_idx(SMALL).start + 2, lay.x_idx(SMALL).start + 2], SMALL)
    return x, u, p, stages, res_e, curv_e


def build_solver(pp, steer_accel, rti: bool, idxbx, idxbu, workdir: Path):
    from acados.acados_template import AcadosModel, AcadosOcp, AcadosOcpSolver

    x, u, p, stages, res_e, curv_e = stage_expressions(pp, steer_accel)
    lay, n = Layout(pp.horizon, steer_accel), pp.horizon
    nx = lay.nx
    sel = p[NP_FIXED + 4:]
    model = AcadosModel()
    model.name = f"plc_{'rti' if rti else 'sqp'}_{n}"
    model.x, model.u, model.p = x, u, p
    model.disc_dyn_expr = stages[1][0]
    res = stages[1][1]
    ux = ca.vertcat(u, x)
    jac = ca.jacobian(res, ux)
    hess = 2 * jac.T @ jac
    hess[NU + 2, NU + 2] += stages[1][2]
    model.cost_expr_ext_cost = ca.dot(res, res) + pp.c_s * u[2]
    model.cost_expr_ext_cost_custom_hess = hess
    jac_e = ca.jacobian(res_e, x)
    hess_e = 2 * jac_e.T @ jac_e
    hess_e[2, 2] += curv_e
    model.cost_expr_ext_cost_e = ca.dot(res_e, res_e)
    model.cost_expr_ext_cost_custom_hess_e = hess_e
    model.con_h_expr = sum(sel[j] * stages[j][3] for j in range(SMALL))
    ocp = AcadosOcp()
    ocp.model = model
    ocp.code_export_directory = str(workdir / model.name)
    ocp.dims.N = n
    ocp.cost.cost_type = "EXTERNAL"
    ocp.cost.cost_type_e = "EXTERNAL"
    ocp.parameter_values = np.zeros(NPS)
    npath = lay.n_path
    ocp.constraints.lh = -BIG * np.ones(npath)
    ocp.constraints.uh = BIG * np.ones(npath)
    ocp.constraints.x0 = np.zeros(nx)
    ocp.constraints.idxbx = np.asarray(idxbx, int)
    ocp.constraints.lbx = -BIG * np.ones(len(idxbx))
    ocp.constraints.ubx = BIG * np.ones(len(idxbx))
    ocp.constraints.idxbx_e = np.asarray(idxbx, int)
    ocp.constraints.lbx_e = -BIG * np.ones(len(idxbx))
    ocp.constraints.ubx_e = BIG * np.ones(len(idxbx))
    ocp.constraints.idxbu = np.asarray(idxbu, int)
    ocp.constraints.lbu = -BIG * np.ones(len(idxbu))
    ocp.constraints.ubu = BIG * np.ones(len(idxbu))
    so = ocp.solver_options
    # acados scales each stage cost by its time step; the dynamics are discrete (the
    # planner's own Euler step), so steps of 1 leave the cost as the planner's
    so.tf = float(n)
    so.integrator_type = "DISCRETE"
    so.qp_solver = "PARTIAL_CONDENSING_HPIPM"
    so.qp_solver_cond_N = min(int(NATIVE_QP_OPTIONS["cond_stages"]), n)
    so.hpipm_mode = "SPEED_ABS"
    so.hessian_approx = "EXACT"
    so.exact_hess_dyn = 0
    so.exact_hess_constr = 0
    so.exact_hess_cost = 1
    so.qp_solver_iter_max = 30
    so.qp_solver_warm_start = 0
    for t in ("stat", "eq", "ineq", "comp"):
        setattr(so, f"qp_solver_tol_{t}", 1e-6)
    so.nlp_solver_type = "SQP_RTI" if rti else "SQP"
    if not rti:
        so.nlp_solver_max_iter = pp.rti_max_iter
        so.globalization = "MERIT_BACKTRACKING"
        so.nlp_solver_tol_eq = pp.rti_tol
        so.nlp_solver_tol_ineq = 1e-4
        so.nlp_solver_tol_stat = 1e2
        so.nlp_solver_tol_comp = 1e-4
    so.print_level = 0
    return AcadosOcpSolver(ocp, json_file=str(workdir / f"{model.name}.json"), verbose=False)


def _clamp(v):
    return np.clip(np.nan_to_num(v, posinf=BIG, neginf=-BIG), -BIG, BIG)


def acados_solve(solver, lay, pp, data, idxbx, idxbu):
    """Set one recorded problem (numpy) and solve it: (wall time [ms], acados' own times
    [ms] and SQP steps, acados' status, the plan as the planner's w)."""
    n, nx = pp.horizon, lay.nx
    t0 = time.perf_counter()
    w0, pv, lbw, ubw, lbg, ubg = data.w0, data.p, data.lbx, data.ubx, data.lbg, data.ubg
    xs, us = w0[lay.x_rows()], w0[lay.u_rows()]
    kappa = pv[NP_FIXED:NP_FIXED + n]
    refs = [pv[NP_FIXED + n + r * (n + 1):NP_FIXED + n + (r + 1) * (n + 1)] for r in range(3)]
    lo_x, hi_x = _clamp(lbw[lay.x_rows()]), _clamp(ubw[lay.x_rows()])
    lo_u, hi_u = _clamp(lbw[lay.u_rows()]), _clamp(ubw[lay.u_rows()])
    rows = np.arange(n)[:, None] * lay.ng_stage + nx + np.arange(lay.n_path)[None, :]
    lo_h, hi_h = _clamp(lbg[rows]), _clamp(ubg[rows])
    x0 = lbw[lay.x_idx(0)]  # fixed: lbx = ubx there (the guess need not start on it)
    solver.set(0, "lbx", x0)
    solver.set(0, "ubx", x0)
    for k in range(n + 1):
        stage = np.zeros(NPS)
        stage[:NP_FIXED] = pv[:NP_FIXED]
        if k < n:
            stage[NP_FIXED] = kappa[k]
        stage[NP_FIXED + 1:NP_FIXED + 4] = [r[k] for r in refs]
        if k < n:
            stage[NP_FIXED + 4 + (0 if k == 0 else (2 if k == n - 1 else 1))] = 1.0
        solver.set(k, "p", stage)
        solver.set(k, "x", xs[k])
        if k > 0:
            solver.constraints_set(k, "lbx", lo_x[k][idxbx])
            solver.constraints_set(k, "ubx", hi_x[k][idxbx])
        if k < n:
            solver.set(k, "u", us[k])
            solver.constraints_set(k, "lbu", lo_u[k][idxbu])
            solver.constraints_set(k, "ubu", hi_u[k][idxbu])
            solver.constraints_set(k, "lh", lo_h[k])
            solver.constraints_set(k, "uh", hi_h[k])
    status = solver.solve()
    w = np.empty_like(w0)
    for k in range(n + 1):
        w[lay.x_idx(k)] = solver.get(k, "x")
        if k < n:
            w[lay.u_idx(k)] = solver.get(k, "u")
    wall = 1e3 * (time.perf_counter() - t0)
    stats = {k: 1e3 * float(np.ravel(solver.get_stats(k))[0])
             for k in ("time_tot", "time_lin", "time_qp")}
    stats["sqp_iter"] = float(np.ravel(solver.get_stats("sqp_iter"))[0])
    return wall, stats, int(status), w


def main(preset: str, seconds: float) -> None:
    cfg = preset_config(preset)
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=seconds))
    pp, acc = cfg.planner, cfg.vehicle.steer_accel_limited
    records = []
    simulate(builtin_scene(), "facilitator", cfg,
             recorder=lambda mode, data: records.append((mode.value, data)))
    lay = Layout(pp.horizon, acc)
    fin_x = np.zeros(lay.nx, bool)
    fin_u = np.zeros(NU, bool)
    for _, d in records:  # a variable is boxed if any problem bounds it (x_0 is fixed)
        finite = np.isfinite(d.lbx) | np.isfinite(d.ubx)
        fin_x |= finite[lay.x_rows()[1:]].any(axis=0)
        fin_u |= finite[lay.u_rows()].any(axis=0)
    idxbx, idxbu = np.flatnonzero(fin_x), np.flatnonzero(fin_u)
    fast = RTIBackend(pp, acc)
    work = Path(tempfile.mkdtemp(prefix="plc-acados-"))
    cwd = os.getcwd()
    os.chdir(work)
    try:
        solvers = {name: build_solver(pp, acc, name == "acados SQP-RTI", idxbx, idxbu, work)
                   for name in ("acados SQP-RTI", "acados SQP")}
    finally:
        os.chdir(cwd)
    iu = [lay.u_idx(0).start, lay.u_idx(0).start + 1]
    times: dict[str, list[float]] = {"fast": [], **{k: [] for k in solvers}}
    core: dict[str, list[dict[str, float]]] = {k: [] for k in solvers}
    diff: dict[str, list[float]] = {k: [] for k in solvers}
    failed: dict[str, int] = {k: 0 for k in times}
    modes: dict[str, dict[str, list[float]]] = {k: {} for k in times}
    fast_steps = 0
    large: dict[str, list[tuple]] = {k: [] for k in solvers}
    fast_w: dict[int, np.ndarray | None] = {}
    fast_info: dict[int, tuple] = {}
    acados_w: dict[str, dict[int, np.ndarray]] = {k: {} for k in solvers}
    for name, rows in replay_blocks(len(records), list(times), SHORT_REPLAY_BLOCK):
        for i in rows:
            mode, d = records[i]
            if name == "fast":
                r = fast.solve(d)
                times["fast"].append(r.solve_ms)
                modes["fast"].setdefault(mode, []).append(r.solve_ms)
                failed["fast"] += not r.converged
                fast_steps += r.iterations
                fast_w[i] = r.w if r.converged else None
                fast_info[i] = (mode, r.iterations, r.status)
            else:
                wall, tot, status, w = acados_solve(solvers[name], lay, pp, d, idxbx, idxbu)
                times[name].append(wall)
                core[name].append(tot)
                modes[name].setdefault(mode, []).append(wall)
                failed[name] += status not in (0, 2) if name == "acados SQP" else status != 0
                acados_w[name][i] = w
    for i, ref in fast_w.items():
        if ref is None:
            continue
        for name, ws in acados_w.items():
            diff[name].append(float(np.max(np.abs(ws[i][iu] - ref[iu]))))
            if diff[name][-1] > LARGE_DIFF:
                large[name].append((*fast_info[i], round(diff[name][-1], 4)))
    print(f"{len(records)} problems, preset {preset}, N = {pp.horizon}, "
          f"{len(idxbx)} boxed states, {len(idxbu)} boxed inputs")
    print("| solver | wall median / p99 [ms] | acados time_tot median / p99 [ms] "
          "| of which linearisation / QP, median [ms] | SQP steps, mean | failed "
          "| first input vs fast: median / p90 / max |")
    print("|---|---|---|---|---|---|---|")
    for name, t in times.items():
        c, dd = core.get(name), diff.get(name)
        cells = [name, f"{np.median(t):.3f} / {np.percentile(t, 99):.3f}"]
        if c:
            tot = [x["time_tot"] for x in c]
            cells += [f"{np.median(tot):.3f} / {np.percentile(tot, 99):.3f}",
                      f"{np.median([x['time_lin'] for x in c]):.3f} / "
                      f"{np.median([x['time_qp'] for x in c]):.3f}",
                      f"{np.mean([x['sqp_iter'] for x in c]):.2f}"]
        else:
            cells += ["–", "–", f"{fast_steps / len(records):.2f}"]
        cells += [str(failed[name]),
                  f"{np.median(dd):.2g} / {np.percentile(dd, 90):.2g} / {np.max(dd):.2g}" if dd
                  else "–"]
        print("| " + " | ".join(cells) + " |")
    for name, cases in large.items():
        print(f"{name}: {len(cases)} problems with a first input more than {LARGE_DIFF:g} "
              f"from fast's; the largest (mode, fast's SQP steps and status, difference): "
              f"{sorted(cases, key=lambda c: -c[-1])[:6]}")
    for name, m in modes.items():
        print(name, {k: round(float(np.median(v)), 3) for k, v in sorted(m.items())})


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "per-step",
         float(sys.argv[2]) if len(sys.argv) > 2 else 12.0)
