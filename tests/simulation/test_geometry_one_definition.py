"""One vehicle geometry for the simulator and the planner (VehicleSpec.axles)."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.coordination.coordinator import Coordinator
from platoonlc.models.road import Road
from platoonlc.models.vehicle import euler_step
from platoonlc.planning.problem import NP_FIXED
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.scenarios.scene import CAV_BODY, Scene
from platoonlc.scenarios.synthetic import synthetic_scenes
from platoonlc.simulation.simulator import simulate

#: CAV 2 of the test scene: a 6 m van with asymmetric axles.
VAN = {"length": 6.0, "width": 2.2, "l_f": 1.3, "l_r": 2.1}


def van_scene() -> Scene:
    sc = builtin_scene()
    vehicles = tuple(dataclasses.replace(v, **VAN) if v.cav_index == 2 else v
                     for v in sc.vehicles)
    return dataclasses.replace(sc, vehicles=vehicles)


def test_a_cav_is_planned_and_moved_with_its_own_axles():
    # On a curve, so that every CAV steers and the axle distances matter.
    cfg = Config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=1.0),
                      road=Road(curvature=1.0 / 300.0))
    seen = set()
    res = simulate(van_scene(), "facilitator", cfg,
                   recorder=lambda mode, data: seen.add(tuple(data.p[NP_FIXED - 2:NP_FIXED])))
    # The planners plan the van with l_f = 1.3, l_r = 2.1 and the others with the paper's car.
    assert seen == {(1.3, 2.1), (2.235, 2.235)}
    # The simulator moves the van with the same axles: its logged motion is one Euler step
    # of eq. (1) with them (and not with l_f = l_r = length / 2).
    log = res.log[res.log.cav_index == 2].sort_values("t")
    z = log[["s", "e_y", "e_psi", "v"]].to_numpy().T
    u = log[["a", "delta"]].to_numpy().T
    assert np.abs(u[1, 5:]).min() > 0.005
    kappa = cfg.road.kappa(z[0, :-1])
    nxt = euler_step(z[:, :-1], u[:, :-1], kappa, cfg.simulation.dt, 1.3, 2.1)
    np.testing.assert_allclose(nxt, z[:, 1:], atol=1e-9)
    half = euler_step(z[:, :-1], u[:, :-1], kappa, cfg.simulation.dt, 3.0, 3.0)
    assert np.abs(half[2] - z[2, 1:]).max() > 1e-4  # length / 2 each would be another car


def test_scene_sources_give_cavs_the_papers_car():
    assert CAV_BODY == (4.47, 2.0)
    for sc in synthetic_scenes(40, seed=0):
        assert {(c.length, c.width, c.axles) for c in sc.cavs} == {(4.47, 2.0, (2.235, 2.235))}
    assert {(c.length, c.width) for c in builtin_scene().cavs} == {CAV_BODY}


def test_axles_round_trip_and_are_validated(tmp_path):
    sc = van_scene()
    again = Scene.from_dict(sc.to_dict())
    assert again == sc and again.cavs[1].axles == (1.3, 2.1)
    assert "l_f" not in sc.to_dict()["vehicles"][0]  # default axles are not written
    bad = sc.to_dict()
    bad["vehicles"][1]["l_f"] = 5.0  # l_f + l_r above the body length
    with pytest.raises(ValueError, match="axle distances"):
        Scene.from_dict(bad)


def test_formation_slots_come_from_the_pairwise_d_safe():
    # CAV 3 is a 12 m truck: its slot is d_safe(facilitator, truck) + margin/n ahead of the
    # facilitator, and CAV 2's slot another d_safe(truck, CAV 2) + margin/n ahead of that.
    cfg = Config()
    bodies = [(2.235, 2.235, 2.0, 4.47), (2.235, 2.235, 2.0, 4.47), (3.0, 3.0, 2.5, 12.0)]
    coord = Coordinator("facilitator", cfg, [0, 1, 2], 20.0, bodies=bodies)
    m = cfg.coordination.facilitator_margin / 3
    d_gap = cfg.perception.d_gap
    d13 = d_gap + 0.5 * (4.47 + 12.0)
    d32 = d_gap + 0.5 * (12.0 + 4.47)
    assert coord.slot_offset[3] == pytest.approx(-(d13 + m))
    assert coord.slot_offset[2] == pytest.approx(-(d13 + m + d32 + m))
    assert coord.agents[2].planner.vp.wheelbase == pytest.approx(6.0)
    assert coord.agents[2].planner.vp.width == 2.5
    # Equal cars: the slots are the paper's (n - i + 1) spacings of d_safe + margin / n.
    same = Coordinator("facilitator", cfg, [0, 1, 2], 20.0)
    spacing = d_gap + 4.47 + m
    assert same.slot_offset == pytest.approx({3: -spacing, 2: -2 * spacing})
