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
    (lambda d: d["vehicles"][0].update(s="abc"), "bad value"),
    (lambda d: d["vehicles"][1].update(s=d["vehicles"][0]["s"]), "overlap|increase"),
])
def test_bad_scenes(tmp_path, mutate, needle):
    d = builtin_scene().to_dict()
    mutate(d)
    p = tmp_path / "s.json"
    p.write_text(json.dumps(d))
    with pytest.raises(SceneError, match=needle):
        load_scene(str(p))


def test_index_out_of_range(tmp_path):
    p = tmp_path / "s.jsonl"
    p.write_text(json.dumps(builtin_scene().to_dict()) + "\n")
    with pytest.raises(SceneError, match="no index 3"):
        load_scene(f"{p}:3")
    assert isinstance(builtin_scene(), Scene)
