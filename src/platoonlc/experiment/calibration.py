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

from platoonlc.config import Config, preset_config  # noqa: E402
from platoonlc.experiment.drivers import drivers_markdown, fit_drivers  # noqa: E402
from platoonlc.fileio import savefig_atomic, write_text_atomic  # noqa: E402
from platoonlc.progress import bar  # noqa: E402
from platoonlc.scenarios.extract import I80_MAIN_LANES, extract_scenes  # noqa: E402
from platoonlc.scenarios.ngsim import Trajectories, read_ngsim  # noqa: E402
from platoonlc.scenarios.scene import Scene  # noqa: E402
from platoonlc.scenarios.synthetic import I80_CAM6, calibrate, synthetic_scenes  # noqa: E402

QUANTILES = (0.1, 0.25, 0.5, 0.75, 0.9)
#: NGSIM's frame interval [s] (10 Hz).
NGSIM_FRAME_S = 0.1
#: The synthetic lane-change rate may differ from the data's by this share (issue 21).
RATE_TOLERANCE = 0.3
#: Synthetic scenes over which calibrate measures the drivers' lane-change rate.
RATE_SCENES = 40


def ngsim_lane_change_rate(traj: Trajectories, lanes=I80_MAIN_LANES,
                           frame_s: float = NGSIM_FRAME_S) -> dict:
    """Lane changes per vehicle-hour in NGSIM data: consecutive frames of a vehicle whose
    lane ids differ, both among ``lanes``, over the vehicle-frames in ``lanes``."""
    t = traj.table[["vehicle", "frame", "lane"]].sort_values(["vehicle", "frame"])
    veh, frame, lane = (t[c].to_numpy() for c in ("vehicle", "frame", "lane"))
    main = np.isin(lane, lanes)
    consecutive = (veh[1:] == veh[:-1]) & (frame[1:] == frame[:-1] + 1)
    change = consecutive & main[1:] & main[:-1] & (lane[1:] != lane[:-1])
    hours = float(main.sum()) * frame_s / 3600.0
    n = int(change.sum())
    return {"lane_changes": n, "vehicle_hours": round(hours, 3),
            "per_vehicle_hour": round(n / hours, 2) if hours else None}


def synthetic_lane_change_rate(scenes: list[Scene], cfg: Config, progress=None) -> dict:
    """Lane changes per vehicle-hour of human drivers (``[traffic]``) on ``scenes``, every
    vehicle a driver (:func:`platoonlc.simulation.traffic_only.simulate_traffic`)."""
    from platoonlc.simulation.traffic_only import simulate_traffic

    n, hours, collisions = 0, 0.0, 0
    for k, sc in enumerate(scenes):
        run = simulate_traffic(sc, cfg)
        n, hours, collisions = (n + run.lane_changes, hours + run.vehicle_hours,
                                collisions + run.collisions)
        if progress:
            progress(k + 1)
    return {"lane_changes": n, "vehicle_hours": round(hours, 3),
            "per_vehicle_hour": round(n / hours, 2) if hours else None,
            "collisions": collisions, "scenes": len(scenes)}


def lane_change_markdown(data: dict, synth: dict) -> str:
    ratio = synth["per_vehicle_hour"] / data["per_vehicle_hour"]
    ok = abs(ratio - 1) <= RATE_TOLERANCE
    return ("| source | lane changes | vehicle-hours | per vehicle-hour |\n|---|---|---|---|\n"
            f"| I-80 (lanes 1-5) | {data['lane_changes']} | {data['vehicle_hours']} | "
            f"{data['per_vehicle_hour']} |\n"
            f"| synthetic, human drivers ({synth['scenes']} scenes) | {synth['lane_changes']} | "
            f"{synth['vehicle_hours']} | {synth['per_vehicle_hour']} |\n\n"
            f"Ratio {ratio:.2f}: {'within' if ok else 'outside'} "
            f"±{RATE_TOLERANCE:.0%}. Collisions among the drivers: {synth['collisions']}.\n")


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
                    n: int = 200, rate_scenes: int = RATE_SCENES,
                    cfg: Config | None = None) -> dict:
    """Fit, compare, write ``model.json``, ``comparison.md`` and ``comparison.png``; the
    drivers' EIDM parameters (:mod:`platoonlc.experiment.drivers`), ``drivers.md`` and
    ``drivers.json``; and
    the human drivers' lane-change rate on ``rate_scenes`` synthetic scenes against the
    data's, ``lane_changes.md`` and ``lane_changes.json`` (0 scenes: not measured)."""
    traj = read_ngsim(data_path, location)
    model = calibrate(traj)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "model.json", model.to_json() + "\n")
    ngsim, _ = extract_scenes(traj, n, np.random.default_rng(0))
    data = scene_samples(ngsim)
    synth = scene_samples(synthetic_scenes(n, 0, model))
    write_text_atomic(out / "comparison.md", comparison_markdown(data, synth, n))
    comparison_plot(data, synth, out / "comparison.png")
    cfg = cfg or preset_config("default")
    fit = fit_drivers(traj)
    write_text_atomic(out / "drivers.json", json.dumps(fit, indent=2) + "\n")
    write_text_atomic(out / "drivers.md", drivers_markdown(
        fit, {k: getattr(cfg.traffic, f"cv_{k}") for k in fit}))
    rates = None
    if rate_scenes > 0:
        rates = {"ngsim": ngsim_lane_change_rate(traj)}
        with bar(total=rate_scenes, desc="lane changes", unit="scene") as b:
            rates["synthetic"] = synthetic_lane_change_rate(
                synthetic_scenes(rate_scenes, 0, model), cfg,
                lambda k: b.update(1))
        rates["ratio"] = round(rates["synthetic"]["per_vehicle_hour"]
                               / rates["ngsim"]["per_vehicle_hour"], 3)
        write_text_atomic(out / "lane_changes.json", json.dumps(rates, indent=2) + "\n")
        write_text_atomic(out / "lane_changes.md",
                          lane_change_markdown(rates["ngsim"], rates["synthetic"]))
    return {"model": json.loads(model.to_json()), "lane_changes": rates, "drivers": fit,
            "embedded_model_matches": json.loads(model.to_json()) == json.loads(
                I80_CAM6.to_json())}
