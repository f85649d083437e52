"""``platoonlc export --format commonroad``: a run as a CommonRoad scenario (XML).

The road becomes a lanelet network of two adjacent lanelets (the OL and the TL) along the
Cartesian centre lines of :meth:`Road.to_cartesian` (so a curved road stays curved),
covering the stretch the vehicles drove; every vehicle becomes a dynamic obstacle (a car of
its length and width) whose trajectory holds its position, orientation, speed and
acceleration at every step. Each CAV also gets a planning problem (its initial state, and
as its goal the target lanelet within the run's time) whose ``ego_id`` names its obstacle,
so that a CommonRoad planner can take the CAVs' task and drop their recorded motion.
Written with commonroad-io (the ``commonroad`` extra) as XML, valid against
commonroad-io's bundled XSD (:func:`schema_path`), without indentation (45 % smaller than
the writer's own); the scenario's time step is the run's, or a multiple of it
(``--step``). (commonroad-io's protobuf writer does not write files in the installed
version.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from platoonlc.errors import ConfigError
from platoonlc.fileio import atomic_path
from platoonlc.models.road import Road

#: Spacing of the lanelet polyline vertices [m] and the margin of road beyond the vehicles.
VERTEX_SPACING, ROAD_MARGIN = 2.0, 20.0
#: Lanelet ids of the OL and the TL; obstacle ids are OBSTACLE_BASE + the vehicle id;
#: CAV K's planning problem is PROBLEM_BASE + K.
OL_ID, TL_ID, OBSTACLE_BASE, PROBLEM_BASE = 1, 2, 1000, 500


def _lanelet(cr, road: Road, s: np.ndarray, centre: float, lanelet_id: int, **adjacent):
    half = 0.5 * road.lane_width
    line = {}
    for name, e_y in (("left", centre + half), ("center", centre), ("right", centre - half)):
        x, y = road.to_cartesian(s, np.full(s.size, e_y))
        line[name] = np.column_stack([x, y])
    return cr["Lanelet"](left_vertices=line["left"], center_vertices=line["center"],
                         right_vertices=line["right"], lanelet_id=lanelet_id,
                         line_marking_left_vertices=cr["LineMarking"].DASHED
                         if "adjacent_left" in adjacent else cr["LineMarking"].SOLID,
                         line_marking_right_vertices=cr["LineMarking"].DASHED
                         if "adjacent_right" in adjacent else cr["LineMarking"].SOLID,
                         lanelet_type={cr["LaneletType"].HIGHWAY}, **adjacent)


def _commonroad() -> dict:
    try:
        from commonroad.common.common_lanelet import LaneletType, LineMarking
        from commonroad.common.common_scenario import ScenarioID
        from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
        from commonroad.common.util import FileFormat, Interval
        from commonroad.planning.goal import GoalRegion
        from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
        from commonroad.prediction.prediction import TrajectoryPrediction
        from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
        from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
        from commonroad.scenario.scenario import Scenario
        from commonroad.scenario.state import CustomState, InitialState
        from commonroad.scenario.trajectory import Trajectory
        try:  # commonroad-io 2026 renamed the shapes
            from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import (
                RectObstacleShape,
            )

            def rectangle(length, width):
                return RectObstacleShape(width=width, length=length)
        except ImportError:
            from commonroad.geometry.shape import Rectangle as rectangle  # type: ignore[no-redef]
    except ImportError:
        raise ConfigError("--format commonroad needs commonroad-io: "
                          "pip install 'platoonlc[commonroad]'") from None
    return {"LineMarking": LineMarking, "LaneletType": LaneletType, "ScenarioID": ScenarioID,
            "CommonRoadFileWriter": CommonRoadFileWriter,
            "OverwriteExistingFile": OverwriteExistingFile, "FileFormat": FileFormat,
            "Rectangle": rectangle, "PlanningProblemSet": PlanningProblemSet,
            "PlanningProblem": PlanningProblem, "GoalRegion": GoalRegion, "Interval": Interval,
            "TrajectoryPrediction": TrajectoryPrediction, "Lanelet": Lanelet,
            "LaneletNetwork": LaneletNetwork, "DynamicObstacle": DynamicObstacle,
            "ObstacleType": ObstacleType, "Scenario": Scenario, "CustomState": CustomState,
            "InitialState": InitialState, "Trajectory": Trajectory}


def _state(g: pd.DataFrame, k0: int, i: int, cls):
    """The state of row ``i`` of one vehicle's log ``g`` (first step ``k0``)."""
    return cls(time_step=k0 + i, position=np.array([g["x"].iat[i], g["y"].iat[i]]),
               orientation=float(g["heading"].iat[i]), velocity=float(g["v"].iat[i]),
               acceleration=float(g["a"].iat[i]))


def export_commonroad(log: pd.DataFrame, road: Road, title: str, out: Path,
                      step: float | None = None) -> int:
    """Write the run of ``log`` as a CommonRoad XML scenario (compact: no indentation);
    returns the vehicle count. ``step`` [s]: the scenario's time step, a multiple of the
    run's (every k-th state is kept); None: the run's."""
    cr = _commonroad()
    times = np.unique(log["t"].to_numpy())
    dt = float(times[1] - times[0]) if len(times) > 1 else 0.05
    if step is not None:
        k = step / dt
        if not step > 0 or abs(k - round(k)) > 1e-6:
            raise ConfigError(f"--step must be a positive multiple of the run's time step "
                              f"({dt:g} s), got {step!r}")
        keep = times[::int(round(k))]
        log = log[np.isin(log["t"].to_numpy(), keep)]
        times, dt = keep, dt * int(round(k))
    s_lo = float(log["s"].min()) - ROAD_MARGIN
    s_hi = float(log["s"].max()) + ROAD_MARGIN
    s = np.arange(s_lo, s_hi + VERTEX_SPACING, VERTEX_SPACING)
    to_tl, to_ol = ("left", "right") if road.target_side > 0 else ("right", "left")
    ol = _lanelet(cr, road, s, 0.0, OL_ID, **{f"adjacent_{to_tl}": TL_ID,
                                              f"adjacent_{to_tl}_same_direction": True})
    tl = _lanelet(cr, road, s, road.tl_offset, TL_ID, **{f"adjacent_{to_ol}": OL_ID,
                                                         f"adjacent_{to_ol}_same_direction": True})
    scenario = cr["Scenario"](dt=dt, scenario_id=cr["ScenarioID"](map_name="platoonlc"))
    scenario.add_objects(cr["LaneletNetwork"].create_from_lanelet_list([ol, tl]))
    step_of = {t: k for k, t in enumerate(times)}
    n = 0
    for vid, g in log.sort_values("t").groupby("vehicle_id", sort=True):
        g = g.reset_index(drop=True)
        shape = cr["Rectangle"](length=float(g["length"].iat[0]), width=float(g["width"].iat[0]))
        k0 = step_of[g["t"].iat[0]]
        initial = _state(g, k0, 0, cr["InitialState"])
        initial.yaw_rate, initial.slip_angle = 0.0, 0.0
        rest = [_state(g, k0, i, cr["CustomState"]) for i in range(1, len(g))]
        prediction = (cr["TrajectoryPrediction"](cr["Trajectory"](k0 + 1, rest), shape)
                      if rest else None)
        scenario.add_objects(cr["DynamicObstacle"](OBSTACLE_BASE + int(vid),
                                                   cr["ObstacleType"].CAR, shape, initial,
                                                   prediction))
        n += 1
    problems = cr["PlanningProblemSet"]()
    last = len(times) - 1
    cavs = log[log["role"] == "cav"].sort_values("t")
    for k, g in cavs.groupby("cav_index", sort=True):
        g = g.reset_index(drop=True)
        initial = _state(g, step_of[g["t"].iat[0]], 0, cr["InitialState"])
        initial.yaw_rate, initial.slip_angle = 0.0, 0.0
        goal = cr["GoalRegion"]([cr["CustomState"](time_step=cr["Interval"](0, last),
                                                   position=tl.polygon)],
                                lanelets_of_goal_position={0: [TL_ID]})
        problems.add_planning_problem(cr["PlanningProblem"](
            PROBLEM_BASE + int(k), initial, goal,
            ego_id=OBSTACLE_BASE + int(g["vehicle_id"].iat[0])))
    writer = cr["CommonRoadFileWriter"](scenario, problems, author="platoonlc",
                                        affiliation="platoonlc", source=title, tags=set(),
                                        file_format=cr["FileFormat"].XML)
    with atomic_path(out) as tmp:
        tmp.unlink()  # the writer makes the file itself
        writer.write_to_file(str(tmp), cr["OverwriteExistingFile"].SKIP)
        # The writer indents every element; without it the file is about 45 % smaller.
        from lxml import etree

        doc = etree.parse(str(tmp), etree.XMLParser(remove_blank_text=True))
        doc.write(str(tmp), xml_declaration=True, encoding="UTF-8", pretty_print=False)
    return n


def schema_path() -> Path:
    """commonroad-io's bundled XSD of the scenario format."""
    import commonroad

    return (Path(commonroad.__file__).parent / "common" / "xml_definition_files"
            / "XML_commonRoad_XSD.xsd")
