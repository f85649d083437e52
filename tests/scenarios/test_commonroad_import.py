"""A CommonRoad highway scenario as a scene: built with commonroad-io, read back as a
platoon in the OL, NPCs in the two lanes, the TL where the goal says; and the export of a
run reads back as the scene it started from."""

import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("commonroad", reason="commonroad-io is not installed (make test "
                    "installs it)")

from platoonlc.errors import SceneError  # noqa: E402
from platoonlc.scenarios.scene import load_scene  # noqa: E402
from tests.test_cli import EXE  # noqa: E402

LW = 3.8


def _scenario(path: Path, curved: bool = False, problems: int = 3) -> Path:
    from commonroad.common.common_lanelet import LaneletType, LineMarking
    from commonroad.common.common_scenario import ScenarioID
    from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
    from commonroad.common.util import FileFormat, Interval
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.scenario import Scenario
    from commonroad.scenario.state import CustomState, InitialState
    try:
        from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape

        def rect(length, width):
            return RectObstacleShape(width=width, length=length)
    except ImportError:
        from commonroad.geometry.shape import Rectangle as rect

    x = np.linspace(0.0, 400.0, 81)
    # curved: bending away beyond x = 250 m, ahead of everyone
    bend = np.where(x > 250.0, 0.001 * (x - 250.0) ** 2, 0.0) if curved else 0.0 * x

    def lane(i, centre, **adj):
        line = {k: np.column_stack([x, centre + d + bend]) for k, d in
                (("left", LW / 2), ("center", 0.0), ("right", -LW / 2))}
        return Lanelet(left_vertices=line["left"], center_vertices=line["center"],
                       right_vertices=line["right"], lanelet_id=i,
                       line_marking_left_vertices=LineMarking.DASHED,
                       line_marking_right_vertices=LineMarking.SOLID,
                       lanelet_type={LaneletType.HIGHWAY}, **adj)
    # lanelet 10 at y = 0 (the platoon's), 11 to its left at y = 3.8, 12 further left
    net = LaneletNetwork.create_from_lanelet_list([
        lane(10, 0.0, adjacent_left=11, adjacent_left_same_direction=True),
        lane(11, LW, adjacent_right=10, adjacent_right_same_direction=True, adjacent_left=12,
             adjacent_left_same_direction=True),
        lane(12, 2 * LW, adjacent_right=11, adjacent_right_same_direction=True)])
    sc = Scenario(dt=0.1, scenario_id=ScenarioID(map_name="test"))
    sc.add_objects(net)

    def state(cls, px, py, v):
        st = cls(time_step=0, position=np.array([px, py]), orientation=0.0, velocity=v)
        if cls is InitialState:
            st.acceleration, st.yaw_rate, st.slip_angle = 0.0, 0.0, 0.0
        return st
    # NPCs: two in lanelet 10 (ahead, behind), two in 11, one in 12 (not in the scene)
    for oid, (px, py, v) in enumerate([(180.0, 0.0, 12.0), (60.0, 0.0, 13.0),
                                       (150.0, LW, 14.0), (100.0, LW, 15.0),
                                       (120.0, 2 * LW, 16.0)], start=100):
        sc.add_objects(DynamicObstacle(oid, ObstacleType.CAR, rect(4.6, 1.9),
                                       state(InitialState, px, py, v)))
    pps = PlanningProblemSet()
    for k in range(problems):
        goal = GoalRegion([CustomState(time_step=Interval(0, 200),
                                       position=net.find_lanelet_by_id(11).polygon)],
                          lanelets_of_goal_position={0: [11]})
        pps.add_planning_problem(PlanningProblem(1 + k, state(InitialState, 140.0 - 10 * k,
                                                              0.0, 13.0), goal))
    CommonRoadFileWriter(sc, pps, author="t", affiliation="t", source="t", tags=set(),
                         file_format=FileFormat.XML).write_to_file(
        str(path), OverwriteExistingFile.ALWAYS)
    return path


def test_a_commonroad_highway_scenario_is_a_scene(tmp_path):
    sc = load_scene(str(_scenario(tmp_path / "hw.xml")))
    cavs = sc.cavs
    assert [c.s for c in cavs] == [140.0, 130.0, 120.0] and [c.cav_index for c in cavs] == \
        [1, 2, 3]
    assert all(c.lane == "OL" for c in cavs)
    npcs = sorted((v for v in sc.vehicles if v.role == "npc"), key=lambda v: v.id)
    assert [(v.id, v.lane, v.s, v.v) for v in npcs] == [
        (100, "OL", 180.0, 12.0), (101, "OL", 60.0, 13.0), (102, "TL", 150.0, 14.0),
        (103, "TL", 100.0, 15.0)]  # 104 is in lanelet 12, off the scene's two lanes
    assert npcs[0].length == pytest.approx(4.6) and sc.target_side == 1  # the TL is left
    assert sc.v_des == 15.0 and sc.lanes == {"original": 10, "target": 11}


def test_a_curved_or_unplatooned_scenario_is_refused_in_one_line(tmp_path):
    with pytest.raises(SceneError, match="bends .* off its chord"):
        load_scene(str(_scenario(tmp_path / "curved.xml", curved=True)))
    with pytest.raises(SceneError, match="1 planning problems; a platoon is 2..6"):
        load_scene(str(_scenario(tmp_path / "one.xml", problems=1)))
    bad = tmp_path / "bad.xml"
    bad.write_text("<commonRoad><nonsense/>")
    r = subprocess.run([EXE, "simulate", "--strategy", "passive", "--scene", str(bad), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "not a CommonRoad scenario" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_a_commonroad_scene_runs_and_an_export_reads_back_as_its_scene(tmp_path):
    path = _scenario(tmp_path / "hw.xml")
    out = tmp_path / "run"
    r = subprocess.run([EXE, "simulate", "--strategy", "facilitator", "--scene", str(path),
                        "--duration", "1", "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    xml = tmp_path / "again.xml"
    r = subprocess.run([EXE, "export", str(out), "--out", str(xml)], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        first, again = load_scene(str(path)), load_scene(str(xml))

    # the same vehicles, lanes and speeds, at the same places relative to CAV 1 (the
    # export's road starts 20 m behind the rearmost vehicle, the scenario's at its own)
    def key(sc):
        s1 = sc.cavs[0].s
        return sorted((v.role, v.lane, round(v.s - s1, 3), v.v) for v in sc.vehicles)
    assert key(first) == key(again)
