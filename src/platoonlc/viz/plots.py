"""Figures in the style of the paper's Fig. 3, written as PNG files."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from platoonlc.fileio import savefig_atomic  # noqa: E402
from platoonlc.models.road import Road  # noqa: E402

MODE_LEVEL = {"LK": 0, "LC": 1, "GR": 2}
CAV_COLOURS = ("tab:orange", "tab:red", "tab:purple", "tab:brown", "tab:pink")
#: Longitudinal window of a snapshot around the platoon [m].
SNAPSHOT_WINDOW = (-45.0, 55.0)


def _plain(text: str) -> str:
    """``text`` shown as it is: a scene id like ``$x$`` is no math for matplotlib."""
    return text.replace("$", r"\$")


def plot_states(log: pd.DataFrame, path: Path, title: str = "") -> None:
    """s, e_y, v, a, delta and mode of each CAV over time (Fig. 3 bottom)."""
    cav = log[log.role == "cav"]
    fig, axes = plt.subplots(6, 1, figsize=(8, 11), sharex=True)
    specs = [("s", "s [m]"), ("e_y", "e_y [m]"), ("v", "v [m/s]"), ("a", "a [m/s²]"),
             ("delta", "δ [rad]")]
    for idx, grp in cav.groupby("cav_index"):
        colour = CAV_COLOURS[(int(idx) - 1) % len(CAV_COLOURS)]
        for ax, (col, _) in zip(axes, specs, strict=False):
            ax.plot(grp.t, grp[col], color=colour, label=f"CAV {int(idx)}")
        axes[5].step(grp.t, grp["mode"].map(MODE_LEVEL), where="post", color=colour)
    for ax, (_, label) in zip(axes, specs, strict=False):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[5].set_yticks(list(MODE_LEVEL.values()), list(MODE_LEVEL.keys()))
    axes[5].set_ylabel("mode")
    axes[5].set_xlabel("t [s]")
    axes[5].grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    if title:
        axes[0].set_title(_plain(title))
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=110)
    plt.close(fig)


def snapshot_times(log: pd.DataFrame, completion_time: float | None) -> list[float]:
    """Four instants: start, facilitator's first LC, first follower LC (or mid), end."""
    ts = np.unique(log.t.to_numpy())
    cav = log[log.role == "cav"]
    t_end = float(completion_time) if completion_time is not None else float(ts[-1])
    lc = cav[cav["mode"] == "LC"]
    t_b = float(lc.t.min()) if len(lc) else t_end / 3
    later = lc[(lc.cav_index != 1) & (lc.t > t_b)]
    t_c = float(later.t.min()) if len(later) else 0.5 * (t_b + t_end)
    picks = [0.0, t_b, t_c, t_end]
    return [float(ts[np.argmin(np.abs(ts - p))]) for p in picks]


def plot_snapshots(log: pd.DataFrame, road: Road, path: Path,
                   completion_time: float | None = None, title: str = "") -> None:
    """Bird's-eye view of both lanes around the platoon at four instants (Fig. 3 top)."""
    times = snapshot_times(log, completion_time)
    fig, axes = plt.subplots(4, 1, figsize=(10, 7.5))
    lo, hi = road.road_bounds()
    for ax, t, tag in zip(axes, times, "abcd", strict=True):
        frame = log[np.isclose(log.t, t)]
        centre = float(frame[frame.cav_index == 1].s.iloc[0])
        x0, x1 = centre + SNAPSHOT_WINDOW[0], centre + SNAPSHOT_WINDOW[1]
        ax.axhspan(lo, hi, color="0.92")
        for y in (lo, hi):
            ax.axhline(y, color="k", lw=1.2)
        ax.axhline(0.5 * road.tl_offset, color="k", lw=0.8, ls="--")
        for row in frame.itertuples():
            if not x0 - 10 < row.s < x1 + 10:
                continue
            is_cav = row.role == "cav"
            colour = CAV_COLOURS[(int(row.cav_index) - 1) % 5] if is_cav else "tab:blue"
            rect = Rectangle((row.s - row.length / 2, row.e_y - row.width / 2), row.length,
                             row.width, angle=np.degrees(row.e_psi), rotation_point="center",
                             facecolor=colour, edgecolor="k", lw=0.6, alpha=0.9)
            ax.add_patch(rect)
            if is_cav:
                ax.text(row.s, row.e_y, str(int(row.cav_index)), ha="center", va="center",
                        fontsize=7, color="w", weight="bold")
        ax.set_xlim(x0, x1)
        ax.set_ylim(lo - 0.5, hi + 0.5)
        ax.set_aspect("equal")
        ax.set_yticks([0.0, road.tl_offset], ["OL", "TL"])
        ax.set_title(f"({tag}) t = {t:.2f} s", fontsize=9, loc="left")
    axes[-1].set_xlabel("s [m]")
    if title:
        fig.suptitle(_plain(title))
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=110)
    plt.close(fig)
