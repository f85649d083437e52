"""The paper's scene rule: invariants on a fixture and on the shared I-80 file."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from platoonlc.errors import DataError
from platoonlc.scenarios.extract import ExtractionRule, extract_scenes
from platoonlc.scenarios.ngsim import Trajectories, read_ngsim

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim-i80-cam6" / \
    "i80-0400-0415-camera6.csv"


def fixture_traj(frames=40) -> Trajectories:
    """Two lanes; lane 2 holds a tight trio (gaps 3 and 4 m) between looser traffic."""
    rows = []
    for f in range(frames):
        shift = 0.5 * f
        lane2 = [0.0, 20.0, 27.5, 36.0, 60.0]  # centres; length 4.5 -> gaps 15.5, 3, 4, 19.5
        lane3 = [5.0, 30.0, 55.0]
        for k, s in enumerate(lane2):
            rows.append((100 + k, f, 2, s + shift, 5.0 + k, 4.5, 1.9))
        for k, s in enumerate(lane3):
            rows.append((200 + k, f, 3, s + shift, 6.0 + k, 4.5, 1.9))
    table = pd.DataFrame(rows, columns=["vehicle", "frame", "lane", "s", "v", "length", "width"])
    table = table.sort_values(["frame", "lane", "s"]).reset_index(drop=True)
    return Trajectories(path=Path("fixture.csv"), layout="site_csv", location=None, table=table)


def check_rule(scene, traj: Trajectories, max_gap: float):
    t = traj.table[traj.table.frame == scene.frame]
    ol, tl = scene.lanes["original"], scene.lanes["target"]
    assert abs(ol - tl) == 1
    assert {v.id for v in scene.vehicles} == set(t[t.lane.isin([ol, tl])].vehicle)
    cavs = scene.cavs
    assert [c.cav_index for c in cavs] == [1, 2, 3]
    assert all(c.lane == "OL" for c in cavs)
    assert all(a.s > b.s for a, b in zip(cavs, cavs[1:], strict=False))  # 1 = front-most
    gaps = [a.s - b.s - 0.5 * (a.length + b.length) for a, b in zip(cavs, cavs[1:],
                                                                      strict=False)]
    assert max(gaps) < max_gap
    ol_ids = list(t[t.lane == ol].sort_values("s").vehicle)
    pos = sorted(ol_ids.index(c.id) for c in cavs)
    assert pos == list(range(pos[0], pos[0] + 3))  # consecutive in their lane
    assert scene.v_des == pytest.approx(max(v.v for v in scene.vehicles), abs=1e-3)
    for v in scene.vehicles:
        assert v.lane == ("OL" if t[t.vehicle == v.id].lane.iloc[0] == ol else "TL")


def test_rule_on_a_fixture():
    traj = fixture_traj()
    scenes, draws = extract_scenes(traj, 5, np.random.default_rng(3))
    assert len(scenes) == 5 and draws >= 5
    for sc in scenes:
        check_rule(sc, traj, 9.0)
        assert sc.lanes == {"original": 2, "target": 3}
        assert sc.target_side == -1  # NGSIM lanes count from the left: lane 3 is right of 2
        assert [c.id for c in sc.cavs] == [103, 102, 101]


def test_distinct_platoons_on_request():
    from platoonlc.scenarios.extract import platoon_of

    # the fixture holds one tight trio: every scene has the same platoon ...
    scenes, _ = extract_scenes(fixture_traj(), 3, np.random.default_rng(3))
    assert {platoon_of(sc) for sc in scenes} == {(103, 102, 101)}
    # ... so a second scene with other CAVs cannot be found
    with pytest.raises(DataError, match="only 1 of 2 scenes qualified"):
        extract_scenes(fixture_traj(), 2, np.random.default_rng(3),
                       ExtractionRule(distinct_platoons=True, max_draws=200))


def test_same_seed_same_scenes_and_draws_are_reported():
    a, da = extract_scenes(fixture_traj(), 4, np.random.default_rng(7))
    b, db = extract_scenes(fixture_traj(), 4, np.random.default_rng(7))
    assert da == db and [s.to_dict() for s in a] == [s.to_dict() for s in b]
    assert sum(s.draws for s in a) == da


def test_a_threshold_nobody_meets_is_reported_after_bounded_draws():
    with pytest.raises(DataError, match=r"only 0 of 2 scenes qualified in \d+ draws"):
        extract_scenes(fixture_traj(), 2, np.random.default_rng(0),
                       ExtractionRule(max_gap=2.0, max_draws=50))


@pytest.mark.skipif(not DATA.exists(), reason=f"shared I-80 data not found at {DATA}")
def test_rule_on_the_shared_i80_file():
    traj = read_ngsim(DATA)
    scenes, draws = extract_scenes(traj, 25, np.random.default_rng(0))
    assert len({s.id for s in scenes}) == 25
    for sc in scenes:
        check_rule(sc, traj, 9.0)
        assert sc.lanes["original"] in range(1, 6) and sc.lanes["target"] in range(1, 6)
    assert draws == sum(s.draws for s in scenes)
    from platoonlc.scenarios.extract import platoon_of

    distinct, _ = extract_scenes(traj, 25, np.random.default_rng(0),
                                 ExtractionRule(distinct_platoons=True))
    assert len({platoon_of(s) for s in distinct}) == 25 > len({platoon_of(s) for s in scenes})
