"""Faults: a late or lossy V2V channel, perception noise, hard-braking NPCs; seeded per
scene and strategy."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from platoonlc.config import Config, EmergencyBrakeParams, FaultParams, preset_config
from platoonlc.coordination.v2v import V2VBus
from platoonlc.errors import ConfigError
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.scenarios.synthetic import synthetic_scenes
from platoonlc.simulation.fault_injection import fault_generators, perceived
from platoonlc.simulation.safety import emergency_braking
from platoonlc.simulation.simulator import simulate
from tests.coordination.test_strategies import snapshot

N, DT = 40, 0.05
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim-i80-cam6" / \
    "i80-0400-0415-camera6.csv"


def _plan(s0: float, v: float) -> np.ndarray:
    k = np.arange(N + 1)
    return np.column_stack([s0 + DT * v * k, np.zeros(N + 1), np.zeros(N + 1),
                            np.full(N + 1, v)])


def test_latency_delays_each_plan_by_its_steps():
    bus = V2VBus(latency_steps=2)
    bus.publish(2, 5, _plan(0.0, 20.0))  # a plan at 20 m/s, made at step 5
    for step in (6, 7):  # not there yet: constant speed at the measured 10 m/s
        _, _, v = bus.prediction(2, step, N, DT, 1.0, 0.0, 10.0)
        assert np.all(v == 10.0)
    _, _, v = bus.prediction(2, 8, N, DT, 1.0, 0.0, 10.0)  # step 5 + 1 + 2
    assert np.all(v == 20.0)
    ideal = V2VBus()
    ideal.publish(2, 5, _plan(0.0, 20.0))
    assert np.all(ideal.prediction(2, 6, N, DT, 1.0, 0.0, 10.0)[2] == 20.0)


def test_a_lossy_channel_keeps_the_last_plan_received_shifted():
    bus = V2VBus(loss=0.5, rng=np.random.default_rng(3))
    for step in range(400):
        bus.publish(1, step, _plan(10.0 * DT * step, 10.0))
    assert bus.sent == 400 and 150 < bus.lost < 250
    # A plan far older than its horizon still predicts (its last state, at constant speed).
    old = V2VBus()
    old.publish(1, 0, _plan(0.0, 5.0))
    s, _, v = old.prediction(1, 100, N, DT, 50.0, 0.0, 5.0)
    assert s[0] == 50.0 and np.allclose(np.diff(s), DT * 5.0) and np.all(v == 5.0)
    with pytest.raises(ValueError):
        V2VBus(loss=0.1)  # a lossy channel needs a generator


def test_perception_noise_touches_the_npcs_only():
    snap = snapshot([(100.0, 0.0, 10.0), (93.0, 0.0, 10.0)], [(120.0, 0.0, 9.0)] * 50)
    npc = ~snap.is_cav
    faults = FaultParams(sense_pos_sigma=0.5, sense_speed_sigma=0.3)
    seen = perceived(snap, npc, faults, np.random.default_rng(0))
    assert np.all(seen.s[~npc] == snap.s[~npc]) and np.all(seen.v[~npc] == snap.v[~npc])
    err = seen.s[npc] - snap.s[npc]
    assert 0.3 < err.std() < 0.7 and np.all(seen.v >= 0)
    assert perceived(snap, npc, FaultParams(), None) is snap


def test_events_are_the_same_for_every_strategy_the_channel_is_not():
    faults = FaultParams(hard_brake_events=2, v2v_loss=0.2)
    rng_a, ev_a = fault_generators(0, "scene-7", "passive", faults, 25.0)
    rng_b, ev_b = fault_generators(0, "scene-7", "facilitator", faults, 25.0)
    assert [e.start for e in ev_a] == [e.start for e in ev_b]  # paired over strategies
    assert rng_a.random() != rng_b.random()  # own streams for the losses and noise
    _, ev_c = fault_generators(0, "scene-8", "passive", faults, 25.0)
    assert [e.start for e in ev_a] != [e.start for e in ev_c]  # one child per scene


def test_a_hard_braking_npc_brakes_and_the_cavs_do_not_hit_it():
    cfg = Config().replace(faults=FaultParams(hard_brake_events=1),
                           simulation=dataclasses.replace(Config().simulation, duration=10.0))
    s = simulate(builtin_scene(), "facilitator", cfg).summary
    (start, vid), = s.faults["hard_brakes"]
    assert 1.0 <= start <= 8.0 and vid is not None
    assert s.traffic.npc_max_brake == pytest.approx(9.0)
    assert s.collisions_cav_at_fault == 0


@pytest.mark.parametrize("fields, says", [
    ({"v2v_loss": 1.0}, "v2v_loss"),
    ({"v2v_latency_steps": -1}, "v2v_latency_steps"),
    ({"sense_pos_sigma": -0.1}, "sense_pos_sigma"),
    ({"hard_brake_duration": 0.0}, "hard_brake_duration"),
])
def test_bad_fault_fields(fields, says):
    with pytest.raises(ConfigError, match=says):
        FaultParams(**fields)


def test_hard_braking_beyond_the_physical_limit_is_refused():
    with pytest.raises(ConfigError, match="npc_max_brake"):
        Config().replace(faults=FaultParams(hard_brake_decel=12.0))


# -- automatic emergency braking ([aeb]) ---------------------------------------------------

def _braking(active, lead, gap, v, a=(0.0, 0.0, 0.0, 0.0), **fields):
    params = EmergencyBrakeParams(enabled=True, **fields)
    return emergency_braking(np.array(active), np.array([0, 1]), np.array(lead),
                             np.array(gap, float), np.array(v, float), np.array(a, float),
                             -3.0, params)[0]


def test_emergency_braking_triggers_on_time_to_collision_and_holds_while_closing():
    # CAV 0 closes at 5 m/s on 5 m (TTC 1 s < 1.5 s); CAV 1 at 1 m/s on 5 m (TTC 5 s).
    lead, gap, v = [2, 3, -1, -1], [5.0, 5.0, np.inf, np.inf], [15.0, 11.0, 10.0, 10.0]
    assert list(_braking([False, False], lead, gap, v)) == [True, False]
    assert list(_braking([False, False], lead, gap, v, ttc_s=0.5)) == [False, False]
    # Once braking it holds while closing in, even with the TTC above the threshold ...
    assert list(_braking([False, True], lead, gap, v)) == [True, True]
    # ... and lets go when no longer closing, or with nobody ahead.
    assert list(_braking([True, True], [2, -1, -1, -1], gap, [10.0, 15.0, 10.0, 10.0])) \
        == [False, False]
    # An overlap (a collision already) brakes; the layer switched off never does.
    assert list(_braking([False, False], lead, [0.0, -0.1, np.inf, np.inf], v)) == [True, True]
    off = emergency_braking(np.array([True, True]), np.array([0, 1]), np.array(lead),
                            np.array(gap), np.array(v), np.zeros(4), -3.0,
                            EmergencyBrakeParams())[0]
    assert not off.any()


def test_emergency_braking_when_the_leader_brakes_harder_than_the_planner_can():
    # Both CAVs at 15 m/s, 10 m behind a leader at 15 m/s (no closing, no TTC): a leader
    # braking at 9 m/s^2 stops in 12.5 m, and stopping behind it takes 225 / 45 = 5 m/s^2
    # > 3; one braking at 2 m/s^2 stops in 56 m, and 225 / 132.5 = 1.7 m/s^2 suffice.
    lead, gap, v = [2, 3, -1, -1], [10.0, 10.0, np.inf, np.inf], [15.0, 15.0, 15.0, 15.0]
    assert list(_braking([False, False], lead, gap, v, a=[0, 0, -9.0, -2.0])) == [True, False]
    # A CAV braking at its emergency limit is such a leader for the CAV behind it.
    assert list(_braking([False, False], [1, 2, -1, -1], [3.0, 20.0, np.inf, np.inf],
                         v, a=[0, -9.0, 0, 0])) == [True, False]


def test_emergency_braking_cannot_be_weaker_than_the_planner():
    with pytest.raises(ConfigError, match="aeb.decel"):
        Config().replace(aeb=EmergencyBrakeParams(decel=2.0))
    with pytest.raises(ConfigError, match="aeb.ttc_s"):
        EmergencyBrakeParams(ttc_s=0.0)
    with pytest.raises(ConfigError, match="aeb.jerk"):
        EmergencyBrakeParams(jerk=-1.0)


def test_emergency_braking_that_never_triggers_changes_nothing():
    cfg = Config().replace(simulation=dataclasses.replace(Config().simulation, duration=3.0))
    off = simulate(builtin_scene(), "facilitator", cfg)
    on = simulate(builtin_scene(), "facilitator",
                  cfg.replace(aeb=EmergencyBrakeParams(enabled=True)))
    assert on.summary.aeb_steps == 0
    assert np.array_equal(on.cav_inputs, off.cav_inputs)


def test_emergency_braking_avoids_the_rear_end_collision_with_a_9_ms2_driver():
    # Synthetic scene 4 of seed 0: at 3.6 s the NPC ahead of a CAV brakes at 9 m/s^2, and
    # the CAV, braking at the planner's 3 m/s^2, hits it at 4.85 s (docs/results.md).
    scene = synthetic_scenes(5, 0)[4]
    base = Config().replace(faults=FaultParams(hard_brake_events=1),
                            simulation=dataclasses.replace(Config().simulation, duration=6.0))
    without = simulate(scene, "passive", base).summary
    assert without.collisions_cav_at_fault >= 1 and without.aeb_steps == 0
    res = simulate(scene, "passive", base.replace(aeb=EmergencyBrakeParams(enabled=True)))
    s = res.summary
    assert s.collisions == 0 and s.aeb_steps > 0
    a = res.cav_inputs[..., 0]
    assert a.min() == pytest.approx(-9.0)  # the physical limit, not the planner's -3
    # The brakes build up at the actuator's 40 m/s^3 (2 m/s^2 per step), never at once.
    assert (-np.diff(a, axis=0)).max() <= 40.0 * 0.05 + 1e-9


def test_a_collision_ends_the_run_and_is_no_completion():
    # The same rear-end collision without emergency braking: the run stops at the first
    # contact, records it, and counts no completion (bodies do not drive through each other).
    scene = synthetic_scenes(5, 0)[4]
    base = Config().replace(faults=FaultParams(hard_brake_events=1),
                            simulation=dataclasses.replace(Config().simulation, duration=6.0))
    res = simulate(scene, "passive", base)
    s = res.summary
    first = s.first_collision
    assert first is not None and first["cav_at_fault"]
    assert s.steps * 0.05 == pytest.approx(first["t"])
    assert res.log.t.max() == pytest.approx(first["t"] - 0.05)
    assert first["closing_speed"] > 0.5
    cav_ids = set(res.log.vehicle_id[res.log.role == "cav"])
    assert first["rear_id"] in cav_ids and not s.completed
    on = simulate(scene, "passive", base.replace(simulation=dataclasses.replace(
        base.simulation, stop_at_collision=False))).summary
    assert on.steps == 120 and on.first_collision == first


def test_emergency_braking_on_an_rss_violation_only_when_an_event_breaks_the_rule():
    # CAV 0 at 20 m/s, 10 m behind an NPC at 20 m/s: RSS with rho 0.3 s, 8 m/s^2 against
    # 9 m/s^2 needs 20 * 0.3 + 400 / 16 - 400 / 18 = 8.78 m, kept. At 6 m it is broken.
    rss = (0.3, 8.0, np.array([9.0, 9.0, 9.0, 9.0]))
    params = EmergencyBrakeParams(enabled=True)

    def run(gap, was_ok, active=False):
        return emergency_braking(np.array([active, False]), np.array([0, 1]),
                                 np.array([2, -1, -1, -1]), np.array([gap, np.inf, 0, 0]),
                                 np.array([20.0, 20.0, 20.0, 20.0]), np.zeros(4), -3.0,
                                 params, rss, np.array(was_ok))
    on, ok = run(10.0, [True, True])
    assert not on[0] and ok[0]
    on, ok = run(6.0, [True, True])
    assert on[0] and not ok[0]  # the gap fell below the RSS distance: brake
    on, _ = run(6.0, [False, True])
    assert not on[0]  # below it already (a scene that starts so): the planner's to restore
    on, _ = run(6.0, [False, True], active=True)
    assert on[0]  # once braking, it holds until the RSS distance is back


# -- the emergency layer looks into the lane a CAV is entering ----------------------------

def _entering(e_y: float, psi: float = 0.05):
    """A CAV (row 0) at 10 m/s on its way to the TL (centre -3.8 m), 7 m behind an NPC
    (row 1) in the TL's centre, and an NPC (row 2) far ahead in the OL."""
    s = np.array([0.0, 11.485, 60.0])
    return (s, np.array([e_y, -3.8, 0.0]), np.array([psi, 0.0, 0.0]),
            np.array([2.0, 1.9, 1.9]), np.array([4.47, 4.5, 4.5]))


def test_lane_leaders_see_the_target_lane_before_the_bodies_overlap():
    from platoonlc.models.geometry import turned_leaders
    from platoonlc.simulation.safety import lane_leaders
    s, e_y, psi, w, ln = _entering(-0.6)
    rows = np.array([0])
    # The turned body (-1.7 .. 0.5 m) does not overlap the NPC (-4.75 .. -2.85 m) ...
    assert turned_leaders(s, e_y, psi, w, ln)[0][0] == 2
    # ... but a CAV changing into the TL has it ahead, 11.485 - 4.485 = 7 m away.
    lead, gap, concerned = lane_leaders(s, e_y, psi, w, ln, rows, -3.8, 3.8,
                                        np.array([True]))
    assert lead[0] == 1 and gap[0] == pytest.approx(7.0) and concerned[0]
    # Not changing lanes and not reaching into the TL's band (below -1.9 m): none.
    lead, gap, concerned = lane_leaders(s, e_y, psi, w, ln, rows, -3.8, 3.8,
                                        np.array([False]))
    assert lead[0] == -1 and np.isinf(gap[0]) and not concerned[0]
    # Reaching into it on the way there is enough (a lane change the planner gave up
    # while the body still moves on) ...
    s, e_y, psi, w, ln = _entering(-1.5, -0.05)
    lead, _, concerned = lane_leaders(s, e_y, psi, w, ln, rows, -3.8, 3.8, np.array([False]))
    assert lead[0] == 1 and concerned[0]
    # ... but not on the way out of it: the car ahead there is beside, ever further away.
    s, e_y, psi, w, ln = _entering(-1.5, 0.05)
    lead, _, concerned = lane_leaders(s, e_y, psi, w, ln, rows, -3.8, 3.8, np.array([False]))
    assert lead[0] == -1 and not concerned[0]
    # A centre still in the lane keeps it concerned whatever the heading (sway, or the start
    # of a lane change out of it).
    s, e_y, psi, w, ln = _entering(-2.2, 0.05)
    lead, _, concerned = lane_leaders(s, e_y, psi, w, ln, rows, -3.8, 3.8, np.array([False]))
    assert lead[0] == 1 and concerned[0]
    # Only the CAVs in ``rows`` are concerned.
    lead, _, _ = lane_leaders(s, e_y, psi, w, ln, np.array([], int), -3.8, 3.8,
                              np.array([]))
    assert (lead == -1).all()


def test_a_leader_new_to_a_lane_below_the_rss_distance_is_the_planners_to_restore():
    # The CAV of _entering, 7 m behind an NPC at 7 m/s in the lane it enters: RSS (0.3 s,
    # 8 against 9 m/s^2) needs 3 + 100 / 16 - 49 / 18 = 6.5 m at 10 m/s ... with the CAV
    # at 12 m/s, 3.6 + 9 - 2.72 = 9.9 m: broken.
    rss = (0.3, 8.0, np.array([9.0, 9.0, 9.0]))
    params = EmergencyBrakeParams(enabled=True, ttc_s=0.5)

    def run(fresh):
        return emergency_braking(np.array([False]), np.array([0]), np.array([1, -1, -1]),
                                 np.array([7.0, np.inf, np.inf]), np.array([12.0, 7.0, 7.0]),
                                 np.zeros(3), -3.0, params, rss, np.array([True]),
                                 np.zeros(1), np.array([fresh]))[0]
    assert run(False)[0]  # a gap that has just fallen below it: an event, brake
    assert not run(True)[0]  # the CAV has just begun to enter the lane: not an event


@pytest.mark.skipif(not DATA.exists(), reason=f"shared I-80 data not found at {DATA}")
def test_a_lane_change_behind_a_9_ms2_driver_brakes_in_time():
    # I-80 scene f1926-l2-l3 (the 97th of seed 0), facilitator, one hard-braking NPC: at
    # 16.97 s the NPC ahead of CAV 2 in the TL brakes at 9 m/s^2 while CAV 2 is 7.2 m behind
    # it, half-way into the TL. An emergency layer that looked only along the turned body
    # saw it at 17.9 s and CAV 2 hit it at 18.55 s, closing at 6.1 m/s.
    from platoonlc.scenarios.extract import extract_scenes
    from platoonlc.scenarios.ngsim import read_ngsim
    scenes, _ = extract_scenes(read_ngsim(DATA), 97, np.random.default_rng(0))
    scene = scenes[96]
    assert scene.id == "f1926-l2-l3"
    # (The event's time is drawn over the run's duration: the whole 25 s.)
    s = simulate(scene, "facilitator", preset_config("default").replace(
        faults=FaultParams(hard_brake_events=1))).summary
    assert s.faults["hard_brakes"][0][0] == pytest.approx(16.97)
    assert s.collisions == 0 and s.aeb_steps > 0


def test_the_compiled_emergency_layer_decides_as_the_numpy_form_to_the_bit():
    # The built-in scene's facilitator run, whose followers brake at the layer's limit
    # (docs/results.md) while the facilitator changes lanes (the lane sets, their fresh
    # entries and the RSS rule), once with the compiled layer and once with its numpy form:
    # the same inputs to the bit.
    from platoonlc.simulation.simulator import Simulation
    from tests.simulation.numpy_safety import NumpyEmergencyLayer

    cfg = preset_config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=9.0))
    assert cfg.aeb.enabled and cfg.planner.rss

    def run(numpy_form: bool):
        sim = Simulation(builtin_scene(), "facilitator", cfg)
        if numpy_form:
            lay = sim.safety
            sim.safety = NumpyEmergencyLayer(lay.params, lay.rows, lay.width, lay.length,
                                             lay.lanes, lay.lane_width, lay.tl_offset,
                                             lay.a_min, lay.rss_rule)
        while not sim.done:
            sim.step()
        return sim.result()

    compiled, numpy_form = run(False), run(True)
    assert compiled.summary.aeb_steps > 0
    assert compiled.summary.aeb_steps == numpy_form.summary.aeb_steps
    assert compiled.cav_inputs.tobytes() == numpy_form.cav_inputs.tobytes()
