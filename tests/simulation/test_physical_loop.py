"""A short golden closed loop of the physical preset: the single-track plant, the lateral
limits, the timed lane change and the RSS rows together, on the built-in scene."""

import dataclasses

import pytest

from platoonlc.config import preset_config
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import simulate


@pytest.fixture(scope="module")
def run():
    cfg = preset_config("default")
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=13.0))
    return simulate(builtin_scene(), "facilitator", cfg)


def test_the_facilitator_changes_lanes_like_a_car(run):
    s = run.summary
    # Golden: the facilitator settles in the TL at 11.05 s (tolerance 1 s), after a lane
    # change of 3.35 s from 10 to 90 % of the move.
    assert s.cav_completion_s[0] == pytest.approx(11.05, abs=1.0)
    assert s.first_collision is None and s.aeb_steps == 0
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
