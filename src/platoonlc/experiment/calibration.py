"""``calibrate``: fit the synthetic traffic model to NGSIM data and compare the scenes.

The comparison is between scenes, not raw frames: scenes drawn from the data by the paper's
rule against synthetic scenes (which apply the same rule), because the rule selects slow,
tight traffic and the comparison must see the same selection.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from platoonlc.fileio import savefig_atomic, write_text_atomic  # noqa: E402
from platoonlc.scenarios.extract import extract_scenes  # noqa: E402
from platoonlc.scenarios.ngsim import read_ngsim  # noqa: E402
from platoonlc.scenarios.scene import Scene  # noqa: E402
from platoonlc.scenarios.synthetic import I80_CAM6, calibrate, synthetic_scenes  # noqa: E402

QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)


def scene_samples(scenes: list[Scene]) -> dict[str, np.ndarray]:
    """Per-lane speeds and bumper gaps, and the CAVs' speeds, pooled over scenes."""
    out: dict[str, list] = {"OL speed [m/s]": [], "TL speed [m/s]": [], "OL gap [m]": [],
                            "TL gap [m]": [], "CAV speed [m/s]": [], "v_des [m/s]": []}
    for sc in scenes:
        for lane in ("OL", "TL"):
            vs = sorted((v for v in sc.vehicles if v.lane == lane), key=lambda v: v.s)
            out[f"{lane} speed [m/s]"] += [v.v for v in vs]
            out[f"{lane} gap [m]"] += [b.s - a.s - 0.5 * (a.length + b.length)
                                       for a, b in zip(vs, vs[1:], strict=False)]
        out["CAV speed [m/s]"] += [c.v for c in sc.cavs]
        out["v_des [m/s]"].append(sc.v_des)
    return {k: np.asarray(v, float) for k, v in out.items()}


def comparison_markdown(data: dict, synth: dict, n: int) -> str:
    qs = " | ".join(f"q{int(q * 100)}" for q in QUANTILES)
    lines = [f"| quantity | source | {qs} |", "|---|---|" + "---|" * len(QUANTILES)]
    for key in data:
        for name, d in (("I-80 scenes", data[key]), ("synthetic", synth[key])):
            vals = " | ".join(f"{x:.2f}" for x in np.quantile(d, QUANTILES))
            lines.append(f"| {key} | {name} | {vals} |")
    return (f"{n} scenes each, drawn with seed 0.\n\n" + "\n".join(lines) + "\n")


def comparison_plot(data: dict, synth: dict, path: Path) -> None:
    keys = list(data)
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5))
    for ax, key in zip(axes.ravel(), keys, strict=False):
        for name, d, style in (("I-80 scenes", data[key], "-"),
                               ("synthetic", synth[key], "--")):
            x = np.sort(d)
            ax.step(x, np.arange(1, x.size + 1) / x.size, style, where="post", label=name)
        ax.set_xlabel(key)
        ax.set_ylabel("ECDF")
        ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle("Scenes from I-80 camera 6 (4:00-4:15 pm) vs synthetic scenes")
    fig.tight_layout()
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)


def run_calibration(data_path: Path, out: Path, location: str | None = None,
                    n: int = 200) -> dict:
    """Fit, compare, write ``model.json``, ``comparison.md`` and ``comparison.png``."""
    traj = read_ngsim(data_path, location)
    model = calibrate(traj)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "model.json", model.to_json() + "\n")
    ngsim, _ = extract_scenes(traj, n, np.random.default_rng(0))
    data = scene_samples(ngsim)
    synth = scene_samples(synthetic_scenes(n, 0, model))
    write_text_atomic(out / "comparison.md", comparison_markdown(data, synth, n))
    comparison_plot(data, synth, out / "comparison.png")
    return {"model": json.loads(model.to_json()),
            "embedded_model_matches": json.loads(model.to_json()) == json.loads(
                I80_CAM6.to_json())}
