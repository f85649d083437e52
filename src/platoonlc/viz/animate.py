"""``platoonlc animate``: the bird's-eye view of a run as a GIF or an MP4.

The camera follows the platoon (the mean s of the CAVs), every vehicle is drawn to scale
(one scale for both axes), CAVs numbered and the facilitator outlined, like the replay page.
GIFs are written by Pillow; MP4s by ffmpeg from the ``imageio-ffmpeg`` package (the
``video`` extra: a registry-installed binary, nothing downloaded at run time). A progress bar
shows the rendering.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from platoonlc import progress  # noqa: E402
from platoonlc.errors import ConfigError  # noqa: E402
from platoonlc.fileio import atomic_path  # noqa: E402
from platoonlc.models.road import Road  # noqa: E402
from platoonlc.viz.replay import CAV_COLOURS, NPC_COLOUR  # noqa: E402

#: Length of road in view [m].
VIEW = 90.0


def _writer(fmt: str, fps: int):
    if fmt == "gif":
        return animation.PillowWriter(fps=fps)
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ConfigError("--format mp4 needs ffmpeg: pip install 'platoonlc[video]'") from None
    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])


def animate(log: pd.DataFrame, road: Road, title: str, facilitator: int | None, out: Path,
            fmt: str = "gif", fps: int = 10) -> int:
    """Render the run of ``log`` to ``out``; returns the number of frames."""
    writer = _writer(fmt, fps)
    times = np.unique(log["t"].to_numpy())
    dt = float(times[1] - times[0]) if len(times) > 1 else 0.05
    stride = max(1, int(round(1.0 / (fps * dt))))
    frames = times[::stride]
    by_t = {t: g for t, g in log.groupby("t")}
    lo, hi = road.road_bounds()
    fig, ax = plt.subplots(figsize=(10, 2.6), dpi=100)

    def draw(k: int):
        ax.clear()
        g = by_t[frames[k]]
        cav = g[g["role"] == "cav"]
        mid = float(cav["s"].mean()) if len(cav) else float(g["s"].mean())
        ax.axhspan(lo, hi, color="#d0d0d0", zorder=0)
        for y in (lo, hi):
            ax.axhline(y, color="white", lw=2)
        ax.axhline(0.5 * road.tl_offset, color="white", lw=1.5, ls=(0, (6, 5)))
        for r in g.itertuples(index=False):
            if abs(r.s - mid) > VIEW:
                continue
            is_cav = r.role == "cav"
            c = CAV_COLOURS[(int(r.cav_index) - 1) % len(CAV_COLOURS)] if is_cav else NPC_COLOUR
            fac = is_cav and facilitator is not None and int(r.cav_index) == facilitator
            ax.add_patch(Rectangle((r.s - r.length / 2, r.e_y - r.width / 2), r.length, r.width,
                                   angle=float(np.degrees(r.e_psi)), rotation_point="center",
                                   facecolor=c, edgecolor="black", lw=2.0 if fac else 0.6))
            if is_cav:
                ax.text(r.s, r.e_y, str(int(r.cav_index)), ha="center", va="center",
                        color="white", fontsize=8, weight="bold")
        ax.set_xlim(mid - VIEW / 2, mid + VIEW / 2)
        ax.set_ylim(lo - 1, hi + 1)
        ax.set_aspect("equal")
        ax.set_yticks([0.0, road.tl_offset], ["OL", "TL"])
        ax.set_xlabel("s [m]")
        ax.set_title(f"{title}   t = {frames[k]:.2f} s", fontsize=10, loc="left")
        fig.tight_layout()
        return []

    anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
    with progress.bar(total=len(frames), desc="animate", unit="frame") as bar, \
            atomic_path(out) as tmp:
        anim.save(str(tmp), writer=writer,
                  progress_callback=lambda i, n: bar.update(i + 1 - bar.n))
    plt.close(fig)
    return len(frames)
