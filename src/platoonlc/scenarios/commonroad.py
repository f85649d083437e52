"""A CommonRoad highway scenario as a scene (``--scene FILE.xml``).

* **The platoon**: the planning problems' vehicles, one CAV each (2 to 6), from their
  initial states; CAV 1 is the front-most. Their lanelet (the one holding most of them)
  is the original lane (OL); the target lane (TL) is the lanelet of their goal, or, where
  the goal names none, the OL's adjacent lanelet in the same direction (the left one when
  there are two).
* **The road**: straight, along the OL's centre line from its first to its last vertex
  (s from 0 at its start); the TL's side is where its centre lies. A curved OL is refused
  (a centre line more than :data:`MAX_BOW` off the chord), as is a lane width far from the
  configured one (the scene keeps the road of the configuration).
* **The NPCs**: every obstacle, static or dynamic, at its initial time step, whose centre
  lies on the OL or the TL, with its own length, width and speed (a dynamic obstacle's
  recorded motion is not replayed: the NPCs drive by the traffic model). An obstacle that
  is a planning problem's ego (its ``ego_id``, or at its initial position, as
  ``platoonlc export`` writes the CAVs) is that CAV, not an NPC. Each vehicle is put at
  its lane's centre.
* **v_des**: the largest initial speed, as the paper's scene rule sets it.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from platoonlc.errors import DataWarning, SceneError
from platoonlc.scenarios.scene import CAV_BODY, MAX_CAVS, MIN_CAVS, Scene, VehicleSpec

#: The largest distance of the OL's centre line from its chord [m]: beyond it the lanelet
#: is curved, which the straight road of an imported scene cannot hold.
MAX_BOW = 1.0
#: An obstacle whose initial position is this close to a planning problem's [m] is that
#: CAV's own recorded motion (commonroad-io does not read ``ego_id`` back from XML).
SAME_PLACE = 0.5


def _reader():
    try:
        from commonroad.common.file_reader import CommonRoadFileReader
    except ImportError:
        raise SceneError("a CommonRoad scene (.xml) needs commonroad-io: "
                         "pip install 'platoonlc[commonroad]'") from None
    return CommonRoadFileReader


def _lanelet_of(network, xy: np.ndarray) -> int | None:
    ids = network.find_lanelet_by_position([np.asarray(xy, float)])[0]
    return int(ids[0]) if ids else None


def load_commonroad_scene(path: Path, lane_width: float = 3.8) -> Scene:
    """The scene of the CommonRoad scenario ``path`` (module docstring); ``lane_width``
    [m] is the configured road's."""
    reader = _reader()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # commonroad-io's own deprecation notes
        try:
            scenario, problems = reader(str(path)).open()
        except Exception as exc:  # the reader raises many kinds on a damaged file
            raise SceneError(f"{path}: not a CommonRoad scenario the reader can open "
                             f"({type(exc).__name__}: {exc})") from None
    net = scenario.lanelet_network
    pps = sorted(problems.planning_problem_dict.values(), key=lambda p: p.planning_problem_id)
    if not MIN_CAVS <= len(pps) <= MAX_CAVS:
        raise SceneError(f"{path}: {len(pps)} planning problems; a platoon is "
                         f"{MIN_CAVS}..{MAX_CAVS} (one CAV per planning problem)")
    starts = [np.asarray(p.initial_state.position, float) for p in pps]
    lanes = [_lanelet_of(net, xy) for xy in starts]
    if any(x is None for x in lanes):
        raise SceneError(f"{path}: a planning problem starts off every lanelet")
    ol_id = max(set(lanes), key=lanes.count)
    ol = net.find_lanelet_by_id(ol_id)
    tl_id = _goal_lanelet(pps, ol)
    if tl_id is None:
        raise SceneError(f"{path}: lanelet {ol_id} (the platoon's) has no adjacent lanelet in "
                         f"the same direction to change into")
    tl = net.find_lanelet_by_id(tl_id)
    origin, axis = _chord(ol, path)
    normal = np.array([-axis[1], axis[0]])  # to the left of the direction of travel

    def frenet(xy):
        d = np.asarray(xy, float) - origin
        return float(d @ axis), float(d @ normal)

    tl_offset = float(np.mean([frenet(p)[1] for p in tl.center_vertices]))
    width = float(np.mean(np.linalg.norm(ol.left_vertices - ol.right_vertices, axis=1)))
    if abs(width - lane_width) > 0.25 * lane_width or abs(abs(tl_offset) - width) > 0.25 * width:
        warnings.warn(f"{path}: lanelets {width:.2f} m wide and {abs(tl_offset):.2f} m apart; "
                      f"the run's road has lanes of {lane_width:g} m", DataWarning,
                      stacklevel=2)
    side = 1 if tl_offset > 0 else -1
    egos = {p.ego_id for p in pps if getattr(p, "ego_id", None) is not None}
    vehicles = []
    cav_states = sorted(((frenet(p.initial_state.position)[0],
                          float(getattr(p.initial_state, "velocity", 0.0) or 0.0),
                          p.planning_problem_id) for p in pps), reverse=True)
    for k, (s, v, pid) in enumerate(cav_states, start=1):
        vehicles.append(VehicleSpec(id=int(pid), role="cav", cav_index=k, lane="OL",
                                    s=round(s, 3), v=round(max(v, 0.0), 3),
                                    length=CAV_BODY[0], width=CAV_BODY[1]))
    for obs in [*scenario.dynamic_obstacles, *scenario.static_obstacles]:
        st = obs.initial_state
        if obs.obstacle_id in egos or any(
                np.linalg.norm(np.asarray(st.position, float) - xy) < SAME_PLACE
                for xy in starts):
            continue
        lane = _lanelet_of(net, st.position)
        if lane not in (ol_id, tl_id):
            continue
        s, _ = frenet(st.position)
        shape = obs.obstacle_shape
        length = float(getattr(shape, "length", CAV_BODY[0]))
        wid = float(getattr(shape, "width", CAV_BODY[1]))
        vehicles.append(VehicleSpec(id=int(obs.obstacle_id), role="npc", cav_index=None,
                                    lane="OL" if lane == ol_id else "TL", s=round(s, 3),
                                    v=round(max(float(getattr(st, "velocity", 0.0) or 0.0),
                                                0.0), 3),
                                    length=round(length, 3), width=round(wid, 3)))
    v_des = max(v.v for v in vehicles)
    if not v_des > 0:
        raise SceneError(f"{path}: nobody moves (every initial speed is 0)")
    return Scene(id=str(scenario.scenario_id), source=f"commonroad:{Path(path).name}",
                 v_des=round(v_des, 3), vehicles=tuple(vehicles), target_side=side,
                 lanes={"original": ol_id, "target": tl_id})


def _goal_lanelet(pps, ol) -> int | None:
    for p in pps:
        goal = p.goal.lanelets_of_goal_position or {}
        for ids in goal.values():
            for i in ids:
                if i in (ol.adj_left, ol.adj_right):
                    return int(i)
    if ol.adj_left is not None and ol.adj_left_same_direction:
        return int(ol.adj_left)
    if ol.adj_right is not None and ol.adj_right_same_direction:
        return int(ol.adj_right)
    return None


def _chord(lanelet, path) -> tuple[np.ndarray, np.ndarray]:
    c = np.asarray(lanelet.center_vertices, float)
    origin = c[0]
    axis = c[-1] - c[0]
    length = float(np.linalg.norm(axis))
    if not length > 0:
        raise SceneError(f"{path}: lanelet {lanelet.lanelet_id} has no length")
    axis = axis / length
    normal = np.array([-axis[1], axis[0]])
    bow = float(np.max(np.abs((c - origin) @ normal)))
    if bow > MAX_BOW:
        raise SceneError(f"{path}: lanelet {lanelet.lanelet_id} bends {bow:.1f} m off its "
                         f"chord; an imported scene's road is straight")
    return origin, axis
