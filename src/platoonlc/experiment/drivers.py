"""``calibrate``: how the drivers of an NGSIM file differ, parameter by parameter of EIDM.

Each EIDM parameter has a regime in which it shows directly, and each driver's value is
read there (a microscopic estimate from the parameters' definitions, not a least-squares
fit of whole trajectories):

* **s0**, the gap at standstill: the median bumper gap of a driver's frames below
  :data:`STOPPED_V` behind a leader in its lane (drivers with :data:`MIN_STOPPED` such
  frames).
* **T**, the time headway: the median of (gap - s0) / v over a driver's steady car-following
  frames (speed above :data:`STEADY_V_MIN`, closing speed and acceleration near 0), s0 the
  drivers' median standstill gap (drivers with :data:`MIN_STEADY` such frames).
* **a** and **b**: the 95th percentiles of a driver's acceleration and of its deceleration
  (drivers with :data:`MIN_FRAMES` frames), the acceleration the 1-s moving average of the
  speed's central difference.
* **v0** is not read: in the congested I-80 afternoon almost nobody drives free.

The spread across drivers of a per-driver estimate is partly estimation noise. The
**split-half** figure separates the two: each driver's frames are cut into their first and
second halves, the estimate is made on each, and the covariance of the two halves' logs over
drivers is the between-driver variance of the log (the noise of the halves is independent),
reported as the coefficient of variation of a lognormal with that variance, beside the
halves' correlation. A parameter whose halves do not correlate is set by the traffic a
driver meets, not by the driver. (Both halves of a 30-60 s track share much of its traffic,
so the split-half spread is an upper bound of the drivers' own.)

Lengths: where the file records none (the shared camera-6 file), every vehicle has
:data:`platoonlc.scenarios.ngsim.DEFAULT_LENGTH`, which biases each gap by the difference
of the real lengths from it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from platoonlc.scenarios.extract import I80_MAIN_LANES
from platoonlc.scenarios.ngsim import FRAME_S, Trajectories
from platoonlc.traffic.eidm import EIDMParams

#: A driver below this speed is stopped [m/s].
STOPPED_V = 0.5
#: Steady car following: faster than this [m/s] ...
STEADY_V_MIN = 3.0
#: ... closing on its leader slower than this [m/s] ...
STEADY_DV = 0.5
#: ... accelerating less than this [m/s^2] ...
STEADY_ACC = 0.3
#: ... with a bumper gap below this [m] (a leader it follows).
STEADY_GAP_MAX = 60.0
#: Frames a driver needs: stopped, steady, all.
MIN_STOPPED, MIN_STEADY, MIN_FRAMES = 5, 20, 150
#: Frames of the moving average over the acceleration (1.1 s).
SMOOTH_FRAMES = 11
#: The quantile of a driver's accelerations that is its a (and of decelerations, its b).
ACC_QUANTILE = 0.95
#: The parameters estimated.
PARAMETERS = ("s0", "T", "a", "b")


def driver_frames(traj: Trajectories, lanes=I80_MAIN_LANES) -> pd.DataFrame:
    """One row per vehicle and frame in ``lanes``: speed, its leader's bumper gap and the
    closing speed (NaN without a leader), and the smoothed acceleration; sorted by
    vehicle and frame."""
    t = traj.table[traj.table["lane"].isin(lanes)]
    t = t.sort_values(["frame", "lane", "s"], kind="stable").reset_index(drop=True)
    f, lane = t["frame"].to_numpy(), t["lane"].to_numpy()
    s, v, length = (t[c].to_numpy(float) for c in ("s", "v", "length"))
    has = np.zeros(len(t), bool)
    has[:-1] = (f[1:] == f[:-1]) & (lane[1:] == lane[:-1])
    lead = np.where(has, np.arange(len(t)) + 1, 0)
    gap = np.where(has, s[lead] - s - 0.5 * (length + length[lead]), np.nan)
    dv = np.where(has, v - v[lead], np.nan)
    out = pd.DataFrame({"vehicle": t["vehicle"].to_numpy(), "frame": f, "v": v, "gap": gap,
                        "dv": dv}).sort_values(["vehicle", "frame"], kind="stable")
    out = out.reset_index(drop=True)
    veh, fr, vv = (out[c].to_numpy() for c in ("vehicle", "frame", "v"))
    # the speed's central difference within a vehicle's consecutive frames
    acc = np.full(len(out), np.nan)
    same_prev = np.zeros(len(out), bool)
    same_prev[1:] = (veh[1:] == veh[:-1]) & (fr[1:] == fr[:-1] + 1)
    same_next = np.zeros(len(out), bool)
    same_next[:-1] = same_prev[1:]
    both = same_prev & same_next
    i = np.flatnonzero(both)
    acc[i] = (vv[i + 1] - vv[i - 1]) / (2 * FRAME_S)
    out["acc"] = (pd.Series(acc).groupby(out["vehicle"].to_numpy())
                  .transform(lambda x: x.rolling(SMOOTH_FRAMES, center=True,
                                                 min_periods=SMOOTH_FRAMES // 2).mean())
                  .to_numpy())
    return out


def _per_driver(frames: pd.DataFrame, s0_all: float | None = None) -> dict[str, pd.DataFrame]:
    """{parameter: frames of the regime it shows in, with the column ``x`` to reduce}."""
    stopped = frames[(frames["v"] < STOPPED_V) & (frames["gap"] > 0)]
    stopped = stopped.assign(x=stopped["gap"])
    if s0_all is None:
        per = _estimates(stopped, MIN_STOPPED, np.median)
        s0_all = float(np.median(per)) if per.size else EIDMParams().s0
    steady = frames[(frames["v"] > STEADY_V_MIN) & (frames["dv"].abs() < STEADY_DV)
                    & (frames["acc"].abs() < STEADY_ACC) & (frames["gap"] > 0)
                    & (frames["gap"] < STEADY_GAP_MAX)]
    counts = frames.groupby("vehicle").size()
    long = frames[frames["vehicle"].isin(counts[counts >= MIN_FRAMES].index)
                  & frames["acc"].notna()]
    return {"s0": (stopped, MIN_STOPPED, np.median),
            "T": (steady.assign(x=(steady["gap"] - s0_all) / steady["v"]), MIN_STEADY,
                  np.median),
            "a": (long.assign(x=long["acc"]), MIN_FRAMES,
                  lambda x: np.quantile(x, ACC_QUANTILE)),
            "b": (long.assign(x=-long["acc"]), MIN_FRAMES,
                  lambda x: np.quantile(x, ACC_QUANTILE))}


def _estimates(df: pd.DataFrame, min_n: int, stat) -> np.ndarray:
    sizes = df.groupby("vehicle").size()
    keep = df[df["vehicle"].isin(sizes[sizes >= min_n].index)]
    vals = keep.groupby("vehicle")["x"].agg(stat).to_numpy(float)
    return vals[vals > 0]


def _halves(df: pd.DataFrame, min_n: int, stat) -> np.ndarray:
    """(first half, second half) estimates of the drivers whose halves have at least
    max(min_n / 2, MIN_STOPPED) frames each."""
    per_half = max(min_n // 2, MIN_STOPPED)
    rows = []
    for _, g in df.groupby("vehicle"):
        x = g["x"].to_numpy(float)
        if x.size < 2 * per_half:
            continue
        h = x.size // 2
        rows.append((stat(x[:h]), stat(x[h:])))
    out = np.array(rows, float).reshape(-1, 2)
    return out[(out > 0).all(axis=1)]


def _lognormal_cv(var_log: float) -> float:
    return float(np.sqrt(np.expm1(max(var_log, 0.0))))


def fit_drivers(traj: Trajectories, lanes=I80_MAIN_LANES) -> dict:
    """Per parameter: drivers, median, mean, p10, p90, the coefficient of variation of the
    per-driver estimates (as a lognormal's), and the split-half figures (module
    docstring); with the paper's value beside."""
    frames = driver_frames(traj, lanes)
    paper = EIDMParams()
    out = {}
    for name, (df, min_n, stat) in _per_driver(frames).items():
        x = _estimates(df, min_n, stat)
        h = _halves(df, min_n, stat)
        row = {"paper": getattr(paper, name), "drivers": int(x.size)}
        if x.size:
            row.update(median=round(float(np.median(x)), 3), mean=round(float(x.mean()), 3),
                       p10=round(float(np.quantile(x, 0.1)), 3),
                       p90=round(float(np.quantile(x, 0.9)), 3),
                       cv=round(_lognormal_cv(float(np.var(np.log(x)))), 3))
        if len(h) >= 3:
            lh = np.log(h)
            row.update(split_half_drivers=int(len(h)),
                       split_half_corr=round(float(np.corrcoef(lh.T)[0, 1]), 3),
                       split_half_cv=round(_lognormal_cv(float(np.cov(lh.T)[0, 1])), 3))
        out[name] = row
    return out


def drivers_markdown(fit: dict, assumed: dict[str, float]) -> str:
    """The fit as a table, beside the paper's value and the spread the human drivers of
    ``[traffic]`` are drawn with (``assumed``: {parameter: cv})."""
    def f(x):
        return "-" if x is None else f"{x:g}"
    lines = ["| parameter | paper (Table 2) | drivers | median | p10 / p90 | CV of the "
             "estimates | split-half: drivers, correlation, CV | CV drawn ([traffic]) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, r in fit.items():
        lines.append(f"| {name} | {f(r['paper'])} | {r['drivers']} | {f(r.get('median'))} | "
                     f"{f(r.get('p10'))} / {f(r.get('p90'))} | {f(r.get('cv'))} | "
                     f"{f(r.get('split_half_drivers'))}, {f(r.get('split_half_corr'))}, "
                     f"{f(r.get('split_half_cv'))} | {f(assumed.get(name))} |")
    return ("Each driver's EIDM parameters read where they show (platoonlc/experiment/"
            "drivers.py): s0 from its standstill gaps, T from its steady car following, a and "
            "b from its 95th-percentile acceleration and deceleration. The split-half "
            "correlation says whether a parameter belongs to the driver (halves agree) or to "
            "the traffic it meets (they do not).\n\n" + "\n".join(lines) + "\n")
