"""NGSIM traffic as recorded: replayed NPCs follow their tracks exactly, are released to
the traffic model as their track ends or (reactive) as a CAV comes within reach ahead of
them, and a closed-loop run over a replayed scene reports it."""

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonlc.config import preset_config
from platoonlc.errors import ConfigError
from platoonlc.models.vehicle import euler_step
from platoonlc.scenarios.recorded import RecordedTracks
from platoonlc.scenarios.scene import Scene, VehicleSpec
from platoonlc.simulation.simulator import simulate
from platoonlc.traffic.eidm import EIDMParams
from platoonlc.traffic.human import TrafficParams
from platoonlc.traffic.model import IdealisedTraffic, TrafficScene
from platoonlc.traffic.replay import ReplayTraffic

DT = 0.05
LW = 3.8
EXE = shutil.which("platoonlc") or str(Path(sys.executable).with_name("platoonlc"))


def _tracks(n_samples=26, dt=0.2, v=(15.0, 15.0), s0=(60.0, 0.0), end=None, lc=False):
    """Two NPC tracks at constant speed; the first changes from the TL (-3.8 m) into the OL
    over samples 5..15 if ``lc``; ``end``: samples each track has."""
    t = np.arange(n_samples) * dt
    s = np.array([s0[i] + v[i] * t for i in range(2)])
    y = np.full((2, n_samples), -LW)
    if lc:
        tau = np.clip((np.arange(n_samples) - 5) / 10.0, 0.0, 1.0)
        y[0] = -LW + LW * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    vv = np.array([np.full(n_samples, v[i]) for i in range(2)])
    if end is not None:
        for i, e in enumerate(end):
            s[i, e:] = y[i, e:] = vv[i, e:] = np.nan
    return RecordedTracks(dt=dt, ids=(11, 12), s=s, e_y=y, v=vv)


def _world(tracks, cav_s=30.0, cav_y=-LW, cav_v=15.0, npc="replay"):
    """Vehicles: the CAV (row 0) and the two NPCs of ``tracks`` (rows 1, 2)."""
    n = 3
    is_cav = np.array([True, False, False])
    sc = TrafficScene(length=np.full(n, 4.5), width=np.full(n, 1.9),
                      wheelbase=np.full(n, 2.7), is_cav=is_cav,
                      home=np.array([cav_y, -LW, -LW]), lanes=(0.0, -LW), lane_width=LW,
                      v_des=20.0)
    base = IdealisedTraffic(sc, EIDMParams(), 9.0, 0.05, 0.5, 0.0, np.random.default_rng(0))
    model = ReplayTraffic(base, sc, tracks, np.array([1, 2]), TrafficParams(npc=npc), DT)
    z = np.zeros((4, n))
    z[0] = [cav_s, tracks.s[0, 0], tracks.s[1, 0]]
    z[1] = [cav_y, tracks.e_y[0, 0], tracks.e_y[1, 0]]
    z[3] = [cav_v, tracks.v[0, 0], tracks.v[1, 0]]
    return model, z


def _drive(model, z, steps, cav_accel=0.0):
    u = np.zeros((2, z.shape[1]))
    states = []
    for k in range(steps):
        t = k * DT
        a, steer = model.decide(t, z, u, np.zeros(z.shape[1]))
        a[0], steer[0] = cav_accel, 0.0
        u = np.vstack([a, steer])
        z = euler_step(z, u, np.zeros(z.shape[1]), DT, np.full(3, 1.35), np.full(3, 1.35))
        z[3] = np.maximum(z[3], 0.0)
        model.settle(t + DT, z)
        states.append(z.copy())
    return np.array(states)


def test_replayed_npcs_are_where_their_tracks_say_at_every_step():
    tracks = _tracks(lc=True)
    model, z = _world(tracks, cav_s=200.0)
    states = _drive(model, z, 80)
    for k in range(80):
        s, y, v, on = tracks.at((k + 1) * DT)
        np.testing.assert_allclose(states[k, 0, 1:], s, atol=1e-9)
        np.testing.assert_allclose(states[k, 1, 1:], y, atol=1e-9)
        np.testing.assert_allclose(states[k, 3, 1:], v, atol=1e-9)
    # the lane change has a heading that follows the lateral motion, back to 0 after it
    heading = states[:, 2, 1]
    assert heading.max() > 0.05 and abs(heading[-1]) < 1e-9
    assert model.replayed()[1:].all() and not model.replayed()[0]


def test_a_vehicle_whose_track_ends_goes_on_by_the_model():
    tracks = _tracks(end=(10, 26))  # the first track ends after 1.8 s
    model, z = _world(tracks, cav_s=200.0)
    states = _drive(model, z, 80)
    rep = model.report(np.array([1, 11, 12]))["replay"]
    assert rep["released_track_ended"] == 1 and rep["replayed_to_the_end"] == 1
    assert rep["released"][0]["id"] == 11 and rep["released"][0]["t"] == pytest.approx(1.8)
    # it keeps moving on (EIDM, no leader: towards v_des 20 m/s) in its lane
    assert states[-1, 3, 1] > 15.0 and states[-1, 0, 1] > states[36, 0, 1]
    assert abs(states[-1, 1, 1] + LW) < 1e-6


@pytest.mark.parametrize("npc, released", [("replay", False), ("replay-reactive", True)])
def test_a_cav_ahead_within_reach_releases_a_reactive_npc_only(npc, released):
    # The CAV in the TL 20 m ahead of the second NPC (0 m) brakes; the NPC's track goes on
    # at 15 m/s: within reach at once (20 m - 4.5 m < 3 s x 15 m/s).
    tracks = _tracks()
    model, z = _world(tracks, cav_s=20.0, npc=npc)
    states = _drive(model, z, 100, cav_accel=-3.0)
    rep = model.report(np.array([1, 11, 12]))["replay"]
    assert (rep["released_reacted"] == 1) is released
    gap = states[:, 0, 0] - states[:, 0, 2] - 4.5
    if released:  # by EIDM it brakes behind the CAV
        assert states[-1, 3, 2] < 14.0 and gap.min() > 0
    else:  # as recorded it drives on at 15 m/s, into the braking CAV
        np.testing.assert_allclose(states[:, 3, 2], 15.0)
        assert gap.min() < 0


def test_the_driver_behind_one_that_reacted_reacts_too():
    # The CAV at 60 m brakes; NPC A (40 m) reacts to it and slows; NPC B (15 m) behind A
    # would drive on as recorded into A: it reacts to A, which drives by the model now.
    tracks = _tracks(s0=(40.0, 15.0))
    model, z = _world(tracks, cav_s=60.0, npc="replay-reactive")
    states = _drive(model, z, 120, cav_accel=-3.0)
    rep = model.report(np.array([1, 11, 12]))["replay"]
    assert rep["released_reacted"] == 1 and rep["released_behind_model"] == 1
    why = {r["id"]: r["why"] for r in rep["released"]}
    assert why == {11: "reacted to a CAV", 12: "behind a model-driven vehicle"}
    gap_ab = states[:, 0, 1] - states[:, 0, 2] - 4.5
    gap_a = states[:, 0, 0] - states[:, 0, 1] - 4.5
    assert gap_ab.min() > 0 and gap_a.min() > 0  # nobody runs into anybody


def _scene_with_tracks(duration=4.0):
    """The built-in-like scene: three CAVs in the OL, NPCs in the TL, with tracks at
    constant speed (one lane change towards the OL far ahead)."""
    veh = [VehicleSpec(id=i + 1, role="cav", cav_index=i + 1, lane="OL", s=100.0 - 10 * i,
                       v=15.0, length=4.47, width=1.8) for i in range(3)]
    npcs = [VehicleSpec(id=10 + k, role="npc", cav_index=None, lane="TL", s=40.0 + 25 * k,
                        v=15.0, length=4.5, width=1.9) for k in range(4)]
    n = int(round(duration / 0.2)) + 1
    t = np.arange(n) * 0.2
    s = np.array([[p.s + 15.0 * tk for tk in t] for p in npcs])
    rec = RecordedTracks(dt=0.2, ids=tuple(p.id for p in npcs), s=s,
                         e_y=np.full_like(s, -LW), v=np.full_like(s, 15.0))
    return Scene(id="replay-test", source="test", v_des=20.0, vehicles=tuple(veh + npcs),
                 target_side=-1, recorded=rec)


def test_a_closed_loop_run_replays_the_tracks_and_reports_it():
    sc = _scene_with_tracks()
    cfg = preset_config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=3.0),
                      traffic=dataclasses.replace(cfg.traffic, npc="replay"))
    res = simulate(sc, "facilitator", cfg)
    log = res.log
    for vid, row in zip(sc.recorded.ids, sc.recorded.s, strict=True):
        g = log[log["vehicle_id"] == vid].set_index("t")["s"]
        for k in range(1, 15):  # the samples of the first 2.8 s
            assert g.loc[round(k * 0.2, 6)] == pytest.approx(row[k], abs=1e-6)
    rep = res.summary.traffic.replay
    assert rep["mode"] == "replay" and rep["tracks"] == 4
    assert json.loads(json.dumps(res.summary.to_dict()))["traffic"]["replay"]["tracks"] == 4


def test_replay_needs_a_scene_with_tracks_and_no_braking_faults():
    sc = _scene_with_tracks()
    cfg = preset_config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=0.1),
                      traffic=dataclasses.replace(cfg.traffic, npc="replay"))
    with pytest.raises(ConfigError, match="has none"):
        simulate(dataclasses.replace(sc, recorded=None), "passive", cfg)
    with pytest.raises(ConfigError, match="hard-braking"):
        simulate(sc, "passive", cfg.replace(
            faults=dataclasses.replace(cfg.faults, hard_brake_events=1)))
    with pytest.raises(ConfigError, match="traffic.npc must be one of"):
        TrafficParams(npc="log")


@pytest.mark.parametrize("args, needle", [
    (["simulate", "--strategy", "passive", "--npc", "replay", "--out", "OUT"],
     "scene builtin-dense has none"),
    (["scenes", "--source", "synthetic", "--count", "2", "--recorded", "--out", "OUT.jsonl"],
     "use --source ngsim"),
    (["scenes", "--source", "synthetic", "--count", "2", "--duration", "5", "--out",
      "OUT.jsonl"], "--duration is for --recorded"),
    (["benchmark", "--source", "synthetic", "--count", "1", "--npc", "replay", "--out", "OUT"],
     "use --source ngsim"),
    (["benchmark", "--source", "synthetic", "--count", "1", "--npc", "replay", "--faults",
      "default", "--out", "OUT"], "fault campaigns drive NPCs"),
])
def test_replay_options_refuse_what_they_cannot_do(tmp_path, args, needle):
    args = [str(tmp_path / a) if a.startswith("OUT") else a for a in args]
    r = subprocess.run([EXE, *args], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_scene_file_with_tracks_runs_with_npc_replay(tmp_path):
    path = tmp_path / "scenes.jsonl"
    path.write_text(json.dumps(_scene_with_tracks().to_dict()) + "\n")
    out = tmp_path / "run"
    r = subprocess.run([EXE, "simulate", "--strategy", "passive", "--scene", f"{path}:0",
                        "--npc", "replay-reactive", "--duration", "2", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["traffic"]["replay"]["mode"] == "replay-reactive"
    assert summary["config"]["traffic"]["npc"] == "replay-reactive"
    log = pd.read_csv(out / "trajectories.csv")
    assert set(log["vehicle_id"]) >= set(_scene_with_tracks().recorded.ids)


DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim-i80-cam6" / \
    "i80-0400-0415-camera6.csv"


@pytest.mark.skipif(not DATA.is_file(), reason=f"the shared I-80 data is not at {DATA}")
def test_a_benchmark_of_replayed_i80_scenes_reports_the_replay(tmp_path):
    out = tmp_path / "bench"
    r = subprocess.run([EXE, "benchmark", "--source", "ngsim", "--data", str(DATA), "--count",
                        "1", "--seed", "0", "--npc", "replay-reactive", "--duration", "3",
                        "--strategies", "passive", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    md = (out / "summary.md").read_text()
    assert "NPCs: replay-reactive" in md and "| replayed tracks |" in md
    df = pd.read_csv(out / "results.csv")
    rep = json.loads(df["traffic_replay"].iloc[0])
    scene = json.loads((out / "scenes.jsonl").read_text().splitlines()[0])
    assert rep["tracks"] == len(scene["recorded"]["ids"]) > 0
    assert rep["mode"] == "replay-reactive"
