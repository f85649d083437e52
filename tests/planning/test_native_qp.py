"""The fast backend's native QP path (HPIPM's C API, platoonlc.planning.hpipm) against
CasADi's HPIPM plugin, and the fallback to the plugin."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import ConfigError, PlannerParams, preset_config
from platoonlc.planning import hpipm
from platoonlc.planning.backends import (
    NATIVE_QP_INFEASIBLE_MARGIN,
    NATIVE_QP_WIDEN,
    QP_TOL,
    RTIBackend,
    resolve_qp_solver,
)
from platoonlc.planning.problem import Layout
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.scenarios.synthetic import synthetic_scenes
from platoonlc.simulation.simulator import simulate

NATIVE = pytest.mark.skipif(not hpipm.available(),
                            reason=f"native QP path: {hpipm.unavailable_reason()}")


#: The LK/GR QPs' complementarity tolerances the comparisons run at: every QP at QP_TOL, and
#: the default's (planner.qp_tol_comp; LC QPs at QP_TOL). With the looser one two
#: interior-point runs stop at two points of the QP's optimal face's neighbourhood, so their
#: first inputs may part by up to about twice that tolerance more (m/s^2, rad: the
#: acceleration's rows have multipliers of order one).
TOLS = {"tight": QP_TOL, "default": PlannerParams().qp_tol_comp}


def _at(data, tol: float):
    """``data`` with its LK/GR QPs' tolerance ``tol`` (an LC problem's stays QP_TOL)."""
    return data if data.qp_tol_comp == QP_TOL else dataclasses.replace(data, qp_tol_comp=tol)


def _input_bound(tol: float) -> float:
    """How far two plans' first inputs may part at that tolerance (m/s^2, rad)."""
    return 1e-3 + 2 * (tol - QP_TOL)


def _captured(seconds: float):
    """The planner problems of the default preset's facilitator run on the built-in scene
    (the plugin solving), and that config."""
    cfg = preset_config("default")
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=seconds),
                      planner=dataclasses.replace(cfg.planner, qp_solver="casadi"))
    records = []
    simulate(builtin_scene(), "facilitator", cfg,
             recorder=lambda mode, data: records.append((mode, data)))
    return cfg, records


@NATIVE
@pytest.mark.parametrize("tol", TOLS.values(), ids=TOLS.keys())
def test_native_and_plugin_give_the_same_plans_within_the_solver_tolerance(tol):
    cfg, records = _captured(7.0)  # the facilitator is in LC from 5.8 s
    accel = cfg.vehicle.steer_accel_limited
    plugin = RTIBackend(cfg.planner, accel)
    native = RTIBackend(dataclasses.replace(cfg.planner, qp_solver="native"), accel)
    assert (plugin.qp_solver, native.qp_solver) == ("casadi", "native")
    lay = Layout(cfg.planner.horizon, accel)
    xs, u0 = lay.x_rows(), lay.u_idx(0)
    modes = set()
    for mode, data in records:
        data = _at(data, tol)
        a, b = plugin.solve(data), native.solve(data)
        assert a.accepted(plugin.feasibility_tol) and b.accepted(native.feasibility_tol)
        modes.add(mode)
        # The first input, which the CAV applies, within 1e-3 (m/s^2, rad) at QP_TOL; the
        # planned path within 5 cm.
        assert np.max(np.abs(a.w[u0][:2] - b.w[u0][:2])) < _input_bound(tol)
        assert np.max(np.abs(a.w[xs[:, :2]] - b.w[xs[:, :2]])) < 0.05
        assert b.f == pytest.approx(a.f, rel=1e-3, abs=1e-3)
    assert len(records) > 100 and len(modes) >= 2


@NATIVE
@pytest.mark.parametrize("tol", TOLS.values(), ids=TOLS.keys())
def test_a_warm_started_qp_gives_the_cold_plans_in_fewer_iterations(tol):
    cfg, records = _captured(7.0)
    accel = cfg.vehicle.steer_accel_limited
    native = RTIBackend(dataclasses.replace(cfg.planner, qp_solver="native"), accel)
    lay = Layout(cfg.planner.horizon, accel)
    xs, u0 = lay.x_rows(), lay.u_idx(0)
    buffers: dict[int, dict] = {}  # one set of buffers per CAV, as each planner keeps
    iterations = {"cold": 0, "warm": 0}
    committed = [_at(data, tol) for _, data in records if data.qp_warm is not None]
    for data in committed:
        cold = native.solve(dataclasses.replace(data, qp_warm=None))
        iterations["cold"] += native._native_qp.info[1]
        warm = native.solve(dataclasses.replace(
            data, qp_warm=buffers.setdefault(id(data.qp_warm), {})))
        iterations["warm"] += native._native_qp.info[1]
        assert warm.accepted(native.feasibility_tol) == cold.accepted(native.feasibility_tol)
        assert np.max(np.abs(warm.w[u0][:2] - cold.w[u0][:2])) < _input_bound(tol)
        assert np.max(np.abs(warm.w[xs[:, :2]] - cold.w[xs[:, :2]])) < 0.05
    assert len(committed) > 100 and len(buffers) == 3
    # 14 % fewer on these first seconds of the built-in scene (30-40 % on cruising
    # synthetic scenes, docs/solver.md)
    assert iterations["warm"] < 0.9 * iterations["cold"]


@NATIVE
def test_the_complementarity_tolerance_is_set_per_solve_and_the_others_stay():
    cfg, records = _captured(2.0)
    accel = cfg.vehicle.steer_accel_limited
    native = RTIBackend(dataclasses.replace(cfg.planner, qp_solver="native"), accel)
    iterations = {QP_TOL: 0.0, 1e-3: 0.0, 0.0: 0.0}
    for _, data in records[:60]:
        native.load(data)
        qp, _ = native._native_for(data)
        native._blocks()
        for tol in (QP_TOL, 1e-3, 0.0):  # 0: the last one set (1e-3) stays
            assert qp.solve(tol_comp=tol) == 0
            stat, eq, ineq, comp = qp.info[2:]
            assert max(stat, eq, ineq) <= QP_TOL and comp <= max(tol, 1e-3)
            iterations[tol] += qp.info[1]
    assert iterations[1e-3] < 0.9 * iterations[QP_TOL]
    assert iterations[0.0] == iterations[1e-3]


@NATIVE
def test_the_native_qp_reports_an_infeasible_qp():
    cfg, records = _captured(0.5)
    accel = cfg.vehicle.steer_accel_limited
    native = RTIBackend(dataclasses.replace(cfg.planner, qp_solver="native"), accel)
    mode, data = records[0]
    buffers: dict = {}
    assert native.solve(dataclasses.replace(data, qp_warm=buffers)).accepted(
        native.feasibility_tol)
    (warm,) = buffers.values()
    assert warm[0] == 1.0  # a converged QP left its multipliers there
    # A speed bound above every speed the CAV can reach in the first step: no plan exists,
    # warm-started or not.
    lay = Layout(cfg.planner.horizon, accel)
    lbx = data.lbx.copy()
    lbx[lay.x_rows()[1, 3]] = data.w0[lay.x_rows()[0, 3]] + 5.0
    res = native.solve(dataclasses.replace(data, lbx=lbx, rescue_qp=False, retry_w0=None,
                                           qp_warm=buffers))
    assert not res.accepted(native.feasibility_tol) and res.status == "qp_failed"
    assert warm[0] == 0.0  # and the next solve starts cold


def test_both_qp_paths_start_from_the_same_barrier_parameter():
    """LC_feasible's answer is whether an LC QP converges within its iterations, and the
    barrier parameter's start moves it: the plugin with HPIPM's default answered 7 of
    1,626 LC problems of synthetic-0000 to -0007 "no" where the native path says "yes",
    and 1 the other way (docs/solver.md, session 31). The fallback takes the native
    path's start."""
    from platoonlc.planning.backends import HPIPM_OPTIONS, NATIVE_QP_OPTIONS, QP_MU0

    assert HPIPM_OPTIONS["mu0"] == NATIVE_QP_OPTIONS["mu0"] == QP_MU0
    assert HPIPM_OPTIONS["iter_max"] == NATIVE_QP_OPTIONS["iter_max"]
    assert HPIPM_OPTIONS["mode"] == NATIVE_QP_OPTIONS["mode"]


def test_auto_falls_back_to_the_plugin_where_the_native_path_is_off(monkeypatch):
    monkeypatch.setenv("PLATOONLC_NATIVE_QP", "0")
    assert hpipm.unavailable_reason() == "turned off (PLATOONLC_NATIVE_QP=0)"
    assert resolve_qp_solver("auto") == "casadi"
    assert resolve_qp_solver("casadi") == "casadi"
    with pytest.raises(hpipm.NativeUnavailable, match="turned off"):
        resolve_qp_solver("native")
    # The backend built without it solves with the plugin.
    pp = dataclasses.replace(preset_config("default").planner, horizon=10)
    assert RTIBackend(pp, True).qp_solver == "casadi"


def test_a_native_library_that_is_missing_is_named(monkeypatch, tmp_path):
    monkeypatch.setenv("PLATOONLC_NATIVE_DIR", str(tmp_path))
    monkeypatch.delenv("PLATOONLC_NATIVE_QP", raising=False)
    hpipm._library.cache_clear()
    try:
        if not hpipm.cpu_supported():
            pytest.skip("the CPU lacks AVX2/FMA: the library is not looked for")
        assert "not built" in hpipm.unavailable_reason()
        assert resolve_qp_solver("auto") == "casadi"
    finally:
        hpipm._library.cache_clear()


def test_qp_solver_is_checked():
    with pytest.raises(ConfigError, match="planner.qp_solver"):
        PlannerParams(qp_solver="qpoases")


def test_the_stage_layout_agrees_with_the_c_layer():
    # The record size the Python side lays out, per block, for the default shape.
    nx, nu, ng = 8, 3, 4
    blocks = [nx * nx, nx * nu, nx, nx * nx, nu * nx, nu * nu, nx, nu, ng * nx, ng * nu,
              ng, ng, nx, nx, nu, nu]
    assert hpipm.stage_size(nx, nu, ng) == sum(blocks)
    if hpipm.available():
        assert hpipm._library().plc_qp_stage_size(nx, nu, ng) == sum(blocks)


@NATIVE
def test_the_bundled_libraries_licences_are_shipped_beside_them():
    d = hpipm.native_dir()
    notice = (d / "NOTICE.md").read_text()
    for name in ("HPIPM", "BLASFEO"):
        text = (d / f"{name}-LICENSE.txt").read_text()
        assert text.startswith(f"{name} -- ") and "2-Clause BSD License" in text
        assert f"{name}-LICENSE.txt" in notice


def _reach_qp(x_lo: float, x_hi: float, iter_max: int = 30, n: int = 4) -> hpipm.OcpQP:
    """x_{k+1} = x_k + u_k from x_0 = 0 with |u_k| <= 1 and x_n in [x_lo, x_hi]: feasible
    exactly when x_lo <= n (and x_hi >= -n)."""
    rec = hpipm.stage_size(1, 1, 0)
    blocks, step = np.zeros((n + 1, rec)), np.zeros(2 * n)
    # A, B, b, Q, S, R, q, r, then lbx, ubx, lbu, ubu
    blocks[:, :8] = [1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0]
    blocks[:, 8:] = [-1e10, 1e10, -1.0, 1.0]  # x free (masked out) but at stage n
    blocks[n, 8:10] = [x_lo, x_hi]
    return hpipm.OcpQP(n, 1, 1, 0, blocks, step, iter_max=iter_max, mu0=100.0, tol=QP_TOL)


@NATIVE
def test_a_certificate_proves_an_infeasible_qp_and_never_a_feasible_one():
    def certificate(x_lo, iter_max=30):
        qp = _reach_qp(x_lo, x_lo + 1.0, iter_max)
        status = qp.solve()
        return status, qp.infeasibility(NATIVE_QP_WIDEN, NATIVE_QP_INFEASIBLE_MARGIN)

    # Out of reach by 1 and by 1e-3: HPIPM fails, and the certificate proves why.
    for x_lo in (5.0, 4.0 + 1e-3):
        status, value = certificate(x_lo)
        assert status != 0 and value < 0
    # Feasible, stopped at the iteration limit before it converged: not proven.
    status, value = certificate(2.0, iter_max=2)
    assert status == 1 and value >= 0
    # Out of reach by less than the QP's tolerance: HPIPM converges (a step that misses
    # the dynamics by that much), so the margin must not prove it infeasible.
    qp = _reach_qp(4.0 + 1e-7, 5.0)
    assert qp.solve() == 0
    assert qp.infeasibility(NATIVE_QP_WIDEN, NATIVE_QP_INFEASIBLE_MARGIN) >= 0
    assert qp.infeasibility(0.0, 0.0) < 0  # without the margin it is infeasible
    # Out of reach by less than the widening: feasible once widened.
    qp = _reach_qp(4.0 + 1e-9, 5.0)
    qp.solve()
    assert qp.infeasibility(NATIVE_QP_WIDEN, 0.0) >= 0


def _failing_lc_run():
    """The per-step preset's facilitator run on synthetic-0000, whose lane-change trials
    fail by the hundred, and that config."""
    cfg = preset_config("per-step")
    return cfg, synthetic_scenes(1, 0, n_cavs=cfg.coordination.n_cavs)[0]


@NATIVE
def test_a_qp_proven_infeasible_is_not_tried_again_and_the_plans_stay(monkeypatch):
    cfg, scene = _failing_lc_run()
    solves = {"proven": 0, "retried": 0, "retry converged": 0}
    real_solve, real_certificate = hpipm.OcpQP.solve, hpipm.OcpQP.infeasibility

    def solve(qp, widen=0.0, *args, **kwargs):
        status = real_solve(qp, widen, *args, **kwargs)
        if widen:
            solves["retried"] += 1
            solves["retry converged"] += status == 0
        return status

    def certificate(qp, *args):
        value = real_certificate(qp, *args)
        solves["proven"] += value < 0
        return value

    monkeypatch.setattr(hpipm.OcpQP, "solve", solve)
    monkeypatch.setattr(hpipm.OcpQP, "infeasibility", certificate)
    skipping = simulate(scene, "facilitator", cfg)
    counts = dict(solves)
    assert counts["proven"] > 50 and counts["retried"] < counts["proven"]
    # Every QP tried again, as before the certificate: the same plans, and no retry of a
    # QP proven infeasible converges.
    proven_retries = {"n": 0}

    def retry_all(qp, *args):
        value = real_certificate(qp, *args)
        if value < 0:
            proven_retries["n"] += 1
        return 1.0

    monkeypatch.setattr(hpipm.OcpQP, "infeasibility", retry_all)
    solves.update(dict.fromkeys(solves, 0))
    every = simulate(scene, "facilitator", cfg)
    assert proven_retries["n"] == counts["proven"]
    assert solves["retried"] == counts["retried"] + counts["proven"]
    assert solves["retry converged"] == counts["retry converged"]
    assert skipping.log.to_csv() == every.log.to_csv()
