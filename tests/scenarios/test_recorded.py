"""Recorded NGSIM tracks of a scene's NPCs: read from the data, the lateral position from
Local_X or reconstructed from Lane_ID, stored in and read back from a scene file."""

import json
from pathlib import Path

import numpy as np
import pytest

from platoonlc.errors import SceneError
from platoonlc.scenarios.ngsim import FRAME_S, read_ngsim
from platoonlc.scenarios.recorded import (
    LC_RECONSTRUCTED_S,
    RecordedTracks,
    lane_centres,
    recorded_tracks,
)
from platoonlc.scenarios.scene import Scene, VehicleSpec

FT = 0.3048
HEADER = ("Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,"
          "v_Length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,"
          "Time_Headway")
LANE_WIDTH = 3.8
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim-i80-cam6" / \
    "i80-0400-0415-camera6.csv"


def _write(path: Path, rows) -> Path:
    """rows: (vehicle, frame, local_x [ft], local_y [ft], v [ft/s], lane)."""
    lines = [HEADER] + [f"{v},{f},0,0,{x},{y},0,0,15,6,2,{sp},0,{lane},0,0,0,0"
                        for v, f, x, y, sp, lane in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _data(tmp_path: Path, lateral: bool, frames: int = 60):
    """Vehicle 1 drives in lane 2 at 50 ft/s; vehicle 2 beside it in lane 3 moves into lane 2
    (its Lane_ID changes at frame 130); vehicle 3 in lane 3 stays. Local_X: lane centres at
    18 and 30 ft (or 0 everywhere)."""
    rows = []
    for k in range(frames):
        f = 100 + k
        x2 = 30.0 - 12.0 * min(max((k - 10) / 30.0, 0.0), 1.0)  # 3 s lane change
        rows.append((1, f, 18.0 if lateral else 0, 500.0 + 5.0 * k, 50.0, 2))
        rows.append((2, f, x2 if lateral else 0, 450.0 + 5.0 * k, 50.0,
                     3 if (x2 > 24.0 if lateral else k < 30) else 2))
        rows.append((3, f, 30.0 if lateral else 0, 400.0 + 5.0 * k, 50.0, 3))
    return read_ngsim(_write(tmp_path / "d.csv", rows))


def _scene(traj) -> Scene:
    first = traj.table[traj.table["frame"] == 100].set_index("vehicle")
    vehicles = [VehicleSpec(id=1, role="cav", cav_index=1, lane="OL",
                            s=round(float(first.loc[1, "s"]), 3), v=15.24, length=4.57,
                            width=1.83)]
    for vid in (2, 3):
        vehicles.append(VehicleSpec(id=vid, role="npc", cav_index=None, lane="TL",
                                    s=round(float(first.loc[vid, "s"]), 3), v=15.24,
                                    length=4.57, width=1.83))
    vehicles.append(VehicleSpec(id=9, role="cav", cav_index=2, lane="OL", s=130.0, v=15.24,
                                length=4.57, width=1.83))
    vehicles.append(VehicleSpec(id=8, role="cav", cav_index=3, lane="OL", s=120.0, v=15.24,
                                length=4.57, width=1.83))
    # OL = lane 2, TL = lane 3: the TL is right of the OL (target side -1)
    return Scene(id="f100-l2-l3", source="test", v_des=15.24, vehicles=tuple(vehicles),
                 frame=100, lanes={"original": 2, "target": 3}, target_side=-1)


def test_tracks_follow_the_data_at_their_samples(tmp_path):
    traj = _data(tmp_path, lateral=True)
    sc = _scene(traj)
    rec = recorded_tracks(traj, sc, 5.0, LANE_WIDTH)
    assert rec.ids == (2, 3) and rec.dt == pytest.approx(2 * FRAME_S)
    assert rec.s.shape == (2, 26)
    t = traj.table
    for r, vid in enumerate(rec.ids):
        data = t[t["vehicle"] == vid].sort_values("frame")["s"].to_numpy()
        np.testing.assert_allclose(rec.s[r, 1:], np.round(data[2:51:2], 2), atol=0.006)
    # vehicle 2 starts at the TL centre (-3.8 m) and ends at the OL centre (0), smoothly
    y = rec.e_y[0]
    assert y[0] == pytest.approx(-LANE_WIDTH) and y[-1] == pytest.approx(0.0, abs=0.01)
    assert np.all(np.diff(y) >= -1e-9)
    # vehicle 3 keeps the TL centre
    np.testing.assert_allclose(rec.e_y[1], -LANE_WIDTH, atol=0.01)


def test_without_local_x_a_lane_change_is_reconstructed_around_the_lane_switch(tmp_path):
    traj = _data(tmp_path, lateral=False)
    assert lane_centres(traj) == {}
    rec = recorded_tracks(traj, _scene(traj), 5.0, LANE_WIDTH)
    y = rec.e_y[0]
    t = np.arange(y.size) * rec.dt
    switch = 3.0  # Lane_ID changes at frame 130
    # the centre crosses the lane line at the switch, on a path of LC_RECONSTRUCTED_S
    assert np.interp(switch, t, y) == pytest.approx(-0.5 * LANE_WIDTH, abs=0.02)
    moving = t[(y > -LANE_WIDTH + 0.01) & (y < -0.01)]
    assert moving.min() >= switch - 0.5 * LC_RECONSTRUCTED_S - rec.dt
    assert moving.max() <= switch + 0.5 * LC_RECONSTRUCTED_S + rec.dt
    assert np.all(np.diff(y) >= -1e-9)


def test_a_track_ends_where_the_data_leaves_off(tmp_path):
    traj = _data(tmp_path, lateral=True, frames=30)
    rec = recorded_tracks(traj, _scene(traj), 5.0, LANE_WIDTH)
    assert rec.ends() == pytest.approx([2.8, 2.8])
    s, _, _, on = rec.at(4.0)
    assert not on.any() and np.isnan(s).all()
    s, y, v, on = rec.at(1.3)  # between samples: the Hermite curve through them
    assert on.all() and np.all(np.isfinite(y))
    assert rec.s[0, 6] < s[0] < rec.s[0, 7]


def test_a_scene_keeps_its_tracks_through_a_file(tmp_path):
    traj = _data(tmp_path, lateral=True)
    sc = _scene(traj)
    sc = sc.with_recorded(recorded_tracks(traj, sc, 5.0, LANE_WIDTH))
    back = Scene.from_dict(json.loads(json.dumps(sc.to_dict())))
    np.testing.assert_array_equal(back.recorded.s, sc.recorded.s)
    np.testing.assert_array_equal(back.recorded.e_y, sc.recorded.e_y)
    assert back.recorded.ids == sc.recorded.ids
    # a scene without tracks writes none
    assert "recorded" not in _scene(traj).to_dict()


@pytest.mark.parametrize("change, message", [
    (lambda d: d["recorded"].update(ids=[2, 7]), "recorded.ids must be its NPCs' ids"),
    (lambda d: d["recorded"]["s"][0].__setitem__(0, None), "every track starts"),
    (lambda d: d["recorded"].update(dt=0), "recorded.dt must be > 0"),
    (lambda d: d["recorded"]["v"][1].__setitem__(3, -1.0), "negative speed"),
    (lambda d: d["recorded"].pop("e_y"), "missing field 'e_y'"),
])
def test_bad_tracks_in_a_scene_file_are_named(tmp_path, change, message):
    traj = _data(tmp_path, lateral=True)
    sc = _scene(traj)
    d = sc.with_recorded(recorded_tracks(traj, sc, 5.0, LANE_WIDTH)).to_dict()
    change(d)
    with pytest.raises(SceneError, match=message):
        Scene.from_dict(d)


def test_a_track_that_resumes_is_refused():
    s = np.array([[1.0, 2.0, np.nan, 4.0]])
    with pytest.raises(SceneError, match="resumes"):
        RecordedTracks(dt=0.2, ids=(1,), s=s, e_y=0 * s, v=1 + 0 * s)


@pytest.mark.skipif(not DATA.is_file(), reason=f"the shared I-80 data is not at {DATA}")
def test_i80_scenes_carry_their_npcs_tracks():
    import warnings

    from platoonlc.scenarios.extract import extract_scenes

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traj = read_ngsim(DATA)
    scenes, _ = extract_scenes(traj, 20, np.random.default_rng(0))
    lanes = 0
    for sc in scenes:
        rec = recorded_tracks(traj, sc, 25.0, LANE_WIDTH)
        npcs = [v for v in sc.vehicles if v.role == "npc"]
        np.testing.assert_allclose(rec.s[:, 0], [v.s for v in npcs])
        np.testing.assert_allclose(rec.v[:, 0], [v.v for v in npcs], atol=0.006)
        # 10 frames a second, a track at most the 25 s asked for
        assert rec.s.shape[1] == 126 and np.all(rec.ends() <= 25.0)
        y = np.where(np.isfinite(rec.e_y), rec.e_y, rec.e_y[:, :1])
        lanes += int(np.sum(np.max(np.abs(y - y[:, :1]), axis=1) > 0.5 * LANE_WIDTH))
    assert lanes >= 1  # the camera-6 file has lane changes (76 in 5 vehicle-hours)
