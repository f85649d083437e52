"""The fast backend's native QP path (HPIPM's C API, platoonlc.planning.hpipm) against
CasADi's HPIPM plugin, and the fallback to the plugin."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import ConfigError, PlannerParams, preset_config
from platoonlc.planning import hpipm
from platoonlc.planning.backends import RTIBackend, resolve_qp_solver
from platoonlc.planning.problem import Layout
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import simulate

NATIVE = pytest.mark.skipif(not hpipm.available(),
                            reason=f"native QP path: {hpipm.unavailable_reason()}")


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
def test_native_and_plugin_give_the_same_plans_within_the_solver_tolerance():
    cfg, records = _captured(7.0)  # the facilitator is in LC from 5.8 s
    accel = cfg.vehicle.steer_accel_limited
    plugin = RTIBackend(cfg.planner, accel)
    native = RTIBackend(dataclasses.replace(cfg.planner, qp_solver="native"), accel)
    assert (plugin.qp_solver, native.qp_solver) == ("casadi", "native")
    lay = Layout(cfg.planner.horizon, accel)
    xs, u0 = lay.x_rows(), lay.u_idx(0)
    modes = set()
    for mode, data in records:
        a, b = plugin.solve(data), native.solve(data)
        assert a.accepted(plugin.feasibility_tol) and b.accepted(native.feasibility_tol)
        modes.add(mode)
        # The first input, which the CAV applies, within 1e-3 (m/s^2, rad); the planned
        # path within 5 cm.
        assert np.max(np.abs(a.w[u0][:2] - b.w[u0][:2])) < 1e-3
        assert np.max(np.abs(a.w[xs[:, :2]] - b.w[xs[:, :2]])) < 0.05
        assert b.f == pytest.approx(a.f, rel=1e-3, abs=1e-3)
    assert len(records) > 100 and len(modes) >= 2


@NATIVE
def test_a_warm_started_qp_gives_the_cold_plans_in_fewer_iterations():
    cfg, records = _captured(7.0)
    accel = cfg.vehicle.steer_accel_limited
    native = RTIBackend(dataclasses.replace(cfg.planner, qp_solver="native"), accel)
    lay = Layout(cfg.planner.horizon, accel)
    xs, u0 = lay.x_rows(), lay.u_idx(0)
    buffers: dict[int, dict] = {}  # one set of buffers per CAV, as each planner keeps
    iterations = {"cold": 0, "warm": 0}
    committed = [data for _, data in records if data.qp_warm is not None]
    for data in committed:
        cold = native.solve(dataclasses.replace(data, qp_warm=None))
        iterations["cold"] += native._native_qp.info[1]
        warm = native.solve(dataclasses.replace(
            data, qp_warm=buffers.setdefault(id(data.qp_warm), {})))
        iterations["warm"] += native._native_qp.info[1]
        assert warm.accepted(native.feasibility_tol) == cold.accepted(native.feasibility_tol)
        assert np.max(np.abs(warm.w[u0][:2] - cold.w[u0][:2])) < 1e-3
        assert np.max(np.abs(warm.w[xs[:, :2]] - cold.w[xs[:, :2]])) < 0.05
    assert len(committed) > 100 and len(buffers) == 3
    # 14 % fewer on these first seconds of the built-in scene (30-40 % on cruising
    # synthetic scenes, docs/solver.md)
    assert iterations["warm"] < 0.9 * iterations["cold"]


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
