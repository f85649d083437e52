"""Synthetic dense two-lane traffic calibrated to congested I-80 (the embedded default).

NGSIM data cannot be shipped, so the default scenes come from a generative model whose
distributions were fitted to the I-80 camera-6 file (4:00-4:15 pm) by :func:`calibrate`:

* the mean speed of a lane (per frame, main lanes) as a quantile table (inverse-CDF
  sampling), the mean speeds of two adjacent lanes coupled by a Gaussian copula with the
  fitted correlation of their normal scores;
* each vehicle's deviation from its lane mean, normal with the fitted standard deviation and
  correlated with its neighbour's in the queue (fitted correlation); no follower starts
  faster than it could brake from, at 3 m/s^2, within its gap (true of 99.96 % of the
  data's consecutive pairs);
* the front-to-front spacing of consecutive vehicles as ``(a + b v_follower) exp(r)``, the
  log-residual ``r`` drawn from its quantile table (at least a bumper gap of
  :data:`MIN_GAP`).

The camera-6 file records no vehicle sizes, so lengths are not calibrated: they follow
:data:`LENGTH_MODEL` (passenger cars with a few long vehicles), stated as an assumption.

A scene: the platoon (three CAVs whose bumper gaps are below ``max_gap``, as the NGSIM rule
demands) in the original lane, queues of NPCs in both lanes reaching :data:`AHEAD` metres
ahead and :data:`BEHIND` metres behind it (traffic surrounds the platoon for the whole 25 s
run; the road is then about as long as the I-80 study area, 1650 ft), and the desired speed
of everyone set to the largest speed of all vehicles of the scene, as in the paper.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import asdict, dataclass
from statistics import NormalDist
from typing import Any

import numpy as np

from platoonlc.errors import ConfigError, DataError, SceneError
from platoonlc.scenarios.extract import I80_MAIN_LANES
from platoonlc.scenarios.ngsim import Trajectories
from platoonlc.scenarios.scene import CAV_BODY, Scene, VehicleSpec

#: where the Target Lane of a synthetic scene is (``synthetic_scenes(sides=...)``)
SIDES = ("both", "left", "right")
#: the second seed word of the generator that draws each scene's side
SIDE_STREAM = 1

#: Probability levels of every quantile table.
LEVELS = tuple(np.round(np.linspace(0.0, 1.0, 21), 2))
MIN_GAP = 1.0  #: smallest bumper-to-bumper gap of a generated queue [m]
AHEAD = 300.0  #: length of the queues ahead of the facilitator [m]
BEHIND = 200.0  #: length of the queues behind the last CAV [m]
#: Vehicle lengths (assumed): cars ~ N(4.5, 0.45) m clipped to [3.6, 6.0]; a share of long
#: vehicles uniform in [8, 13] m. Widths: 1.9 m (cars), 2.5 m (long vehicles).
LENGTH_MODEL = {"car_mean": 4.5, "car_sd": 0.45, "car_min": 3.6, "car_max": 6.0,
                "long_share": 0.03, "long_min": 8.0, "long_max": 13.0,
                "car_width": 1.9, "long_width": 2.5}
#: Deceleration [m/s^2] and margin [m] of the initial-condition consistency rule.
CONSISTENT_BRAKE = 3.0
CONSISTENT_MARGIN = 0.5
MAX_PLATOON_TRIES = 100_000  #: rejection-sampling bound for the platoon's gaps


@dataclass(frozen=True)
class TrafficModel:
    """Fitted parameters of the generator (see the module docstring).

    Attributes:
        lane_speed_q: quantiles of a lane's mean speed at :data:`LEVELS` [m/s].
        lane_rho: correlation of the normal scores of two adjacent lanes' mean speeds [-].
        speed_sd: standard deviation of a vehicle's speed about its lane mean [m/s].
        speed_rho: correlation of consecutive vehicles' deviations from the lane mean [-].
        spacing_a: spacing at standstill of the linear spacing-speed fit [m].
        spacing_b: slope of the fit (a time headway) [s].
        spacing_logres_q: quantiles of log(spacing / fit) [-].
        source: what it was fitted to.
    """

    lane_speed_q: tuple[float, ...]
    lane_rho: float
    speed_sd: float
    speed_rho: float
    spacing_a: float
    spacing_b: float
    spacing_logres_q: tuple[float, ...]
    source: str

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2)


#: Fitted by ``platoonlc calibrate --data ../shared/data/ngsim-i80-cam6/
#: i80-0400-0415-camera6.csv`` (main lanes 1-5); tests/scenarios check it against the file.
I80_CAM6 = TrafficModel(
    lane_speed_q=(0.358, 3.562, 4.662, 5.316, 5.856, 6.278, 6.632, 6.985, 7.398, 7.786, 8.13,
                  8.432, 8.743, 9.066, 9.523, 10.127, 11.054, 14.704, 16.929, 19.217, 26.448),
    lane_rho=0.435,
    speed_sd=0.991,
    speed_rho=0.297,
    spacing_a=8.563,
    spacing_b=1.29,
    spacing_logres_q=(-1.921, -0.527, -0.435, -0.365, -0.314, -0.272, -0.233, -0.197, -0.159,
                      -0.122, -0.086, -0.046, -0.003, 0.042, 0.09, 0.142, 0.197, 0.271,
                      0.368, 0.515, 1.538),
    source="ngsim:i80-0400-0415-camera6.csv lanes 1-5",
)


def _q(levels_values: np.ndarray) -> tuple[float, ...]:
    return tuple(round(float(x), 3) for x in levels_values)


def lane_statistics(traj: Trajectories, lanes=I80_MAIN_LANES) -> dict[str, np.ndarray]:
    """Raw samples the model is fitted to: lane mean speeds, pairs of adjacent lanes' mean
    speeds (same frame), speed deviations, and (follower speed, spacing) pairs."""
    t = traj.table[traj.table["lane"].isin(lanes)]
    if t.empty:
        raise DataError(f"{traj.path}: no rows in lanes {', '.join(map(str, lanes))}")
    means = t.groupby(["frame", "lane"])["v"].mean().unstack()
    per_pair = [means[[a, b]].dropna().to_numpy()
                for a, b in zip(lanes, lanes[1:], strict=False) if a in means and b in means]
    pairs = np.concatenate(per_pair) if per_pair else np.zeros((0, 2))
    dev = (t["v"] - t.groupby(["frame", "lane"])["v"].transform("mean")).to_numpy()
    s = t["s"].to_numpy()
    same = ((t["frame"].to_numpy()[1:] == t["frame"].to_numpy()[:-1])
            & (t["lane"].to_numpy()[1:] == t["lane"].to_numpy()[:-1]))
    flat = means.to_numpy().ravel()
    dev_pairs = np.column_stack([dev[:-1][same], dev[1:][same]])
    return {"lane_speed": flat[~np.isnan(flat)], "lane_pairs": pairs, "speed_dev": dev,
            "dev_pairs": dev_pairs,
            "spacing": (s[1:] - s[:-1])[same], "v_follower": t["v"].to_numpy()[:-1][same]}


_NORMAL = NormalDist()


def _normal_scores(x: np.ndarray, table: tuple[float, ...]) -> np.ndarray:
    u = np.clip(np.interp(x, table, LEVELS), 1e-4, 1 - 1e-4)
    return np.array([_NORMAL.inv_cdf(float(p)) for p in u])


def calibrate(traj: Trajectories, lanes=I80_MAIN_LANES) -> TrafficModel:
    """Fit the :class:`TrafficModel` to trajectory data."""
    st = lane_statistics(traj, lanes)
    if st["spacing"].size < 10 or len(st["lane_pairs"]) < 10:
        raise DataError(f"{traj.path}: too few vehicles to calibrate the traffic model")
    lv = np.asarray(LEVELS)
    speed_q = _q(np.quantile(st["lane_speed"], lv))
    z = _normal_scores(st["lane_pairs"].ravel(), speed_q).reshape(-1, 2)
    b, a = np.polyfit(st["v_follower"], st["spacing"], 1)
    logres = np.log(st["spacing"] / (a + b * st["v_follower"]))
    return TrafficModel(
        lane_speed_q=speed_q,
        lane_rho=round(float(np.corrcoef(z[:, 0], z[:, 1])[0, 1]), 3),
        speed_sd=round(float(np.std(st["speed_dev"])), 3),
        speed_rho=round(float(np.corrcoef(st["dev_pairs"][:, 0], st["dev_pairs"][:, 1])[0, 1]),
                        3),
        spacing_a=round(float(a), 3), spacing_b=round(float(b), 3),
        spacing_logres_q=_q(np.quantile(logres, lv)),
        source=f"ngsim:{traj.path.name} lanes {lanes[0]}-{lanes[-1]}")


def _draw(rng: np.random.Generator, table: tuple[float, ...], size=None):
    return np.interp(rng.random(size), LEVELS, table)


def _length(rng: np.random.Generator) -> tuple[float, float]:
    m = LENGTH_MODEL
    if rng.random() < m["long_share"]:
        return float(rng.uniform(m["long_min"], m["long_max"])), m["long_width"]
    length = float(np.clip(rng.normal(m["car_mean"], m["car_sd"]), m["car_min"], m["car_max"]))
    return length, m["car_width"]


def _speed(rng, mean, model: TrafficModel, neighbour: float | None = None) -> float:
    """A speed about the lane mean, correlated (speed_rho) with the neighbour in the queue."""
    e = rng.normal(0.0, model.speed_sd)
    if neighbour is None:
        return float(max(mean + e, 0.0))
    r = model.speed_rho
    return float(max(mean + r * (neighbour - mean) + np.sqrt(1 - r**2) * e, 0.0))


def _consistent(v_follower: float, v_leader: float, gap: float) -> float:
    """The follower's speed, capped so that it can match the leader's speed braking at
    CONSISTENT_BRAKE within the bumper gap less CONSISTENT_MARGIN (true of 99.96 % of the
    consecutive pairs of the camera-6 file)."""
    room = max(gap - CONSISTENT_MARGIN, 0.0)
    return float(min(v_follower, np.sqrt(v_leader**2 + 2 * CONSISTENT_BRAKE * room)))


def _spacing(rng, v_follower, len_a, len_b, model: TrafficModel) -> float:
    fit = model.spacing_a + model.spacing_b * v_follower
    s = fit * float(np.exp(_draw(rng, model.spacing_logres_q)))
    return max(s, 0.5 * (len_a + len_b) + MIN_GAP)


def _lane_mean(z: float, model: TrafficModel) -> float:
    return float(np.interp(_NORMAL.cdf(z), LEVELS, model.lane_speed_q))


def synthetic_scene(rng: np.random.Generator, index: int, model: TrafficModel = I80_CAM6,
                    n_cavs: int = 3, max_gap: float = 9.0,
                    cav_body: tuple[float, float] | None = CAV_BODY) -> Scene:
    """One scene (see the module docstring); ``index`` only names it. The CAVs get
    ``cav_body`` (length, width) [m], the paper's car by default; None draws them from the
    NPC length distribution."""
    # The platoon, drawn with its lane's mean speed until every gap is below max_gap, as the
    # NGSIM rule keeps only such scenes (tight platoons come with slow traffic).
    draws = 0
    while True:
        draws += 1
        if draws > MAX_PLATOON_TRIES:
            raise SceneError(f"no platoon with gaps below {max_gap} m in "
                             f"{MAX_PLATOON_TRIES} draws")
        z_ol = float(rng.normal())
        mean_ol = _lane_mean(z_ol, model)
        cav = []
        for _ in range(n_cavs):
            # Drawn even when the CAV gets cav_body, so that a seed gives the same traffic
            # whatever the CAVs' bodies.
            drawn = _length(rng)
            length, width = drawn if cav_body is None else cav_body
            cav.append({"length": length, "width": width})
        cav[0]["v"], cav[0]["s"] = _speed(rng, mean_ol, model), 0.0
        gaps = []
        for i in range(1, n_cavs):
            a, b = cav[i - 1], cav[i]
            b["v"] = _speed(rng, mean_ol, model, a["v"])
            sp = _spacing(rng, b["v"], a["length"], b["length"], model)
            b["s"] = a["s"] - sp
            gaps.append(sp - 0.5 * (a["length"] + b["length"]))
            b["v"] = _consistent(b["v"], a["v"], gaps[-1])
        if max(gaps) < max_gap:
            break
    rho = model.lane_rho
    mean_tl = _lane_mean(rho * z_ol + float(np.sqrt(1 - rho**2) * rng.normal()), model)
    vehicles: list[dict] = []
    for i, c in enumerate(cav):
        vehicles.append({**c, "role": "cav", "cav_index": i + 1, "lane": "OL"})
    _queue(rng, vehicles, "OL", mean_ol, model, front=cav[0], rear=cav[-1])
    # TL: a queue through a random point next to the platoon.
    length, width = _length(rng)
    seed_v = {"s": float(rng.uniform(cav[-1]["s"], cav[0]["s"])), "length": length,
              "width": width, "v": _speed(rng, mean_tl, model), "role": "npc",
              "cav_index": None, "lane": "TL"}
    vehicles.append(seed_v)
    _queue(rng, vehicles, "TL", mean_tl, model, front=seed_v, rear=seed_v)
    v_des = max(v["v"] for v in vehicles)
    shift = -min(v["s"] for v in vehicles)
    specs = tuple(VehicleSpec(id=k + 1, role=v["role"], cav_index=v["cav_index"], lane=v["lane"],
                              s=round(v["s"] + shift, 3), v=round(v["v"], 3),
                              length=round(v["length"], 3), width=v["width"])
                  for k, v in enumerate(sorted(vehicles, key=lambda v: (v["lane"], v["s"]))))
    return Scene(id=f"synthetic-{index:04d}", source=f"synthetic:{model.source}",
                 v_des=round(max(v_des, 0.1), 3), vehicles=specs, draws=draws)


def _queue(rng, vehicles: list[dict], lane: str, mean: float, model: TrafficModel,
           front: dict, rear: dict) -> None:
    v: dict[str, Any]
    lead = front
    while lead["s"] - front["s"] < AHEAD:
        length, width = _length(rng)
        v = {"length": length, "width": width, "v": _speed(rng, mean, model, lead["v"]),
             "role": "npc", "cav_index": None, "lane": lane}
        v["s"] = lead["s"] + _spacing(rng, lead["v"], lead["length"], length, model)
        gap = v["s"] - lead["s"] - 0.5 * (length + lead["length"])
        # The new vehicle leads: raise its speed where the follower could not stop behind.
        floor = np.sqrt(max(lead["v"] ** 2 - 2 * CONSISTENT_BRAKE
                            * max(gap - CONSISTENT_MARGIN, 0.0), 0.0))
        v["v"] = float(max(v["v"], floor))
        vehicles.append(v)
        lead = v
    follower = rear
    while rear["s"] - follower["s"] < BEHIND:
        length, width = _length(rng)
        v = {"length": length, "width": width,
             "v": _speed(rng, mean, model, follower["v"]), "role": "npc", "cav_index": None,
             "lane": lane}
        v["s"] = follower["s"] - _spacing(rng, v["v"], follower["length"], length, model)
        v["v"] = _consistent(v["v"], follower["v"],
                             follower["s"] - v["s"] - 0.5 * (length + follower["length"]))
        vehicles.append(v)
        follower = v


def synthetic_scenes(count: int, seed: int, model: TrafficModel = I80_CAM6,
                     n_cavs: int = 3, max_gap: float = 9.0,
                     cav_body: tuple[float, float] | None = CAV_BODY,
                     sides: str = "both") -> list[Scene]:
    """``count`` scenes from one seeded generator: the same seed gives the same scenes.

    ``sides``: where the Target Lane is, ``left``, ``right`` or ``both`` (each scene's side
    drawn at random, from a stream of its own: the traffic of scene i is the same whatever
    ``sides`` is, only mirrored)."""
    if sides not in SIDES:
        raise ConfigError(f"sides must be one of {', '.join(SIDES)}, got {sides!r}")
    rng = np.random.default_rng(seed)
    side_rng = np.random.default_rng([seed, SIDE_STREAM])
    out = []
    for i in range(count):
        sc = synthetic_scene(rng, i, model, n_cavs, max_gap, cav_body)
        side = {"left": 1, "right": -1}.get(sides) or int(side_rng.choice((1, -1)))
        out.append(dataclasses.replace(sc, target_side=side))
    return out
