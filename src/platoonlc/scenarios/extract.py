"""Scene extraction from trajectory data, the paper's rule (Section 5.2).

One draw: a random frame, a random pair of adjacent lanes; in each of the two lanes, the
three consecutive vehicles with the smallest gaps (sum of the two bumper-to-bumper gaps);
the better lane's triple qualifies if every gap is below ``max_gap``. It becomes the platoon
(CAV 1 = front-most, the facilitator); its lane is the original lane (OL), the other the
target lane (TL); everyone else in the two lanes is an NPC; the desired speed of everyone is
the scene's maximum speed. A draw that does not qualify (or repeats an earlier frame and lane
pair, or whose vehicles overlap, or where nobody moves) is discarded and drawn again, at most
``max_draws`` times in all.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoonlc.errors import DataError, SceneError
from platoonlc.scenarios.ngsim import Trajectories
from platoonlc.scenarios.scene import CAV_BODY, Scene, VehicleSpec, as_vehicle

#: Main lanes of I-80 (lane 1 is the HOV lane at the left, lane 6 the on-ramp lane).
I80_MAIN_LANES = (1, 2, 3, 4, 5)


@dataclass(frozen=True)
class ExtractionRule:
    """Parameters of the scene rule.

    Attributes:
        n_cavs: platoon size [-].
        max_gap: every bumper-to-bumper gap inside the platoon is below this [m] (paper: 9).
        lanes: lane ids from which adjacent pairs are drawn (consecutive ids are adjacent).
        max_draws: most draws for all scenes together [-].
        cav_body: (length, width) [m] the CAVs get, centred where the data vehicles were
            (default: the paper's car); None keeps the data set's sizes. The gap rule is
            applied to the data set's vehicles; a draw whose CAV body then overlaps a
            neighbour is discarded.
        distinct_platoons: discard a draw whose CAVs are the same data vehicles as those
            of a scene drawn before (the paper's rule does not: nearby frames often give
            the same platoon; on the I-80 camera-6 file 200 scenes hold 112 platoons).
    """

    n_cavs: int = 3
    max_gap: float = 9.0
    lanes: tuple[int, ...] = I80_MAIN_LANES
    max_draws: int = 100_000
    cav_body: tuple[float, float] | None = CAV_BODY
    distinct_platoons: bool = False


def _best_triple(s: np.ndarray, length: np.ndarray, n: int) -> tuple[float, int, float] | None:
    """(sum of gaps, index of the rear vehicle, largest gap) of the tightest n consecutive
    vehicles (sorted by s), None if there are fewer than n."""
    if len(s) < n:
        return None
    gaps = np.diff(s) - 0.5 * (length[1:] + length[:-1])
    windows = np.lib.stride_tricks.sliding_window_view(gaps, n - 1)
    worst = windows.max(axis=1)
    score = windows.sum(axis=1)
    j = int(np.argmin(score))
    return float(score[j]), j, float(worst[j])


def extract_scenes(traj: Trajectories, count: int, rng: np.random.Generator,
                   rule: ExtractionRule = ExtractionRule(), source: str | None = None,
                   ) -> tuple[list[Scene], int]:
    """``count`` scenes by the rule; returns (scenes, draws made).

    Raises:
        DataError: the data cannot give ``count`` scenes within ``rule.max_draws`` draws,
            or the lanes of the rule are not in the data.
    """
    table = traj.table
    lanes = [lane for lane in rule.lanes if lane in set(traj.lanes)]
    pairs = [(a, b) for a, b in zip(lanes, lanes[1:], strict=False) if b == a + 1]
    if not pairs:
        raise DataError(f"{traj.path}: no adjacent pair among lanes "
                        f"{', '.join(map(str, rule.lanes))} (the data has lanes "
                        f"{', '.join(map(str, traj.lanes))})")
    frame_col = table["frame"].to_numpy()
    frames = traj.frames
    starts = np.searchsorted(frame_col, frames, side="left")
    stops = np.searchsorted(frame_col, frames, side="right")
    src = source or f"ngsim:{traj.path.name}"
    scenes: list[Scene] = []
    seen: set[tuple[int, int]] = set()
    platoons: set[tuple[int, ...]] = set()
    draws = 0
    last = 0
    while len(scenes) < count:
        if draws >= rule.max_draws:
            raise DataError(f"{traj.path}: only {len(scenes)} of {count} scenes qualified in "
                            f"{draws} draws (gaps below {rule.max_gap} m)")
        draws += 1
        fi = int(rng.integers(len(frames)))
        pi = int(rng.integers(len(pairs)))
        if (fi, pi) in seen:
            continue
        seen.add((fi, pi))
        rows = table.iloc[starts[fi]:stops[fi]]
        best = None
        for ol in pairs[pi]:
            lane_rows = rows[rows["lane"].to_numpy() == ol]
            found = _best_triple(lane_rows["s"].to_numpy(), lane_rows["length"].to_numpy(),
                                 rule.n_cavs)
            if found and found[2] < rule.max_gap and (best is None or found[0] < best[0]):
                best = (found[0], ol, found[1])
        if best is None:
            continue
        _, ol, j = best
        tl = pairs[pi][1] if ol == pairs[pi][0] else pairs[pi][0]
        scene = _make_scene(rows, ol, tl, j, rule, int(frames[fi]), src, draws - last)
        if scene is None:
            continue
        platoon = platoon_of(scene)
        if rule.distinct_platoons and platoon in platoons:
            continue
        platoons.add(platoon)
        scenes.append(scene)
        last = draws
    return scenes, draws


def platoon_of(scene: Scene) -> tuple[int, ...]:
    """The data vehicle ids of a scene's CAVs, front-most first."""
    return tuple(v.id for v in scene.cavs)


def _make_scene(rows, ol: int, tl: int, j: int, rule: ExtractionRule, frame: int,
                source: str, draws: int) -> Scene | None:
    n = rule.n_cavs
    two = rows[rows["lane"].isin([ol, tl])]
    ol_rows = two[two["lane"].to_numpy() == ol]
    cav_ids = ol_rows["vehicle"].to_numpy()[j:j + n][::-1]  # front-most first
    v_des = float(two["v"].max())
    if not v_des > 0:
        return None
    vehicles = []
    for r in two.itertuples(index=False):
        is_cav = r.vehicle in cav_ids
        spec = VehicleSpec(
            id=int(r.vehicle), role="cav" if is_cav else "npc",
            cav_index=int(np.flatnonzero(cav_ids == r.vehicle)[0]) + 1 if is_cav else None,
            lane="OL" if r.lane == ol else "TL", s=round(float(r.s), 3),
            v=round(float(r.v), 3), length=round(float(r.length), 3),
            width=round(float(r.width), 3))
        if is_cav and rule.cav_body is not None:
            spec = as_vehicle(spec, *rule.cav_body)
        vehicles.append(spec)
    try:
        return Scene(id=f"f{frame}-l{ol}-l{tl}", source=source, v_des=round(v_des, 3),
                     vehicles=tuple(vehicles), frame=frame,
                     lanes={"original": ol, "target": tl}, draws=draws,
                     target_side=1 if tl < ol else -1)
    except SceneError:
        return None
