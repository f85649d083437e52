"""A short golden closed loop of the physical preset: the single-track plant, the lateral
limits, the timed lane change and the RSS rows together, on the built-in scene."""

import dataclasses

import pytest

from platoonlc.config import preset_config
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import Simulation


@pytest.fixture(scope="module")
def loop():
    cfg = preset_config("default")
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=13.0))
    sim = Simulation(builtin_scene(), "facilitator", cfg)
    while not sim.done:
        sim.step()
    return sim


@pytest.fixture(scope="module")
def run(loop):
    return loop.result()


def test_the_facilitator_changes_lanes_like_a_car(loop, run):
    s = run.summary
    # Golden (the default preset's human drivers): the facilitator settles in the TL at
    # 9.5 s (tolerance 1 s), after a lane change of 3.55 s from 10 to 90 % of the move, and
    # never brakes in an emergency. (Its followers do, at 4.6 s: a human driver ahead
    # makes the facilitator brake harder than the plan it shared; docs/results.md. With
    # the idealised drivers none does, and the facilitator settled at 11.05 s.)
    assert s.cav_completion_s[0] == pytest.approx(9.5, abs=1.0)
    assert s.first_collision is None
    assert not any(step[0] for step in loop.runlog.emergency)
    m = s.motion
    assert m.lane_change_s[0] >= 3.0
    assert m.max_lat_accel <= 3.5 and m.max_lat_jerk <= 6.0 and m.max_long_jerk <= 2.5


def test_the_plant_is_not_the_planner(run):
    # The planner commands, the plant moves: with actuator lags the logged speed is not the
    # Euler integral of the commanded accelerations.
    import numpy as np
    log = run.log
    g = log[log.cav_index == 1].sort_values("t")
    v_euler = g.v.iloc[0] + np.cumsum(g.a.to_numpy()[:-1]) * 0.05
    assert np.abs(v_euler - g.v.to_numpy()[1:]).max() > 1e-3
