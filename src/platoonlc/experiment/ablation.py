"""What each deviation from the paper buys and costs: the ablation table.

Every variant is a configuration: the default, the paper preset, the realistic preset, and
the default with one deviation of docs/deviations.md undone by its field. Each variant runs
the same scenes with the same strategies through :func:`run_benchmark` (one resumable store
per variant, ``OUT/<variant>/``), and ``OUT/ablation.md`` / ``ablation.json`` hold one row per
variant: completions, mean completion time, runs with a collision, superset violations,
solver failures and the comfort medians.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from platoonlc.config import Config, apply_overrides, preset_config
from platoonlc.errors import ConfigError
from platoonlc.experiment.report import fmt, results_frame, summarise_results
from platoonlc.experiment.runner import run_benchmark
from platoonlc.fileio import write_text_atomic
from platoonlc.scenarios.scene import Scene


@dataclass(frozen=True)
class Variant:
    """One row of the ablation table.

    Attributes:
        name: short name (also the folder of its runs).
        deviation: the stable name of the item of docs/deviations.md it undoes (its anchor,
            docs/deviations.md#NAME; "" for the presets).
        preset: the preset it starts from.
        overrides: fields set over the preset (the TOML tables as a dict).
    """

    name: str
    deviation: str
    preset: str = "default"
    overrides: dict | None = None

    def config(self, base_overrides: dict | None = None) -> Config:
        cfg = preset_config(self.preset)
        if self.overrides:
            cfg = apply_overrides(cfg, self.overrides)
        return apply_overrides(cfg, base_overrides) if base_overrides else cfg


def _undo(name: str, deviation: str, section: str, **fields) -> Variant:
    return Variant(name, deviation, overrides={section: fields})


#: The variants, in the order of the table.
VARIANTS = (
    Variant("default", ""),
    Variant("per-step", "", preset="per-step"),
    Variant("paper", "", preset="paper"),
    Variant("realistic", "", preset="realistic"),
    _undo("kinematic-plant", "plant", "plant", model="kinematic"),
    _undo("no-lateral-limits", "lateral-limits", "vehicle", lat_accel_max=float("inf"),
          lat_jerk_max=float("inf")),
    _undo("free-steer-accel", "steer-accel", "vehicle", steer_accel_max=float("inf")),
    _undo("no-lc-path", "lc-path", "coordination", lc_duration_s=0.0),
    _undo("comfort-rows", "rss-rows", "planner", safe_distance="comfort"),
    _undo("no-smooth-stop", "smooth-stop", "planner", smooth_stop=False),
    _undo("drive-aborted-plan", "drop-plan-on-abort", "coordination", drop_plan_on_abort=False),
    _undo("lc-tracks-speed-only", "sequence-in-time", "coordination", lc_keeps_slot=False),
    _undo("sequence-after-complete", "sequence-in-time", "coordination",
          sequence_from_crossing=False),
    Variant("slack-c_s-20", "slack-cost", overrides={"planner": {"c_s": 20.0, "c_s_quad": 0.0}}),
    _undo("no-terminal-stop", "terminal-safe-stop", "planner", safe_stop_terminal=False),
    _undo("no-brake-now", "brake-now-row", "planner", safe_stop_now=False),
    _undo("track-v", "lane-speed", "planner", track_lane_speed=False),
    _undo("road-set", "own-lane-set", "planner", lane_set="road"),
    _undo("no-heading-bound", "heading-funnel", "planner", heading_max=float("inf")),
    _undo("gap-on-s", "gap-on-distance-driven", "planner", gap_on_distance_driven=False),
    _undo("free-terminal-steer", "lc-terminal-steer", "planner", lc_terminal_steer=False),
    _undo("no-ol-front-in-lc", "ol-front-in-lc", "coordination", lc_ol_front=False),
    _undo("rates-per-step", "rates-per-step", "vehicle", rate_bounds="per_step"),
    _undo("slots-as-printed", "slots", "coordination", slot_formula="printed"),
    _undo("no-slot-margin", "slots", "coordination", facilitator_margin=0.0),
    _undo("no-slot-hold", "slot-hold", "coordination", hold_slot_after_merge=False),
    _undo("any-merge-order", "merge-front-to-back", "coordination", merge_front_to_back=False),
    _undo("gr-tracks-v_des", "gr-speed-reference", "coordination", gr_speed_ref="v_des"),
    _undo("return-at-once", "hold-after-abort", "coordination", hold_after_abort=False),
    _undo("v_min-1", "v-min-zero", "vehicle", v_min=1.0),
    _undo("followers-at-slots-only", "simultaneous-followers", "coordination",
          simultaneous_followers=False),
    _undo("abort-back-across", "keep-tl-after-crossing", "coordination",
          keep_tl_after_crossing=False),
    _undo("front-in-lane-only", "front-over-plan", "coordination", front_over_plan=False),
    _undo("no-rear-safety", "rear-safety", "coordination", rear_safe_decel=0.0),
    _undo("restart-at-once", "restart-after-abort", "coordination", restart_after_s=0.0),
)
VARIANT_NAMES = tuple(v.name for v in VARIANTS)

#: Comfort medians shown in the table (results.csv column suffixes).
TABLE_COMFORT = ("rms_jerk", "max_lat_accel", "accel_chatter")


def parse_variants(spec: str) -> list[Variant]:
    """``all`` or a comma-separated list of variant names."""
    if spec == "all":
        return list(VARIANTS)
    names = [x.strip() for x in spec.split(",") if x.strip()]
    bad = [x for x in names if x not in VARIANT_NAMES]
    if bad or not names:
        raise ConfigError(f"--variants: unknown {', '.join(bad) or '(none)'}; choose from "
                          f"all, {', '.join(VARIANT_NAMES)}")
    return [v for v in VARIANTS if v.name in names]


def variant_row(variant: Variant, rows, strategies: list[str]) -> dict:
    """The table row of one variant from its stored runs."""
    df = results_frame(rows)
    summary = summarise_results(df, strategies)
    row: dict[str, Any] = {
           "variant": variant.name, "deviation": variant.deviation, "preset": variant.preset,
           "overrides": variant.overrides or {}, "runs": len(df),
           "superset_violations": len(summary.get("passive_only_scenes", [])),
           "strategies": {}}
    for s in strategies:
        r = summary["strategies"][s]
        d = df[df.strategy == s]
        row["strategies"][s] = {
            "completions": r["completions"], "runs": r["runs"],
            "mean_completion_s": r["mean_completion_s"],
            "runs_with_collisions": r["runs_with_collisions"],
            "solver_failures": r["solver_failures"],
            **{f"median_{c}": (round(float(np.median(d[f"comfort_{c}"])), 3)
                               if f"comfort_{c}" in d and len(d) else None)
               for c in TABLE_COMFORT},
        }
    return row


def run_configs(scenes: list[Scene], strategies: list[str], configs: dict[str, Config],
                out: Path, workers: int, resume: bool, row_of, write,
                **benchmark_options) -> list[dict]:
    """Run the same scenes and strategies under each named config, each into its own
    resumable store ``out/<name>/`` (``benchmark_options`` go to :func:`run_benchmark`:
    backend, ray_address, save_trajectories); ``row_of(name, store)`` makes the table line
    of one, ``write(table)`` is called after each (the table so far). Returns the table."""
    out.mkdir(parents=True, exist_ok=True)
    table = []
    for name, cfg in configs.items():
        store = run_benchmark(scenes, strategies, cfg, out / name, workers=workers,
                              resume=resume, **benchmark_options)
        try:
            row = row_of(name, store)
            row["errors"] = len(store.errors())
            table.append(row)
        finally:
            store.close()
        write(table)
    return table


def run_ablation(scenes: list[Scene], strategies: list[str], variants: list[Variant],
                 out: Path, workers: int, base_overrides: dict | None = None,
                 resume: bool = False) -> list[dict]:
    """Run every variant on ``scenes`` and write ``out/ablation.{json,md}``."""
    by_name = {v.name: v for v in variants}

    def write(table):
        write_text_atomic(out / "ablation.json", json.dumps(table, indent=2) + "\n")
        write_text_atomic(out / "ablation.md", ablation_markdown(table, strategies))

    return run_configs(scenes, strategies, {v.name: v.config(base_overrides) for v in variants},
                       out, workers, resume,
                       lambda name, store: variant_row(by_name[name], store.rows(), strategies),
                       write)


def ablation_markdown(table: list[dict], strategies: list[str]) -> str:
    """One row per variant and strategy."""
    lines = ["| variant | deviation undone | strategy | completions | mean time [s] "
             "| collision runs | superset violations | solver failures | median RMS jerk "
             "[m/s³] | median largest lateral acc. [m/s²] | median accel. chatter |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in table:
        for s in strategies:
            r = row["strategies"][s]
            lines.append(
                f"| {row['variant']} | {row['deviation'] or '-'} | {s} | "
                f"{r['completions']} / {r['runs']} | {fmt(r['mean_completion_s'])} | "
                f"{r['runs_with_collisions']} | "
                f"{row['superset_violations'] if s == 'facilitator' else ''} | "
                f"{r['solver_failures']} | {fmt(r['median_rms_jerk'])} | "
                f"{fmt(r['median_max_lat_accel'])} | {fmt(r['median_accel_chatter'], 1)} |")
    return "\n".join(lines) + "\n"
