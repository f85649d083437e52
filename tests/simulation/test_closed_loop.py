"""Short golden closed-loop runs on the built-in scene, with tolerances."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.runlog import LOG_COLUMNS
from platoonlc.simulation.simulator import simulate


def short(duration):
    cfg = Config()
    return cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=duration))


@pytest.fixture(scope="module")
def facilitator_run():
    return simulate(builtin_scene(), "facilitator", short(10.0))


def test_golden_facilitator_changes_lanes_first(facilitator_run):
    s = facilitator_run.summary
    # Golden values of the reference run (IPOPT, default config: per-step rate bounds and
    # the brake-now row): the facilitator settles in the TL at 7.10 s (the fast backend:
    # 7.10 s too) and the others are in GR. Tolerance: 0.5 s. (Without the brake-now row,
    # planner.safe_stop_now = False, it closed in on its OL leader and settled at 4.65 s.)
    assert s.cav_completion_s[0] == pytest.approx(7.10, abs=0.5), (
        f"facilitator LC_complete moved to {s.cav_completion_s[0]} s (golden 7.10 s)")
    assert s.cav_completion_s[1:] == [None, None]
    assert s.collisions == 0
    assert s.min_gap_m > 0.5
    log = facilitator_run.log
    last = log[np.isclose(log.t, log.t.max())]
    modes = dict(zip(last.cav_index.dropna().astype(int), last["mode"][last.role == "cav"],
                     strict=True))
    assert modes == {1: "GR", 2: "GR", 3: "GR"}
    assert s.solver.failures <= 5


def test_facilitator_holds_its_heading_in_gap_regulation(facilitator_run):
    # Opening the gap asks for more braking than a_min; the heading funnel keeps the
    # facilitator from "braking" by weaving (before it, |e_psi| reached 0.34 rad here).
    cfg = Config()
    log = facilitator_run.log
    t1 = facilitator_run.summary.cav_completion_s[0]
    f = log[(log.cav_index == 1) & (log.t > t1)]
    assert len(f) > 50
    assert f.e_psi.abs().max() <= cfg.planner.heading_max + 1e-6
    lo, hi = cfg.road.lane_bounds(cfg.road.tl_offset)
    half = 0.5 * cfg.vehicle.width
    assert f.e_y.min() >= lo + half - 1e-3 and f.e_y.max() <= hi - half + 1e-3


def test_log_has_every_vehicle_at_every_step(facilitator_run):
    log = facilitator_run.log
    assert list(log.columns) == LOG_COLUMNS
    n_veh = len(builtin_scene().vehicles)
    assert len(log) == n_veh * facilitator_run.summary.steps
    assert set(log.role) == {"cav", "npc"}
    assert log[log.role == "npc"]["mode"].eq("").all()


def test_same_inputs_give_the_same_run():
    a = simulate(builtin_scene(), "passive", short(1.0))
    b = simulate(builtin_scene(), "passive", short(1.0))
    cols = ["s", "e_y", "e_psi", "v", "a", "delta"]
    np.testing.assert_allclose(a.log[cols].to_numpy(), b.log[cols].to_numpy(), rtol=0,
                               atol=1e-9)


def test_npcs_keep_their_lanes_and_never_reverse(facilitator_run):
    npc = facilitator_run.log[facilitator_run.log.role == "npc"]
    assert npc.v.min() >= 0.0
    assert (npc.groupby("vehicle_id").e_y.agg(lambda e: e.max() - e.min()) < 0.05).all()


def test_closed_loop_on_a_constant_curvature_road():
    from platoonlc.models.road import Road
    cfg = short(2.0).replace(road=Road(curvature=1.0 / 300.0))
    res = simulate(builtin_scene(), "passive", cfg)
    assert res.summary.collisions == 0
    assert res.summary.solver.failures == 0
    spread = res.log.groupby(["role", "vehicle_id"]).e_y.agg(lambda e: e.max() - e.min())
    assert (spread.loc["npc"] < 0.05).all()
    assert (spread.loc["cav"] < 0.3).all()  # starting with delta = 0 on the curve
