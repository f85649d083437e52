"""The synthetic generator: reproducible, the scene rule's invariants, calibration."""

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from platoonlc.scenarios.extract import extract_scenes
from platoonlc.scenarios.ngsim import read_ngsim
from platoonlc.scenarios.synthetic import (
    AHEAD,
    BEHIND,
    I80_CAM6,
    LEVELS,
    MIN_GAP,
    calibrate,
    synthetic_scenes,
)

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim-i80-cam6" / \
    "i80-0400-0415-camera6.csv"


def test_same_seed_same_scenes_other_seed_other_scenes():
    a = [s.to_dict() for s in synthetic_scenes(5, seed=11)]
    b = [s.to_dict() for s in synthetic_scenes(5, seed=11)]
    c = [s.to_dict() for s in synthetic_scenes(5, seed=12)]
    assert a == b and a != c


def test_scene_invariants():
    for sc in synthetic_scenes(30, seed=0):
        cavs = sc.cavs
        assert [c.cav_index for c in cavs] == [1, 2, 3]
        gaps = [a.s - b.s - 0.5 * (a.length + b.length) for a, b in zip(cavs, cavs[1:],
                                                                          strict=False)]
        assert max(gaps) < 9.0
        assert sc.v_des == pytest.approx(max(v.v for v in sc.vehicles), abs=1e-3)
        for lane in ("OL", "TL"):
            vs = sorted((v for v in sc.vehicles if v.lane == lane), key=lambda v: v.s)
            bumper = [b.s - a.s - 0.5 * (a.length + b.length) for a, b in zip(vs, vs[1:],
                                                                               strict=False)]
            assert min(bumper) >= MIN_GAP - 5e-3  # positions and lengths are rounded to mm
            # Traffic surrounds the platoon: queues reach AHEAD ahead and BEHIND behind.
            assert vs[-1].s - cavs[0].s >= AHEAD - 1e-3 or lane == "TL"
            assert vs[-1].s - cavs[0].s >= AHEAD - 60.0
            assert cavs[-1].s - vs[0].s >= BEHIND - 60.0
        assert all(v.v >= 0 for v in sc.vehicles)


def test_platoons_come_with_slow_traffic_as_in_the_data():
    """The rule keeps tight platoons, which live in slow traffic: the platoon's lane is
    slower than an unconditioned draw of a lane's mean speed."""
    cav_speed = np.median([np.mean([c.v for c in sc.cavs]) for sc in synthetic_scenes(100, 1)])
    assert cav_speed < np.interp(0.5, LEVELS, I80_CAM6.lane_speed_q)


@pytest.mark.skipif(not DATA.exists(), reason=f"shared I-80 data not found at {DATA}")
def test_embedded_model_is_the_calibration_of_the_shared_file():
    fitted = calibrate(read_ngsim(DATA))
    for key, value in asdict(I80_CAM6).items():
        if key == "source":
            continue
        np.testing.assert_allclose(getattr(fitted, key), value, atol=2e-3, err_msg=key)


def lane_quartiles(scenes):
    out = {}
    for lane in ("OL", "TL"):
        v, gap = [], []
        for sc in scenes:
            vs = sorted((x for x in sc.vehicles if x.lane == lane), key=lambda x: x.s)
            v += [x.v for x in vs]
            gap += [b.s - a.s - 0.5 * (a.length + b.length) for a, b in zip(vs, vs[1:],
                                                                            strict=False)]
        out[f"{lane} speed"] = np.quantile(v, [0.25, 0.5, 0.75])
        out[f"{lane} gap"] = np.quantile(gap, [0.25, 0.5, 0.75])
    return out


@pytest.mark.skipif(not DATA.exists(), reason=f"shared I-80 data not found at {DATA}")
def test_synthetic_scenes_match_scenes_drawn_from_the_data():
    """Per-lane speed and gap quartiles of synthetic scenes against scenes drawn from the
    shared file by the same rule: within 30 % plus 0.5 (m/s or m), the slack for the slow
    low tail of the synthetic OL (docs/scenes.md has the full comparison)."""
    ngsim, _ = extract_scenes(read_ngsim(DATA), 150, np.random.default_rng(5))
    data, synth = lane_quartiles(ngsim), lane_quartiles(synthetic_scenes(150, seed=5))
    for key in data:
        np.testing.assert_allclose(synth[key], data[key], rtol=0.3, atol=0.5, err_msg=key)


def test_sides_mirror_the_same_traffic():
    from platoonlc.scenarios.synthetic import synthetic_scenes

    both = synthetic_scenes(12, 5)
    left = synthetic_scenes(12, 5, sides="left")
    right = synthetic_scenes(12, 5, sides="right")
    assert {s.target_side for s in both} == {1, -1}
    assert {s.target_side for s in left} == {1} and {s.target_side for s in right} == {-1}
    for a, b in zip(both, left, strict=True):
        assert a.vehicles == b.vehicles  # only the side differs
