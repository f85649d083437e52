"""``replay.html``: one self-contained page to watch a run in any browser, from disk.

All data and script are inline (nothing is fetched): the road with its lane markings, every
vehicle to scale and coloured by role (CAVs numbered, the facilitator ringed, a CAV changing
lanes with its virtual vehicle dashed in the TL, each CAV's executed plan where the run
recorded plans), a human driver drawn in its own colour while it changes lanes, play /
pause / step / speed, a time slider, a camera that follows the platoon, and linked
time-series panels (v, a, e_y and mode of each CAV) with a time axis, a cursor at the
current time, the human drivers' lane changes shaded, and a click that jumps to the time
clicked. The road is drawn straightened (s along the page, e_y across it).

The data are packed: positions in centimetres and angles in milliradians as integers, one
array per vehicle, so that a 25-s run of 80 vehicles at 20 Hz stays well under a megabyte
or two. The page exposes its state as ``window.replay`` (time, frame, playing, and the
positions on screen), which the browser test reads.
"""

from __future__ import annotations

import importlib.resources
import json
from pathlib import Path

import numpy as np
import pandas as pd

from platoonlc.fileio import write_text_atomic
from platoonlc.models.road import Road

#: Every how many plan points one is kept in the page (a plan has N + 1 = 41).
PLAN_STRIDE = 4
#: Colours of the CAVs by index (1-based, cycled), of the NPCs, and the facilitator ring.
CAV_COLOURS = ("#ff7f0e", "#d62728", "#9467bd", "#2ca02c", "#8c564b", "#e377c2")
NPC_COLOUR = "#4682b4"
#: Colour of a human driver while it changes lanes.
NPC_LC_COLOUR = "#e6ab02"
#: A human driver whose centre is this far from the nearest lane centre is drawn as
#: changing lanes [m] (lane keeping stays within centimetres of it).
NPC_LC_MARK_Y = 0.3


def npc_lane_changes(e_y: np.ndarray, lanes: tuple[float, ...]) -> list[list[int]]:
    """[first frame, last frame] of each stretch of frames in which a vehicle's centre is
    off the nearest lane centre by more than :data:`NPC_LC_MARK_Y` (``e_y`` per frame)."""
    centres = np.asarray(lanes, float)
    off = np.min(np.abs(np.asarray(e_y, float)[:, None] - centres), axis=1) > NPC_LC_MARK_Y
    edges = np.diff(np.concatenate(([0], off.astype(np.int8), [0])))
    return [[int(a), int(b) - 1] for a, b in zip(np.flatnonzero(edges == 1),
                                                 np.flatnonzero(edges == -1), strict=True)]


def _ints(x, scale: float) -> list[int]:
    return np.round(np.asarray(x, float) * scale).astype(np.int64).tolist()


def replay_data(log: pd.DataFrame, road: Road, title: str, facilitator: int | None,
                completion_s: float | None, plans: dict | None = None) -> dict:
    """The packed data of the page from a run's log (``trajectories.csv``).

    Args:
        log: one row per vehicle and step (the columns of ``trajectories.csv``).
        road: the run's road (lane width, the side of the TL).
        title: the page title.
        facilitator: cav_index of the facilitator (None if the strategy has none).
        completion_s: when the platoon completed (None if not).
        plans: {cav_index: array (steps, N+1, 2) of the planned (s, e_y)}, if recorded.
    """
    log = log.sort_values(["t", "vehicle_id"], kind="stable")
    times = np.unique(log["t"].to_numpy())
    vehicles: list[dict] = []
    tracks: list = []
    series: dict = {}
    for vid, g in log.groupby("vehicle_id", sort=False):  # in the order of the first step
        row = g.iloc[0]
        cav = None if pd.isna(row["cav_index"]) else int(row["cav_index"])
        vehicles.append({"id": int(vid), "cav": cav, "length": float(row["length"]),
                         "width": float(row["width"])})
        d = g.set_index("t").reindex(times)
        if cav is None:
            lc = npc_lane_changes(d["e_y"].ffill().bfill().to_numpy(), (0.0, road.tl_offset))
            if lc:
                vehicles[-1]["lc"] = lc
        tracks.append({"s": _ints(d["s"].ffill(), 100), "y": _ints(d["e_y"].ffill(), 100),
                       "psi": _ints(d["e_psi"].ffill(), 1000)})
        if cav is not None:
            series[str(cav)] = {"v": _ints(d["v"].ffill(), 100),
                                "a": _ints(d["a"].ffill(), 100),
                                "y": _ints(d["e_y"].ffill(), 100),
                                "mode": d["mode"].fillna("").astype(str).tolist()}
    lo, hi = road.road_bounds()
    out = {"title": title, "dt": float(times[1] - times[0]) if len(times) > 1 else 0.05,
           "t0": float(times[0]), "frames": len(times), "lane_width": road.lane_width,
           "tl": road.tl_offset, "road": [lo, hi], "facilitator": facilitator,
           "completion": completion_s, "vehicles": vehicles, "tracks": tracks,
           "series": series, "colours": list(CAV_COLOURS), "npc_colour": NPC_COLOUR,
           "npc_lc_colour": NPC_LC_COLOUR, "plans": None}
    if plans:
        # A step without a plan (a failed solve: the plan is NaN) draws none.
        out["plans"] = {str(k): [[_ints(p[::PLAN_STRIDE, 0], 100), _ints(p[::PLAN_STRIDE, 1], 100)]
                                 if np.isfinite(p[:, :2]).all() else None
                                 for p in arr] for k, arr in plans.items()}
    return out


def write_replay(path: Path, data: dict) -> None:
    """Write the page with ``data`` (:func:`replay_data`) inline."""
    blob = json.dumps(data, separators=(",", ":"))
    # The data sit in a script element: "</" must not end it early.
    blob = blob.replace("</", "<\\/")
    title = (data["title"].replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;"))
    write_text_atomic(path, _page().replace("__TITLE__", title).replace("__DATA__", blob))


def _page() -> str:
    """The page template (``replay.html`` beside this module; ``__TITLE__`` and
    ``__DATA__`` are filled in)."""
    return importlib.resources.files("platoonlc.viz").joinpath("replay.html").read_text(
        encoding="utf-8")
