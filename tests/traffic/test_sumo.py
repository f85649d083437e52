"""SUMO's drivers (traffic.model = "sumo"): a CAV's pose reaches SUMO, SUMO's NPCs brake
for it and change lanes with a continuous lateral motion, and a closed loop through the
CLI is checked by the project and by SUMO."""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from platoonlc.errors import ConfigError
from platoonlc.traffic.eidm import EIDMParams
from platoonlc.traffic.human import TrafficParams, draw_drivers
from platoonlc.traffic.model import TrafficScene

libsumo = pytest.importorskip("libsumo", reason="SUMO is the sumo extra (make test installs it)")

DT = 0.05
LANES = (0.0, 3.8)


def _traffic(s, e_y, v, cav, v_des=20.0, cf="EIDM", width=None, lc="LC2013", curvature=0.0):
    from platoonlc.traffic.sumo import SumoTraffic

    n = len(s)
    is_cav = np.asarray(cav, bool)
    width = np.full(n, 1.9) if width is None else np.asarray(width, float)
    sc = TrafficScene(length=np.full(n, 4.5), width=width, wheelbase=np.full(n, 2.7),
                      is_cav=is_cav, home=np.asarray(e_y, float), lanes=LANES,
                      lane_width=3.8, v_des=v_des)
    exact = TrafficParams(cv_T=0, cv_s0=0, cv_a=0, cv_b=0, cv_v0=0)
    drivers = draw_drivers(EIDMParams(), v_des, exact, is_cav, np.random.default_rng(0))
    traffic = SumoTraffic(sc, np.asarray(s, float), np.asarray(v, float), drivers, DT, 30.0, 0,
                          cf, 4.0, 9.0, curvature, lc)
    z = np.zeros((4, n))
    z[0], z[1], z[3] = s, e_y, v
    return traffic, z


def _step(traffic, z, cav_accel=0.0):
    """One step: SUMO decides, the test's CAVs move at ``cav_accel`` (one value, or one per
    vehicle), SUMO's NPCs settle."""
    u = np.zeros((2, z.shape[1]))
    traffic.decide(0.0, z, u, np.zeros(z.shape[1]))
    cav = traffic.sc.is_cav
    accel = np.broadcast_to(np.asarray(cav_accel, float), cav.shape)
    z[3][cav] = np.maximum(z[3][cav] + DT * accel[cav], 0.0)
    z[0][cav] += DT * z[3][cav]
    traffic.settle(0.0, z)
    return z


def test_a_sumo_driver_brakes_for_a_cav_that_brakes_and_keeps_off_it():
    # An NPC 20 m behind a CAV, both at 15 m/s in the OL; the CAV brakes at 4 m/s^2 from
    # 1 s to a stop. A second CAV beside the NPC in the TL brakes with it, so that the NPC
    # cannot pass at once (it does, later, round the stopped CAV: SUMO's drivers do).
    traffic, z = _traffic([0.0, 24.5, 0.0], [0.0, 0.0, 3.8], [15.0, 15.0, 15.0],
                          cav=[False, True, True])
    try:
        speeds, gaps, ey = [], [], []
        for k in range(200):
            a = -4.0 if k >= 20 else 0.0
            z = _step(traffic, z, cav_accel=[0.0, a, a])
            if k == 0:
                # SUMO has the CAV where the project put it (its front bumper).
                x, y = libsumo.vehicle.getPosition("v1")
                assert x == pytest.approx(traffic.road.x0 + z[0][1] - DT * z[3][1] + 2.25, abs=1e-6)
            speeds.append(z[3][0])
            gaps.append(z[0][1] - z[0][0] - 4.5)
            ey.append(z[1][0])
        speeds, gaps, ey = map(np.array, (speeds, gaps, ey))
        assert speeds[19] == pytest.approx(15.0, abs=0.5)
        behind = ey < 0.5  # still in the CAV's lane
        assert speeds[behind].min() < 9.0  # it braked, from 15 m/s, behind the CAV ...
        assert gaps[behind].min() > 1.0  # ... and kept off it
        assert traffic.report(np.arange(3))["sumo"]["collisions"] == 0
    finally:
        traffic.close()


def test_a_sumo_lane_change_is_a_continuous_move_into_the_other_lane():
    # An NPC at 18 m/s 30 m behind a slow car (5 m/s, a CAV the test drives); the TL is
    # free: SUMO's LC2013 changes lanes, over --lanechange.duration (4 s), not at once.
    traffic, z = _traffic([0.0, 34.5], [0.0, 0.0], [18.0, 5.0], cav=[False, True])
    try:
        ey = []
        for _ in range(200):
            z = _step(traffic, z)
            ey.append(z[1][0])
        ey = np.array(ey)
        assert ey[-1] == pytest.approx(3.8, abs=0.05)
        moving = np.flatnonzero((ey > 0.05) & (ey < 3.75))
        assert moving.size * DT >= 3.0  # seconds between the lanes
        assert np.abs(np.diff(ey)).max() < 3.8 * DT / 4.0 * 2.5  # no jump
        report = traffic.report(np.arange(2))
        assert report["npc_lane_changes"] == 1 and report["lane_changes"][0]["to_tl"]
    finally:
        traffic.close()


def test_bad_sumo_settings_are_refused():
    with pytest.raises(ConfigError, match="sumo_car_following"):
        TrafficParams(model="sumo", sumo_car_following="Wiedemann")
    with pytest.raises(ConfigError, match="SUMO drives every NPC"):
        TrafficParams(model="sumo", npc="replay")
    from platoonlc.traffic.sumo import SumoTraffic

    sc = TrafficScene(length=np.full(2, 4.5), width=np.full(2, 1.9), wheelbase=np.full(2, 2.7),
                      is_cav=np.array([False, True]), home=np.zeros(2), lanes=LANES,
                      lane_width=3.8, v_des=20.0)
    drivers = draw_drivers(EIDMParams(), 20.0, TrafficParams(), sc.is_cav,
                           np.random.default_rng(0))
    with pytest.raises(ConfigError, match="half a circle"):
        SumoTraffic(sc, np.array([0.0, 20.0]), np.full(2, 10.0), drivers, DT, 60.0, 0, "EIDM",
                    4.0, 9.0, curvature=1e-2)


@pytest.mark.parametrize("curvature", [2e-3, -2e-3, 0.0])
def test_on_a_curved_road_sumo_keeps_its_drivers_in_their_lanes_along_the_arc(curvature):
    # A road of radius 500 m, turning left or right: a CAV the test drives along the TL's
    # centre at 15 m/s, an NPC free ahead in the OL. SUMO's pose of the CAV maps back to
    # the CAV's own Frenet pose, and the NPC stays on its lane's centre, heading along it.
    from platoonlc.traffic.sumo import SumoTraffic

    sc = TrafficScene(length=np.full(2, 4.5), width=np.full(2, 1.9), wheelbase=np.full(2, 2.7),
                      is_cav=np.array([False, True]), home=np.array([0.0, 3.8]), lanes=LANES,
                      lane_width=3.8, v_des=15.0)
    exact = TrafficParams(cv_T=0, cv_s0=0, cv_a=0, cv_b=0, cv_v0=0)
    drivers = draw_drivers(EIDMParams(), 15.0, exact, sc.is_cav, np.random.default_rng(0))
    traffic = SumoTraffic(sc, np.array([40.0, 0.0]), np.full(2, 15.0), drivers, DT, 10.0, 0,
                          "IDM", 4.0, 9.0, curvature=curvature)
    z = np.zeros((4, 2))
    z[0], z[1], z[3] = [40.0, 0.0], [0.0, 3.8], 15.0
    try:
        for _ in range(100):
            z = _step(traffic, z)
        x, y = libsumo.vehicle.getPosition("v1")
        h = np.radians(90.0 - libsumo.vehicle.getAngle("v1"))
        s, e_y, theta = traffic.road.frenet(x - 2.25 * np.cos(h), y - 2.25 * np.sin(h))
        assert s == pytest.approx(z[0][1] - DT * 15.0, abs=0.05)
        assert e_y == pytest.approx(3.8, abs=0.05) and h - theta == pytest.approx(0, abs=1e-3)
        assert np.abs(z[1][0]) < 0.05 and abs(z[2][0]) < 0.01
        assert z[0][0] == pytest.approx(40.0 + 5.0 * 15.0, abs=0.1)  # along its lane at 15 m/s
    finally:
        traffic.close()


def test_the_demo_scene_runs_inside_sumo_from_the_cli(tmp_path):
    from tests.test_cli import run

    out = tmp_path / "run"
    r = run("simulate", "--strategy", "facilitator", "--duration", "4", "--traffic", "sumo",
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "pyarrow" not in r.stdout  # libsumo's import warning is not the user's output
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["traffic"]["model"] == "sumo"
    assert s["traffic"]["sumo"]["version"].startswith("SUMO 1.")
    assert s["collisions"] == 0 and s["traffic"]["sumo"]["collisions"] == 0
    # The NPCs moved as SUMO moved them: not standing still, and the log has them all.
    import pandas as pd

    log = pd.read_csv(out / "trajectories.csv")
    npc = log[log.role == "npc"]
    assert npc.vehicle_id.nunique() == 81 and npc.groupby("vehicle_id").s.agg(np.ptp).min() > 10
    bad = run("simulate", "--strategy", "passive", "--traffic", "sumo", "--npc", "replay",
              "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and "SUMO drives every NPC" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


def test_sumo_idm_and_the_project_idm_agree_behind_the_same_leader():
    # An independent check of the car-following core: one driver behind a leader whose
    # speed swings between 8 and 18 m/s (period 20 s) for 60 s, once in SUMO (its IDM,
    # lane changes off for the test) and once by the project's idm_acceleration on the
    # same leader, both from the same start. SUMO's IDM steps its own way (it integrates
    # in sub-steps); the speeds stay within 0.15 m/s of each other (0.06 measured).
    from platoonlc.traffic.eidm import idm_acceleration

    steps = int(60.0 / DT)
    t = np.arange(steps + 1) * DT
    v_lead = 13.0 + 5.0 * np.sin(2 * np.pi * t / 20.0)
    traffic, z = _traffic([0.0, 30.0], [0.0, 0.0], [13.0, 13.0], cav=[False, True], cf="IDM")
    try:
        libsumo.vehicle.setLaneChangeMode("v0", 0)
        v_sumo = []
        for k in range(steps):
            z = _step(traffic, z, cav_accel=[0.0, (v_lead[k + 1] - v_lead[k]) / DT])
            v_sumo.append(z[3][0])
    finally:
        traffic.close()
    p = EIDMParams(v0=20.0)
    s_f, v_f, s_l = 0.0, 13.0, 30.0
    v_own = []
    for k in range(steps):
        gap = s_l - s_f - 4.5
        a = float(idm_acceleration(v_f, v_lead[k], gap, p))
        s_f += DT * v_f
        v_f = max(v_f + DT * a, 0.0)
        s_l += DT * v_lead[k + 1]
        v_own.append(v_f)
    diff = np.abs(np.array(v_sumo) - np.array(v_own))
    assert np.ptp(v_own) > 5.0  # the follower did follow the swings
    assert diff.max() < 0.15, diff.max()


def test_a_run_exported_for_sumo_replays_in_sumo_as_it_ran(tmp_path):
    # Any run (here with the native drivers) becomes a .sumocfg; SUMO, headless, replays
    # it (the fcd-replay device) and writes its own floating-car data, which puts every
    # vehicle at every step where the run had it.
    import subprocess
    import xml.etree.ElementTree as ET

    import pandas as pd
    import sumo

    from platoonlc.models.road import Road
    from platoonlc.traffic.sumo import ROAD_MARGIN, SumoRoad
    from tests.test_cli import run

    out = tmp_path / "run"
    assert run("simulate", "--strategy", "facilitator", "--duration", "1.5", "--out",
               str(out)).returncode == 0
    cfg = tmp_path / "sumo" / "run.sumocfg"
    r = run("export", str(out), "--format", "sumo", "--out", str(cfg))
    assert r.returncode == 0 and "84 vehicles" in r.stdout, r.stderr
    done = subprocess.run([str(Path(sumo.SUMO_HOME) / "bin" / "sumo"), "-c", str(cfg)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    log = pd.read_csv(out / "trajectories.csv")
    summary = json.loads((out / "summary.json").read_text())
    road = Road(**summary["config"]["road"])
    x0 = ROAD_MARGIN - float((log.s - 0.5 * log.length).min())
    geo = SumoRoad((0.0, road.tl_offset), road.lane_width, road.curvature, x0, 1e3, 30.0)
    replayed = ET.parse(cfg.with_name("run.replayed.fcd.xml")).getroot()
    steps = replayed.findall("timestep")
    assert len(steps) == log.t.nunique()
    length = log.groupby("vehicle_id").length.first()
    worst = 0.0
    for ts in steps[1:]:
        t = float(ts.get("time"))
        now = log[np.isclose(log.t, t)].set_index("vehicle_id")
        vehicles = ts.findall("vehicle")
        assert len(vehicles) == len(now) == 84
        for v in vehicles:
            vid = int(v.get("id"))
            h = np.radians(90.0 - float(v.get("angle")))
            half = 0.5 * length[vid]
            s, e_y, _ = geo.frenet(float(v.get("x")) - half * np.cos(h),
                                   float(v.get("y")) - half * np.sin(h))
            worst = max(worst, abs(s - now.s[vid]), abs(e_y - now.e_y[vid]))
    assert worst < 0.05, worst  # SUMO writes positions to the centimetre
    bad = run("export", str(out), "--format", "sumo", "--out", str(tmp_path / "x.xml"))
    assert bad.returncode == 2 and ".sumocfg" in bad.stderr


def _cut_in(cut_in=True, npc_width=1.9, lc="LC2013", curvature=0.0):
    """A SUMO driver in the TL at 15 m/s; a CAV in the OL 12 m ahead of it at 15 m/s moves
    into the TL over 3 s (a minimum-jerk path) from t = 1 s. Returns the driver's
    acceleration [m/s^2] and the largest distance between SUMO's pose of the CAV and the
    CAV's (arc length, offset) [m], per step."""
    import math

    traffic, z = _traffic([0.0, 16.5], [3.8, 0.0], [15.0, 15.0], cav=[False, True],
                          width=[npc_width, 1.9], lc=lc, curvature=curvature)
    u = np.zeros((2, 2))
    acc, err = [], []
    try:
        for k in range(100):
            t = k * DT
            traffic.decide(t, z, u, np.zeros(2))
            tau = np.clip((t - 1.0) / 3.0, 0.0, 1.0) if cut_in else 0.0
            y_before = z[1][1]
            z[1][1] = 3.8 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
            z[2][1] = math.atan2(z[1][1] - y_before, DT * z[3][1])
            z[0][1] += DT * z[3][1] * math.cos(z[2][1]) / (1 - curvature * z[1][1])
            v_before = z[3][0]
            traffic.settle(t, z)
            acc.append((z[3][0] - v_before) / DT)
            x, y = libsumo.vehicle.getPosition("v1")
            h = math.radians(90.0 - libsumo.vehicle.getAngle("v1"))
            s, e_y, _ = traffic.road.frenet(x - 2.25 * math.cos(h), y - 2.25 * math.sin(h))
            err.append((abs(s - z[0][1]), abs(e_y - z[1][1])))
    finally:
        traffic.close()
    return np.array(acc), np.array(err)


def test_a_cav_cutting_in_makes_a_sumo_follower_brake():
    # Once SUMO has the CAV in the TL its driver brakes for it; without the cut-in it
    # drives on.
    quiet, cut = _cut_in(False)[0], _cut_in(True)[0]
    assert quiet.min() > -0.5
    # -1.78 m/s^2 at 2.5 s: SUMO maps the CAV into the TL once its centre crosses the line
    # (2.45 s); LC2013 has no sublanes, so the follower does not see it before.
    assert cut.min() < -1.5 and 2.45 <= np.argmin(cut) * DT <= 4.0


@pytest.mark.parametrize("curvature", [0.0, 1 / 500])
def test_under_sl2015_a_cav_halfway_into_the_lane_is_seen_there(curvature):
    # The CAV's centre crosses the lane line at 2.4 s. Behind it in the TL a truck 2.6 m
    # wide, whose body reaches 0.35 m further towards the OL than a car's: under SL2015
    # (sublanes) the CAV, driven through changeSublane, overlaps it from 2.1 s on and the
    # truck brakes then, 0.3 s before SUMO puts the CAV into its lane; under LC2013 it
    # brakes only once SUMO has. SUMO's pose of the CAV stays within 3 cm of the CAV's
    # (arc length within 3 cm on a curve: SUMO rounds the polygon's points to 1 cm).
    first_brake = {}
    for lc in ("LC2013", "SL2015"):
        acc, err = _cut_in(npc_width=2.6, lc=lc, curvature=curvature)
        first_brake[lc] = np.argmax(acc < -0.3) * DT
        if lc == "SL2015":
            assert err[:, 0].max() < 0.03 and err[:, 1].max() < 0.03
    assert first_brake["LC2013"] >= 2.45
    assert first_brake["SL2015"] <= 2.3


def test_the_built_in_scene_is_inserted_into_sumo_exactly():
    # Every one of the 84 vehicles of the dense built-in scene is where the scene puts it
    # (front bumper, lane), gaps of a few metres and all (SUMO's insertion checks off).
    from platoonlc.config import preset_config
    from platoonlc.scenarios.builtin import builtin_scene
    from platoonlc.simulation.simulator import Simulation

    cfg = preset_config("default")
    cfg = cfg.replace(traffic=dataclasses.replace(cfg.traffic, model="sumo"))
    sim = Simulation(builtin_scene(), "passive", cfg)
    try:
        road = sim.traffic.road
        assert len(libsumo.vehicle.getIDList()) == len(sim.veh) == 84
        for r, v in enumerate(sim.veh):
            x, y = libsumo.vehicle.getPosition(f"v{r}")
            s, e_y, _ = road.frenet(x - 0.5 * v.length, y)
            assert s == pytest.approx(v.s, abs=1e-6)
            assert e_y == pytest.approx(sim.z[1][r], abs=1e-6)
    finally:
        sim.traffic.close()


def test_a_sumo_driver_that_starts_faster_than_it_wants_to_go_slows_to_its_desired_speed():
    # A synthetic scene's driver may start above its v0 (SUMO refused such a vehicle when
    # v0 was its maxSpeed): it is inserted at its speed and settles at v0 (20 m/s), as a
    # driver starting below v0 does.
    traffic, z = _traffic([0.0, 0.0, 400.0], [0.0, 3.8, 0.0], [26.0, 14.0, 20.0],
                          cav=[False, False, True])
    try:
        assert z[3][0] == 26.0
        for _ in range(int(25.0 / DT)):
            z = _step(traffic, z)
        assert z[3][0] == pytest.approx(20.0, abs=0.3)
        assert z[3][1] == pytest.approx(20.0, abs=0.3)
    finally:
        traffic.close()


def test_a_benchmark_runs_inside_sumo_on_worker_processes(tmp_path):
    # Each worker process opens its own libsumo simulation per run (the path that failed
    # on every run until session 15: a driver starting above its v0 was refused, and the
    # worker could not send libsumo's error back).
    from tests.test_cli import run

    out = tmp_path / "bench"
    r = run("benchmark", "--source", "synthetic", "--count", "2", "--seed", "0",
            "--workers", "2", "--duration", "2", "--traffic", "sumo", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = json.loads((out / "summary.json").read_text())
    assert rows["scenes"] == 2 and not rows.get("errors")
    assert "traffic: sumo (EIDM + LC2013)" in (out / "summary.md").read_text()
