"""Scenes: the built-in one, JSON round trip, validation."""

import json

import pytest

from platoonlc.errors import SceneError
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.scenarios.scene import Scene, load_scene


def test_builtin_scene_is_dense_and_too_short_for_three_at_once():
    sc = builtin_scene()
    cavs = sc.cavs
    assert [c.cav_index for c in cavs] == [1, 2, 3]
    tl = sorted(v.s for v in sc.vehicles if v.lane == "TL")
    gaps = [b - a for a, b in zip(tl, tl[1:], strict=False)]
    d_safe = 2.0 + 4.47
    span = cavs[0].s - cavs[-1].s
    assert max(gaps) >= 2 * d_safe  # one CAV fits
    assert max(gaps) < span + 2 * d_safe  # three at once do not


def test_json_round_trip(tmp_path):
    sc = builtin_scene()
    p = tmp_path / "scenes.jsonl"
    p.write_text(json.dumps(sc.to_dict()) + "\n" + json.dumps(sc.to_dict()) + "\n")
    again = load_scene(f"{p}:1")
    assert again == sc


@pytest.mark.parametrize("mutate,needle", [
    (lambda d: d.pop("v_des"), "v_des"),
    (lambda d: d["vehicles"][0].update(lane="XL"), "lane"),
    (lambda d: d["vehicles"][0].update(s="abc"), r"vehicles\[0\].s must be a number"),
    (lambda d: d["vehicles"][1].update(s=d["vehicles"][0]["s"]), "overlap|increase"),
    (lambda d: d.update(frame=float("inf")), "frame must be an integer, got inf"),
    (lambda d: d.update(draws=-1), "draws must be >= 0"),
    (lambda d: d.update(v_des=1e-9), r"v_des must be in 1\.\.70 m/s"),
    (lambda d: d["vehicles"][0].update(width=12.0), "12 m wide"),
    (lambda d: d["vehicles"][0].update(v=1e6), "bad s or v"),
    (lambda d: d.update(vehicles="many"), "vehicles must be a list of objects"),
    (lambda d: d["vehicles"].extend(
        {"id": 900 + k, "role": "cav", "cav_index": 4 + k, "lane": "OL",
         "s": -100.0 - 10 * k, "v": 10.0, "length": 4.47, "width": 2.0} for k in range(4)),
     "7 CAVs; a platoon has 2..6"),
    (lambda d: next(v for v in d["vehicles"] if v["cav_index"] == 2).update(cav_index=None),
     r"cav_index must be 1\.\.n, got \[0, 1, 3\]"),
])
def test_bad_scenes(tmp_path, mutate, needle):
    d = builtin_scene().to_dict()
    mutate(d)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    with pytest.raises(SceneError, match=needle):
        load_scene(str(p))


def test_target_side_round_trips_and_is_checked(tmp_path):
    import dataclasses

    right = dataclasses.replace(builtin_scene(), target_side=-1)
    assert Scene.from_dict(right.to_dict()) == right
    old = builtin_scene().to_dict()
    del old["target_side"]  # a scene file written before the side was a field: left
    assert Scene.from_dict(old).target_side == 1
    with pytest.raises(SceneError, match="target_side"):
        Scene.from_dict({**old, "target_side": 0})


def test_index_out_of_range(tmp_path):
    p = tmp_path / "s.jsonl"
    p.write_text(json.dumps(builtin_scene().to_dict()) + "\n")
    with pytest.raises(SceneError, match="no index 3"):
        load_scene(f"{p}:3")
    assert isinstance(builtin_scene(), Scene)


def _write(tmp_path, data) -> str:
    p = tmp_path / "scene.json"
    p.write_text(json.dumps(data))
    return str(p)


def test_malformed_scene_files_are_scene_errors(tmp_path):
    good = builtin_scene().to_dict()
    raw = tmp_path / "raw.json"
    raw.write_bytes(b'{"id": "\xff\xfe"}')
    with pytest.raises(SceneError, match="not UTF-8"):
        load_scene(str(raw))
    raw.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(SceneError, match="nested too deeply"):
        load_scene(str(raw))
    lines = tmp_path / "s.jsonl"
    lines.write_text(json.dumps(good) + "\n")
    with pytest.raises(SceneError):  # a superscript digit is no index
        load_scene(f"{lines}:\u00b2")
    dup = json.loads(json.dumps(good))
    dup["vehicles"][5]["id"] = dup["vehicles"][4]["id"]
    with pytest.raises(SceneError, match="vehicle ids repeat"):
        load_scene(_write(tmp_path, dup))
    frac = json.loads(json.dumps(good))
    frac["vehicles"][4]["id"] = 7.9
    with pytest.raises(SceneError, match="vehicle id must be an integer"):
        load_scene(_write(tmp_path, frac))
    frac["vehicles"][4]["id"] = 4321.0  # an integral float is an integer
    assert load_scene(_write(tmp_path, frac)).vehicles[4].id == 4321


def test_a_scene_of_a_jsonl_file_by_index_or_id_and_a_clear_line_without_either(tmp_path):
    import dataclasses

    a = builtin_scene()
    b = dataclasses.replace(a, id="other-scene")
    p = tmp_path / "scenes.jsonl"
    p.write_text(json.dumps(a.to_dict()) + "\n" + json.dumps(b.to_dict()) + "\n")
    assert load_scene(f"{p}:1") == b
    assert load_scene(f"{p}:other-scene") == b  # the id a benchmark's run names
    with pytest.raises(SceneError, match="holds 2 scenes: name one"):
        load_scene(str(p))
    with pytest.raises(SceneError, match="no scene with id 'nope'"):
        load_scene(f"{p}:nope")
    one = tmp_path / "one.jsonl"
    one.write_text(json.dumps(a.to_dict()) + "\n")
    assert load_scene(str(one)) == a
