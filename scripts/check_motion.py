"""Check the CAVs' motion of saved runs yourself, from their trajectories alone.

Reads ``trajectories.csv`` of run folders (``platoonlc simulate`` / ``demo``) or the
Parquet files of a benchmark saved with ``--save-trajectories`` and computes, per run and
without any code of the package:

* longitudinal jerk, the second *forward* difference of the speed column at the log's own
  rate (20 Hz), not smoothed;
* lateral acceleration ``(v_x a_y - v_y a_x) / |v|`` from x, y (central differences) and
  the lateral jerk, its forward difference;
* the 10-90 % lane-change time of each CAV from ``e_y``.

It leaves out the first and last three samples of each CAV (one-sided differences) and,
given ``--skip-emergency``, the steps where a CAV braked harder than ``--emergency`` m/s^2
(the emergency layer) and the following second. Prints one line per run and the maxima;
``--csv FILE`` writes the per-run figures.

    python scripts/check_motion.py out/demo/facilitator out/demo/passive
    python scripts/check_motion.py out/bench --skip-emergency
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

EDGE = 3  #: samples left out at either end of a CAV's log
SETTLE_S = 1.0  #: left out after an emergency braking [s]


def _runs(paths: list[Path]):
    for p in paths:
        if (p / "trajectories.csv").is_file():
            yield p.name, pd.read_csv(p / "trajectories.csv")
        elif p.is_dir():
            for f in sorted(p.rglob("*.parquet")):
                yield f.stem, pd.read_parquet(f)
        elif p.suffix == ".parquet":
            yield p.stem, pd.read_parquet(p)
        else:
            yield p.stem, pd.read_csv(p)


def lane_change_time(t: np.ndarray, e_y: np.ndarray, width: float) -> float | None:
    """10-90 % time [s] of the last move of e_y by about a lane ``width`` [m]."""
    lo, hi = float(np.min(e_y)), float(np.max(e_y))
    if hi - lo < 0.5 * width:
        return None
    frac = (e_y - e_y[0]) / ((hi if abs(hi - e_y[0]) > abs(lo - e_y[0]) else lo) - e_y[0])
    try:
        t10 = t[np.nonzero(frac >= 0.1)[0][0]]
        t90 = t[np.nonzero(frac >= 0.9)[0][0]]
    except IndexError:
        return None
    return float(t90 - t10)


def check(log: pd.DataFrame, skip_emergency: bool, emergency: float) -> dict:
    cav = log[log.role == "cav"]
    out = {"long_jerk": 0.0, "lat_accel": 0.0, "lat_jerk": 0.0, "lane_change_s": []}
    for _, g in cav.groupby("cav_index"):
        g = g.sort_values("t")
        t = g.t.to_numpy()
        if t.size < 2 * EDGE + 3:
            continue
        dt = float(t[1] - t[0])
        keep = np.ones(t.size, bool)
        keep[:EDGE] = keep[-EDGE:] = False
        if skip_emergency:
            for k in np.nonzero(g.a.to_numpy() < -emergency)[0]:
                keep[max(k - EDGE, 0):k + int(round(SETTLE_S / dt)) + EDGE] = False
        v = g.v.to_numpy()
        jerk = np.diff(v, 2) / dt**2  # forward: sample k from k, k+1, k+2
        x, y = g.x.to_numpy(), g.y.to_numpy()
        vx, vy = np.gradient(x, dt), np.gradient(y, dt)
        ax, ay = np.gradient(vx, dt), np.gradient(vy, dt)
        speed = np.maximum(np.hypot(vx, vy), 0.5)
        lat = (vx * ay - vy * ax) / speed
        lat_jerk = np.diff(lat) / dt
        ok2 = keep[:-2] & keep[1:-1] & keep[2:]
        ok1 = keep[:-1] & keep[1:]
        out["long_jerk"] = max(out["long_jerk"], float(np.abs(jerk[ok2]).max(initial=0)))
        out["lat_accel"] = max(out["lat_accel"], float(np.abs(lat[keep]).max(initial=0)))
        out["lat_jerk"] = max(out["lat_jerk"], float(np.abs(lat_jerk[ok1]).max(initial=0)))
        lc = lane_change_time(t, g.e_y.to_numpy(), float(g.width.iloc[0]) + 1.8)
        if lc is not None:
            out["lane_change_s"].append(round(lc, 3))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("paths", nargs="+", type=Path)
    ap.add_argument("--skip-emergency", action="store_true")
    ap.add_argument("--emergency", type=float, default=3.05,
                    help="commanded braking beyond which a step is an emergency [m/s^2]")
    ap.add_argument("--csv", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = []
    for name, log in _runs(args.paths):
        r = check(log, args.skip_emergency, args.emergency)
        rows.append({"run": name, **r})
        print(f"{name}: long. jerk {r['long_jerk']:.2f} m/s^3, lat. acc. "
              f"{r['lat_accel']:.2f} m/s^2, lat. jerk {r['lat_jerk']:.2f} m/s^3, "
              f"lane changes {r['lane_change_s']} s")
    if not rows:
        print("no trajectories found", file=sys.stderr)
        return 2
    df = pd.DataFrame(rows)
    lcs = [x for xs in df.lane_change_s for x in xs]
    print(f"\n{len(df)} runs: largest long. jerk {df.long_jerk.max():.2f}, lat. acc. "
          f"{df.lat_accel.max():.2f}, lat. jerk {df.lat_jerk.max():.2f}; lane changes: "
          f"{len(lcs)}, median {np.median(lcs) if lcs else float('nan'):.2f} s")
    if args.csv:
        df.to_csv(args.csv, index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
