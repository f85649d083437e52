"""Human drivers: the reaction delay, the bounded jerk, MOBIL on crafted snapshots, the
lateral motion of a lane change, and the lane-change rate of NGSIM data."""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonlc.config import preset_config
from platoonlc.errors import ConfigError
from platoonlc.models.vehicle import euler_step
from platoonlc.scenarios.ngsim import Trajectories
from platoonlc.traffic.eidm import EIDMParams
from platoonlc.traffic.human import (
    HumanTraffic,
    TrafficParams,
    draw_drivers,
    mobil_decisions,
    quintic,
)
from platoonlc.traffic.model import TrafficScene

DT = 0.05
L = 4.47  # wheelbase of every test vehicle [m]
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim-i80-cam6" / \
    "i80-0400-0415-camera6.csv"
#: Drivers all alike and exact: no spread, no estimation errors.
EXACT = dict(cv_T=0.0, cv_s0=0.0, cv_a=0.0, cv_b=0.0, cv_v0=0.0, distance_error=0.0,
             speed_error=0.0)


def _traffic(s, e_y, v, cav=None, **fields):
    """A HumanTraffic over vehicles at s, e_y, v (lanes at 0 and -3.8 m); ``cav`` marks
    the vehicles the test drives itself."""
    n = len(s)
    is_cav = np.zeros(n, bool) if cav is None else np.asarray(cav, bool)
    params = TrafficParams(model="human", **{**EXACT, **fields})
    home = np.where(np.abs(np.asarray(e_y) + 3.8) < 1.9, -3.8, 0.0)
    sc = TrafficScene(length=np.full(n, 4.5), width=np.full(n, 1.9),
                      wheelbase=np.full(n, L), is_cav=is_cav, home=home, lanes=(0.0, -3.8),
                      lane_width=3.8, v_des=20.0)
    drivers = draw_drivers(EIDMParams(), 20.0, params, is_cav, np.random.default_rng(0))
    traffic = HumanTraffic(sc, drivers, params, 9.0, 0.05, 0.5, DT,
                           np.random.default_rng(1))
    z = np.zeros((4, n))
    z[0], z[1], z[3] = s, e_y, v
    return traffic, z


def _drive(traffic, z, steps, lead_accel=None):
    """Run ``steps`` steps; the CAV entries accelerate at ``lead_accel(t)``. Returns the
    accelerations (steps, n) and lateral offsets (steps, n)."""
    u = np.zeros((2, z.shape[1]))
    acc, ey = [], []
    for k in range(steps):
        t = k * DT
        a, steer = traffic.decide(t, z, u, np.zeros(z.shape[1]))
        if lead_accel is not None:
            a = np.where(traffic.sc.is_cav, lead_accel(t), a)
            steer = np.where(traffic.sc.is_cav, 0.0, steer)
        u = np.vstack([np.maximum(a, -z[3] / DT), steer])
        z = euler_step(z, u, np.zeros(z.shape[1]), DT, L / 2, L / 2)
        z[3] = np.maximum(z[3], 0.0)
        acc.append(u[0].copy())
        ey.append(z[1].copy())
    return np.array(acc), np.array(ey)


def test_a_driver_sees_the_leader_brake_one_reaction_time_late():
    # Follower (row 0) 25 m behind a leader (row 1, driven by the test) at 15 m/s; the
    # leader brakes at 6 m/s^2 from t = 1 s. With a reaction time of 0.6 s (12 steps) the
    # follower acts as if nothing had happened until it sees the first braked state.
    def run(brake, reaction):
        traffic, z = _traffic([0.0, 29.5], [0.0, 0.0], [15.0, 15.0], cav=[False, True],
                              reaction_min=reaction, reaction_max=reaction,
                              lane_changes=False)
        return _drive(traffic, z, 60, lambda t: -6.0 if brake and t >= 1.0 else 0.0)[0][:, 0]
    k0 = 20  # the step at which the leader brakes (t = 1 s)
    quiet, braking = run(False, 0.6), run(True, 0.6)
    # The braking is applied in step k0, seen in the state of step k0 + 1, and by the
    # follower 12 steps later.
    assert np.array_equal(quiet[:k0 + 13], braking[:k0 + 13])
    assert braking[k0 + 14] < quiet[k0 + 14] - 0.05
    # Without a reaction time it responds at once.
    quiet0, braking0 = run(False, 0.0), run(True, 0.0)
    assert braking0[k0 + 2] < quiet0[k0 + 2] - 0.05


def test_a_driver_builds_its_braking_up_at_a_bounded_jerk_except_in_an_emergency():
    # The same follower behind a leader that brakes at 2 m/s^2 (gently) or at 9 m/s^2.
    def run(decel):
        traffic, z = _traffic([0.0, 29.5], [0.0, 0.0], [15.0, 15.0], cav=[False, True],
                              reaction_min=0.3, reaction_max=0.3, lane_changes=False)
        return _drive(traffic, z, 100, lambda t: -decel if t >= 1.0 else 0.0)[0][:, 0]
    p = TrafficParams()
    gentle = run(2.0)
    assert np.abs(np.diff(gentle)).max() <= p.jerk * DT + 1e-9
    hard = run(9.0)
    steps = np.abs(np.diff(hard))
    assert steps.max() > p.jerk * DT  # an emergency: faster than the normal jerk ...
    assert steps.max() <= p.emergency_jerk * DT + 1e-9  # ... but not at once
    assert hard.min() < -p.emergency_decel


def _mobil(s, e_y, v, **fields):
    traffic, z = _traffic(s, e_y, v, **fields)
    u = np.zeros((2, len(s)))
    free = np.array([True] + [False] * (len(s) - 1))
    go, gain, lead, fol = mobil_decisions(z, u, z[1], traffic.sc.width, traffic.home,
                                          traffic.sc, traffic.dr, traffic.p, free)
    return bool(go[0]), float(gain[0]), int(lead[0]), int(fol[0])


def test_a_driver_watching_several_vehicles_ahead_brakes_for_the_second_before_its_leader():
    # A queue at 15 m/s, 20-m gaps: the driver (row 0), its leader (row 1, a driver that
    # reacts 1.2 s late) and a car ahead of it (row 2, driven by the test) that brakes at
    # 6 m/s^2 from t = 1 s, or does not. Watching one vehicle, the driver departs from its
    # undisturbed run only after its leader does; watching five, before.
    def run(k, brake):
        traffic, z = _traffic([0.0, 24.5, 49.0], [0.0] * 3, [15.0] * 3,
                              cav=[False, False, True], reaction_min=0.3,
                              reaction_max=0.3, anticipation=k, lane_changes=False)
        traffic.set_reactions(np.array([0.3, 1.2, 0.0]))
        return _drive(traffic, z, 80, lambda t: -6.0 if brake and t >= 1.0 else 0.0)[0]

    def first_departure(quiet, braking):
        return int(np.argmax(braking < quiet - 0.05))
    for k in (1, 5):
        quiet, braking = run(k, False), run(k, True)
        leader, driver = (first_departure(quiet[:, i], braking[:, i]) for i in (1, 0))
        assert leader > 20 + 24  # the leader: the braking, seen 1.2 s (24 steps) late
        if k == 1:
            assert driver > leader
        else:
            assert driver <= 20 + 8  # the car ahead of the leader, seen 0.3 s late


def test_in_a_steady_queue_watching_more_vehicles_changes_nothing():
    # Ten drivers at 15 m/s with their equilibrium gap of j s0 + j v T ahead of every j-th:
    # every vehicle ahead asks for the acceleration the nearest one does.
    s_star = 2.0 + 15.0 * 1.0
    s = np.arange(10) * (s_star + 4.5)
    accs = []
    for k in (1, 5):
        traffic, z = _traffic(s, np.zeros(10), np.full(10, 15.0), reaction_min=0.0,
                              reaction_max=0.0, anticipation=k, lane_changes=False)
        accs.append(traffic.decide(0.0, z, np.zeros((2, 10)), np.zeros(10))[0])
    assert accs[1] == pytest.approx(accs[0], abs=1e-12)


def test_mobil_changes_lanes_away_from_a_slow_leader_into_a_free_lane():
    # Driver 0 at 15 m/s, 15 m behind a car at 5 m/s; the other lane is free.
    go, gain, lead, fol = _mobil([0.0, 19.5], [0.0, 0.0], [15.0, 5.0])
    assert go and gain > 1.0 and lead == -1 and fol == -1
    # A threshold above the gain holds it back.
    assert not _mobil([0.0, 19.5], [0.0, 0.0], [15.0, 5.0], threshold=gain + 0.1)[0]


def test_mobil_refuses_an_unsafe_gap_and_one_not_worth_it():
    # A car in the other lane 3 m behind (its front 3 m short of the driver's rear),
    # closing at 5 m/s: unsafe.
    go, _, _, fol = _mobil([0.0, 19.5, -7.5], [0.0, 0.0, -3.8], [15.0, 5.0, 20.0])
    assert not go and fol == 2
    # The same car far behind and slower: safe, and the driver goes.
    go, _, _, fol = _mobil([0.0, 19.5, -60.0], [0.0, 0.0, -3.8], [15.0, 5.0, 10.0])
    assert go and fol == 2
    # A leader as slow in the other lane: nothing to gain.
    go, gain, lead, _ = _mobil([0.0, 19.5, 19.5], [0.0, 0.0, -3.8], [15.0, 5.0, 5.0])
    assert not go and lead == 2 and abs(gain) < 0.5


def test_mobil_politeness_weighs_the_old_followers_loss():
    # The driver cruises behind a leader at 14 m/s; a fast car (row 2) 20 m behind it
    # wants past. At a threshold of 0.5 m/s^2 a selfish driver stays (its own gain is
    # below it); a polite one frees the lane for it.
    s, e_y, v = [0.0, 30.0, -25.0], [0.0, 0.0, 0.0], [14.0, 14.0, 20.0]
    go, selfish, _, _ = _mobil(s, e_y, v, politeness_min=0.0, politeness_max=0.0,
                               threshold=0.5)
    assert not go and 0 < selfish < 0.5
    go, gain, _, _ = _mobil(s, e_y, v, politeness_min=1.0, politeness_max=1.0, threshold=0.5)
    assert go and gain > 0.5


def test_a_lane_change_is_a_smooth_move_of_a_few_seconds_into_the_next_lane():
    # Driver 0 behind a slow car, free lane beside: it changes lanes by MOBIL.
    traffic, z = _traffic([0.0, 19.5], [0.0, 0.0], [12.0, 5.0], cav=[False, True],
                          lc_min=4.0, lc_max=4.0, lc_cooldown=0.0)
    _, ey = _drive(traffic, z, 200, lambda t: 0.0)
    y = ey[:, 0]
    assert len(traffic.changes) == 1
    rep = traffic.report(np.array([10, 11]))
    assert rep["npc_lane_changes"] == 1 and rep["lane_changes"][0]["to_tl"]
    assert y[-1] == pytest.approx(-3.8, abs=0.05)
    assert y.min() > -3.8 - 0.15  # no overshoot into the lane beyond
    # 10-90 % of the move: a quintic over 4 s takes 0.52 of it, about 2.1 s.
    moved = -y / 3.8
    t10, t90 = (np.argmax(moved >= f) * DT for f in (0.1, 0.9))
    assert 1.7 <= t90 - t10 <= 2.7
    # Lateral acceleration from the path: the quintic's peak 5.77 D / T^2 = 1.37 m/s^2.
    ay = np.diff(y, 2) / DT**2
    assert np.abs(ay).max() < 2.0


def test_quintic_profile_starts_and_ends_at_rest():
    frac, rate, acc = quintic(np.array([0.0, 0.5, 1.0, 1.5]))
    assert frac.tolist() == [0.0, 0.5, 1.0, 1.0]
    assert rate[0] == rate[2] == 0.0 and rate[1] == pytest.approx(1.875)
    assert acc[0] == acc[2] == 0.0


def test_drivers_differ_and_cavs_are_the_nominal_driver():
    params = TrafficParams(model="human")
    is_cav = np.array([True] + [False] * 999)
    dr = draw_drivers(EIDMParams(), 20.0, params, is_cav, np.random.default_rng(0))
    assert dr.T[0] == EIDMParams().T and dr.reaction[0] == 0.0
    assert np.std(dr.T[1:]) / np.mean(dr.T[1:]) == pytest.approx(params.cv_T, rel=0.1)
    assert np.mean(dr.T[1:]) == pytest.approx(EIDMParams().T, rel=0.05)
    assert params.reaction_min <= dr.reaction[1:].min() < dr.reaction[1:].max() <= \
        params.reaction_max
    assert (dr.v0 > 0).all() and (dr.s0 > 0).all()


def test_bad_traffic_fields_are_refused():
    with pytest.raises(ConfigError, match="traffic.model"):
        TrafficParams(model="vissim")
    with pytest.raises(ConfigError, match="traffic.reaction_min"):
        TrafficParams(reaction_min=1.0, reaction_max=0.5)
    with pytest.raises(ConfigError, match="traffic.jerk"):
        TrafficParams(jerk=0.0)
    with pytest.raises(ConfigError, match="traffic.anticipation"):
        TrafficParams(anticipation=0)


def test_human_drivers_are_the_default_and_run_closed_loop_the_paper_keeps_its_npcs():
    from platoonlc.scenarios.builtin import builtin_scene
    from platoonlc.simulation.simulator import simulate

    assert preset_config("paper").traffic.model == "eidm"
    assert preset_config("per-step").traffic.model == "eidm"
    cfg = preset_config("default")
    assert cfg.traffic.model == "human"
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=4.0))
    s = simulate(builtin_scene(), "passive", cfg).summary
    assert s.traffic.npc_lane_changes == len(s.traffic.lane_changes)
    assert s.steps == 80


def test_ngsim_lane_change_rate_counts_consecutive_frames_of_a_vehicle():
    from platoonlc.experiment.calibration import ngsim_lane_change_rate

    rows = []
    for f in range(36000):  # vehicle 1: one hour in lane 2, then lane 3 (one change)
        rows.append((1, f, 2 if f < 18000 else 3))
    rows += [(2, f, 1) for f in range(18000)]  # vehicle 2: half an hour in lane 1 ...
    rows += [(2, 18000, 7)]  # ... then onto a ramp lane (not a main lane: no change)
    rows += [(3, 5, 4), (3, 9, 5)]  # a gap in the frames: no change either
    t = pd.DataFrame(rows, columns=["vehicle", "frame", "lane"]).assign(
        s=0.0, v=0.0, length=4.5, width=1.9)
    r = ngsim_lane_change_rate(Trajectories(Path("x"), "site_csv", None, t))
    assert r["lane_changes"] == 1
    assert r["vehicle_hours"] == pytest.approx(1.5, abs=0.001)


@pytest.mark.skipif(not DATA.exists(), reason=f"shared I-80 data not found at {DATA}")
def test_the_i80_file_has_76_lane_changes_in_5_vehicle_hours():
    from platoonlc.experiment.calibration import ngsim_lane_change_rate
    from platoonlc.scenarios.ngsim import read_ngsim

    r = ngsim_lane_change_rate(read_ngsim(DATA))
    assert r["lane_changes"] == 76 and r["vehicle_hours"] == pytest.approx(5.0, abs=0.05)


def test_the_compiled_perception_drives_as_the_numpy_form_to_the_bit():
    # Forty drivers on two lanes with every source of spread on (reaction times, errors,
    # drivers of their own, lane changes), once with the compiled perception and EIDM and
    # once with their numpy forms: every acceleration and steering angle the same.
    from tests.traffic.numpy_forms import NumpyPerception

    rng = np.random.default_rng(3)
    n = 40
    s = np.sort(rng.uniform(0.0, 500.0, n)) + np.arange(n) * 6.0
    e_y = np.where(rng.random(n) < 0.5, 0.0, -3.8) + rng.normal(0.0, 0.1, n)
    v = rng.uniform(8.0, 20.0, n)
    cav = np.zeros(n, bool)
    cav[[5, 20]] = True

    def run(cls):
        params = TrafficParams(model="human")
        home = np.where(e_y < -1.9, -3.8, 0.0)
        sc = TrafficScene(length=rng_len, width=np.full(n, 1.9), wheelbase=np.full(n, L),
                          is_cav=cav, home=home, lanes=(0.0, -3.8), lane_width=3.8,
                          v_des=20.0)
        drivers = draw_drivers(EIDMParams(), 20.0, params, cav, np.random.default_rng(0))
        traffic = cls(sc, drivers, params, 9.0, 0.05, 0.5, DT, np.random.default_rng(1))
        z = np.zeros((4, n))
        z[0], z[1], z[3] = s, e_y, v
        acc, ey = _drive(traffic, z, 300, lambda t: -3.0 if 2.0 <= t < 4.0 else 0.5)
        return acc, ey, traffic.changes

    rng_len = rng.uniform(4.0, 6.0, n)
    acc, ey, changes = run(HumanTraffic)
    acc_np, ey_np, changes_np = run(NumpyPerception)
    assert changes and changes == changes_np
    assert acc.tobytes() == acc_np.tobytes() and ey.tobytes() == ey_np.tobytes()


def test_compiled_mobil_decides_as_the_numpy_form_to_the_bit():
    # Random snapshots of two lanes, some drivers changing lanes (wider apparent bodies),
    # some leaders and followers absent, drivers of their own: every decision, incentive,
    # new leader and new follower the same as the numpy form's.
    from tests.traffic.numpy_forms import mobil_decisions as numpy_mobil

    rng = np.random.default_rng(7)
    params = TrafficParams(model="human", politeness_min=0.0, politeness_max=1.0)
    went = 0
    for trial in range(60):
        n = int(rng.integers(1, 25))
        s = rng.uniform(0.0, 40.0 * n, n)
        e_y = np.where(rng.random(n) < 0.5, 0.0, -3.8) + rng.normal(0.0, 0.3, n)
        v = rng.uniform(0.0, 25.0, n)
        cav = rng.random(n) < 0.2
        home = np.where(e_y < -1.9, -3.8, 0.0)
        sc = TrafficScene(length=rng.uniform(4.0, 12.0, n), width=np.full(n, 1.9),
                          wheelbase=np.full(n, L), is_cav=cav, home=home, lanes=(0.0, -3.8),
                          lane_width=3.8, v_des=20.0)
        drivers = draw_drivers(EIDMParams(), 20.0, params, cav, rng)
        z = np.zeros((4, n))
        z[0], z[1], z[3] = s, e_y, v
        u = np.zeros((2, n))
        u[0] = rng.uniform(-4.0, 2.0, n)
        w_app = np.where(rng.random(n) < 0.15, 5.7, 1.9)
        free = rng.random(n) < 0.6
        args = (z, u, e_y, w_app, home, sc, drivers, params, free)
        got, want = mobil_decisions(*args), numpy_mobil(*args)
        for g, w in zip(got, want, strict=True):
            assert g.dtype == w.dtype and g.tobytes() == w.tobytes(), trial
        went += int(got[0].sum())
    assert went > 10  # lane changes were decided, not only refused
