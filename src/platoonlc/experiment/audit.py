"""Audit a run as a vehicle engineer would: from its trajectories alone, how the CAVs moved
(:mod:`platoonlc.simulation.motion`), and what a real car would have made of their inputs.

The replay drives each CAV's logged inputs (acceleration and steering, as the planner
commanded them) over its last lane change, open loop from the logged state a second before
it, through the single-track plant with tyres (:mod:`platoonlc.models.plant`), and reports
how far the replayed car strays from the logged path and the largest front slip angle its
tyres needed. A run planned and
simulated with the kinematic bicycle whose lane changes the tyres cannot follow shows it at
once (large slip angles, metres off the path); a run simulated with that plant replays onto
itself up to its own feedback.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from platoonlc.models.plant import STEER, Plant, PlantParams, front_slip_angle
from platoonlc.models.road import Road
from platoonlc.simulation.motion import MotionStats, lane_change_samples, motion_stats

#: A lane change is replayed from this long before 10 % of its lateral move to this long
#: after 90 % of it [s].
REPLAY_BEFORE, REPLAY_AFTER = 1.0, 2.0


@dataclass(frozen=True)
class ReplayResult:
    """One CAV's last lane change, its logged inputs replayed through the tyre plant.

    Attributes:
        cav_index: the CAV [-].
        start_s, end_s: the replayed window [s].
        max_lateral_deviation_m: largest |e_y replayed - e_y logged| in it [m].
        final_lateral_offset_m: e_y replayed minus e_y logged at its end [m].
        max_front_slip_deg: largest |front slip angle| of the replayed car [deg].
    """

    cav_index: int
    start_s: float
    end_s: float
    max_lateral_deviation_m: float
    final_lateral_offset_m: float
    max_front_slip_deg: float


def _lane_change_window(t: np.ndarray, e_y: np.ndarray, offset: float):
    """(first, last) sample of the window around the last lane change in ``e_y``, or
    None if there is none."""
    found = lane_change_samples(e_y, offset)
    if found is None:
        return None
    _, start, end = found
    dt = float(np.median(np.diff(t)))
    return (max(start - int(round(REPLAY_BEFORE / dt)), 0),
            min(end + int(round(REPLAY_AFTER / dt)), t.size - 1))


def replay_through_plant(log: pd.DataFrame, road: Road, params: PlantParams
                         ) -> list[ReplayResult]:
    """Replay the last lane change of every CAV of ``log`` (the run's trajectories) through
    the plant ``params`` (its model taken as ``single_track``), open loop from the logged
    state at the window's start; the CAVs' axles are half their length each (the scenes'
    default). CAVs without a lane change are left out."""
    params = dataclasses.replace(params, model="single_track")
    cav = log[log.role == "cav"]
    out = []
    for i in sorted(int(x) for x in cav.cav_index.dropna().unique()):
        g = cav[cav.cav_index == i].sort_values("t")
        t = g.t.to_numpy()
        if t.size < 2:
            continue
        window = _lane_change_window(t, g.e_y.to_numpy(), road.tl_offset)
        if window is None:
            continue
        k0, k1 = window
        dt = float(np.median(np.diff(t)))
        half = 0.5 * float(g.length.iloc[0])
        states = g[["s", "e_y", "e_psi", "v"]].to_numpy()
        a_log, d_log = g.a.to_numpy(), g.delta.to_numpy()
        plant = Plant(params, [(half, half)], states[k0][:, None],
                      np.array([a_log[k0 - 1] if k0 > 0 else 0.0]))
        plant.x[0][STEER] = float(d_log[k0 - 1]) if k0 > 0 else 0.0
        car = plant.cars[0]
        dev, slip, ey = [0.0], [0.0], float(states[k0, 1])
        for k in range(k0, k1):
            z = plant.step(np.array([[a_log[k]], [d_log[k]]]), road.kappa, dt)
            ey = float(z[1, 0])
            dev.append(abs(ey - states[k + 1, 1]))
            slip.append(abs(front_slip_angle(plant.x[0], car)))
        out.append(ReplayResult(cav_index=i, start_s=round(float(t[k0]), 3),
                                end_s=round(float(t[k1]), 3),
                                max_lateral_deviation_m=round(max(dev), 3),
                                final_lateral_offset_m=round(ey - float(states[k1, 1]), 3),
                                max_front_slip_deg=round(math.degrees(max(slip)), 2)))
    return out


def audit(log: pd.DataFrame, road: Road, params: PlantParams | None = None
          ) -> tuple[MotionStats, list[ReplayResult]]:
    """(the motion of the CAVs from the trajectories, the replay of their inputs)."""
    t = np.sort(log.t.unique())
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.05
    return (motion_stats(log, dt, road.tl_offset),
            replay_through_plant(log, road, params or PlantParams()))


def audit_markdown(title: str, motion: MotionStats, replays: list[ReplayResult]) -> str:
    """The audit as Markdown."""
    lines = [f"# Audit of {title}", "",
             "Motion of the CAVs from the trajectories (emergency events not told apart: the "
             "trajectories do not carry them):", "",
             "| largest longitudinal jerk [m/s³] | hardest braking [m/s²] | largest lateral "
             "acceleration [m/s²] | largest lateral jerk [m/s³] | lane changes, 10-90 % [s] |",
             "|---|---|---|---|---|",
             f"| {motion.max_long_jerk:.2f} | {motion.max_long_decel:.2f} | "
             f"{motion.max_lat_accel:.2f} | {motion.max_lat_jerk:.2f} | "
             + ", ".join("-" if d is None else f"{d:.2f}" for d in motion.lane_change_s)
             + " |", "",
             "Each CAV's last lane change, its inputs replayed open loop through the "
             "single-track plant with tyres:", "",
             "| CAV | window [s] | largest lateral deviation from the logged path [m] | "
             "lateral offset at the end [m] | largest front slip angle [deg] |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.cav_index} | {r.start_s:.2f}-{r.end_s:.2f} | "
              f"{r.max_lateral_deviation_m:.2f} | {r.final_lateral_offset_m:.2f} | "
              f"{r.max_front_slip_deg:.1f} |" for r in replays]
    if not replays:
        lines.append("| - | no CAV changed lanes | | | |")
    return "\n".join(lines) + "\n"
