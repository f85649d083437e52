"""The road: lanes, and the Cartesian coordinates of Frenet points, on a hand-computed
circle."""

import dataclasses
import math

import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.models.road import Road
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import simulate


def test_cartesian_on_a_circle_of_radius_100():
    road = Road(curvature=0.01)  # radius 100 m, turning left, centre at (0, 100)
    quarter = 0.5 * math.pi * 100.0  # a quarter circle along the OL centre line
    x, y = road.to_cartesian([0.0, quarter, quarter, 2 * quarter], [0.0, 0.0, 3.8, 0.0])
    np.testing.assert_allclose(x, [0.0, 100.0, 96.2, 0.0], atol=1e-9)
    np.testing.assert_allclose(y, [0.0, 100.0, 100.0, 200.0], atol=1e-9)
    # every point of the OL lies on the circle, every TL point 3.8 m inside it
    s = np.linspace(0, 600, 50)
    for e_y in (0.0, 3.8, -3.8):
        px, py = road.to_cartesian(s, np.full(s.size, e_y))
        np.testing.assert_allclose(np.hypot(px, py - 100.0), 100.0 - e_y)
    assert road.heading(quarter, 0.1) == pytest.approx(0.5 * math.pi + 0.1)


def test_straight_road_is_the_identity():
    x, y = Road().to_cartesian([5.0, 7.0], [0.0, 3.8])
    assert list(x) == [5.0, 7.0] and list(y) == [0.0, 3.8]


def test_trajectories_carry_the_cartesian_pose_on_a_curved_road():
    cfg = Config()
    cfg = cfg.replace(road=dataclasses.replace(cfg.road, curvature=0.002),
                      simulation=dataclasses.replace(cfg.simulation, duration=1.0))
    log = simulate(builtin_scene(), "passive", cfg).log
    r = 1 / 0.002
    np.testing.assert_allclose(np.hypot(log.x, log.y - r), r - log.e_y, rtol=1e-9)
    np.testing.assert_allclose(log.heading, 0.002 * log.s + log.e_psi)
