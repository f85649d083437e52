"""Benchmark report: results.csv, summary.json, summary.md (Table 3) and completion_times.png.

Table 3 of the paper counts, per strategy, the runs in which every CAV completed the lane
change and the mean completion time over those runs; it adds that the facilitator completed
in every scene the baseline completed (the superset check). Here the table also carries
collisions and solver failures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from platoonlc.coordination.strategies import PAPER_STRATEGIES  # noqa: E402
from platoonlc.experiment.stats import mcnemar_exact  # noqa: E402
from platoonlc.fileio import savefig_atomic, write_text_atomic  # noqa: E402

#: Comfort figures of a run (results.csv columns ``comfort_<name>``) with their units, as
#: the report shows their distribution over the runs of each strategy.
COMFORT_FIGURES = {"max_jerk": "largest jerk [m/s³]", "rms_jerk": "RMS jerk [m/s³]",
                   "max_steer_rate": "largest steering rate [rad/s]",
                   "max_lat_accel": "largest lateral acceleration [m/s²]",
                   "accel_reversals": "acceleration reversals > threshold [-]",
                   "accel_chatter": "acceleration chatter (reversals < 0.25 s apart) [-]",
                   "steer_chatter": "steering chatter (reversals < 0.25 s apart) [-]"}
#: Motion figures from the trajectories (summary.motion; simulation/motion.py).
MOTION_FIGURES = {"max_long_jerk": "largest longitudinal jerk [m/s³]",
                  "max_long_decel": "hardest braking [m/s²]",
                  "max_lat_accel": "largest lateral acceleration [m/s²]",
                  "max_lat_jerk": "largest lateral jerk [m/s³]"}
#: Quantiles of the comfort distribution in summary.json and summary.md.
COMFORT_QUANTILES = {"median": 50, "p90": 90, "max": 100}

#: Colours of the strategies in the figures: the paper's two fixed, the others in turn.
STRATEGY_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink",
                    "tab:olive", "tab:cyan", "tab:gray", "tab:orange")

#: NPC braking harder than this counts as hard braking in the report [m/s^2] (the EIDM's
#: comfortable deceleration is 1.5-2; 4 is an emergency stop's beginning).
HARD_BRAKE = 4.0

#: The paper's Table 3 (200 NGSIM I-80 scenes).
PAPER_TABLE3 = {"passive": {"completions": 27, "mean_completion_s": 12.20},
                "facilitator": {"completions": 57, "mean_completion_s": 12.64}}


def _flatten(summary: dict) -> dict:
    row: dict[str, Any] = {}
    for k, v in summary.items():
        if k in ("collision_pairs", "mode_time_s"):
            row[k] = json.dumps(v)
        elif k == "first_collision":
            for sk in ("t", "rear_id", "front_id", "at_fault_id", "cut_in", "cav_at_fault",
                       "closing_speed"):
                row[f"first_collision_{sk}"] = None if v is None else v.get(sk)
        elif k == "cav_completion_s":
            for i, t in enumerate(v, start=1):
                row[f"cav{i}_completion_s"] = t
        elif k == "faults":
            row["faults_v2v_sent"] = v.get("v2v_sent", 0)
            row["faults_v2v_lost"] = v.get("v2v_lost", 0)
            row["faults_hard_brakes"] = json.dumps(v.get("hard_brakes", []))
        elif k in ("solver", "comfort", "traffic", "motion"):
            for sk, sv in v.items():
                row[f"{k}_{sk}"] = json.dumps(sv) if isinstance(sv, (list, dict)) else sv
        else:
            row[k] = v
    return row


#: The columns of a results frame that the report reads even when there is no run.
EMPTY_COLUMNS = ["scene_index", "scene_id", "strategy", "completed", "completion_time_s",
                 "collisions", "collisions_cav_at_fault", "solver_failures", "solver_solves",
                 "solver_median_ms"]


#: The columns of a results frame (results.csv) that measure the machine, not the run:
#: they differ between two runs of the same job.
TIME_COLUMNS = ("wall_s", "solver_median_ms", "solver_p99_ms")


def results_frame(rows: list[tuple[int, str, str, dict]]) -> pd.DataFrame:
    """One row per (scene, strategy): the scene index and id plus every summary metric."""
    recs = []
    for index, scene_id, strategy, summary in rows:
        rec = {"scene_index": index, "scene_id": scene_id}
        rec.update(_flatten({**summary, "strategy": strategy}))
        recs.append(rec)
    if not recs:  # every run failed: the columns the report reads, no rows
        return pd.DataFrame(columns=EMPTY_COLUMNS)
    df = pd.DataFrame(recs)
    if "facilitator" in df:  # the facilitator's CAV index, empty without one: not 1.0
        df["facilitator"] = df["facilitator"].astype("Int64")
    return df.sort_values(["scene_index", "strategy"], kind="stable").reset_index(drop=True)


def summarise_results(df: pd.DataFrame, strategies: list[str]) -> dict:
    """Per-strategy Table-3 figures and the paired superset check."""
    out: dict = {"scenes": int(df["scene_index"].nunique()) if not df.empty else 0,
                 "strategies": {}}
    for s in strategies:
        d = df[df["strategy"] == s]
        done = d[d["completed"].astype(bool)]
        times = done["completion_time_s"].astype(float)
        out["strategies"][s] = {
            "runs": int(len(d)),
            "completions": int(len(done)),
            "mean_completion_s": round(float(times.mean()), 3) if len(done) else None,
            "median_completion_s": round(float(times.median()), 3) if len(done) else None,
            "runs_with_collisions": int((d["collisions"] > 0).sum()),
            "collisions": int(d["collisions"].sum()),
            "solver_failures": int(d["solver_failures"].sum()),
            "solves": int(d["solver_solves"].sum()),
            "median_solve_ms": round(float(d["solver_median_ms"].median()), 3) if len(d) else None,
            "comfort": comfort_distribution(d),
            "motion": motion_distribution(d),
            "traffic": traffic_figures(d),
        }
    _paired_figures(df, strategies, out)
    if set(PAPER_STRATEGIES) <= set(strategies):
        comp = df.pivot_table(index="scene_id", columns="strategy", values="completed",
                              aggfunc="first")
        if set(PAPER_STRATEGIES) <= set(comp.columns):
            only_passive = comp.index[comp["passive"].astype(bool)
                                      & ~comp["facilitator"].astype(bool)]
            out["passive_only_scenes"] = sorted(str(x) for x in only_passive)
            out["facilitator_superset"] = len(only_passive) == 0
            # The paper's pair of the dominance table, named for Table 3's line.
            out["facilitator_only_completions"] = out["dominance"]["facilitator"]["passive"]
            out["mcnemar_p"] = out["dominance_p"]["facilitator"]["passive"]
    return out


def traffic_figures(runs: pd.DataFrame) -> dict:
    """What the runs cost the NPCs (:class:`TrafficStats`): mean delay, the hardest braking
    (p90 and max over the runs) and the smallest CAV-NPC TTC (empty for old stores)."""
    if "traffic_npc_delay_s" not in runs or runs["traffic_npc_delay_s"].isna().all():
        return {}
    delay = runs["traffic_npc_delay_s"].astype(float)
    brake = runs["traffic_npc_max_brake"].astype(float)
    ttc = runs["traffic_min_ttc_cav_npc_s"].astype(float).dropna()
    out: dict[str, Any] = {"npc_delay_mean_s": round(float(delay.mean()), 3),
           "npc_brake_p90": round(float(np.percentile(brake, 90)), 3),
           "npc_brake_max": round(float(brake.max()), 3),
           "runs_npc_hard_braking": int((brake > HARD_BRAKE).sum()),
           "min_ttc_cav_npc_s": round(float(ttc.min()), 3) if len(ttc) else None}
    # The human drivers' lane changes (traffic.model = "human") and cut-ins.
    for name in ("npc_lane_changes", "cut_ins_ahead_of_cav", "cut_ins_between_cavs"):
        col = f"traffic_{name}"
        if col in runs:
            out[name] = int(runs[col].fillna(0).astype(int).sum())
    if "traffic_cut_ins_between_cavs" in runs:
        out["runs_with_cut_in_between_cavs"] = int(
            (runs["traffic_cut_ins_between_cavs"].fillna(0).astype(int) > 0).sum())
    # Replayed NGSIM tracks (traffic.npc).
    if "traffic_replay" in runs and runs["traffic_replay"].notna().any():
        reps = [json.loads(c) for c in runs["traffic_replay"].dropna()]
        out["replay"] = {k: int(sum(r.get(k, 0) for r in reps)) for k in (
            "tracks", "replayed_to_the_end", "released_track_ended", "released_reacted",
            "released_behind_model", "recorded_lane_changes")}
    return out


def _paired_figures(df: pd.DataFrame, strategies: list[str], out: dict) -> None:
    """Pairwise dominance (scenes one strategy completes that another does not), with the
    exact McNemar p-value of each pair, and the NPC delay each strategy adds to the passive
    baseline's on the same scenes."""
    if len(strategies) < 2 or df.empty:
        return
    comp = df.pivot_table(index="scene_id", columns="strategy", values="completed",
                          aggfunc="first").astype(bool)
    names = [s for s in strategies if s in comp.columns]
    out["dominance"] = {a: {b: int((comp[a] & ~comp[b]).sum()) for b in names if b != a}
                        for a in names}
    dom = out["dominance"]
    out["dominance_p"] = {a: {b: mcnemar_exact(dom[a][b], dom[b][a]) for b in dom[a]}
                          for a in names}
    if "passive" in names and "traffic_npc_delay_s" in df:
        delay = df.pivot_table(index="scene_id", columns="strategy",
                               values="traffic_npc_delay_s", aggfunc="first")
        for s in names:
            both = delay[[s]].assign(base=delay["passive"]).dropna()
            if len(both) and out["strategies"][s].get("traffic"):
                out["strategies"][s]["traffic"]["npc_delay_vs_passive_s"] = round(
                    float((both[s] - both["base"]).mean()), 3)


def _quantiles(column: pd.Series) -> dict:
    """{median, p90, max} (COMFORT_QUANTILES) of a column over the runs that have it."""
    x = column.dropna().astype(float).to_numpy()
    return {q: round(float(np.percentile(x, p)), 3) for q, p in COMFORT_QUANTILES.items()}


def comfort_distribution(runs: pd.DataFrame) -> dict:
    """{figure: {median, p90, max}} of the comfort figures over ``runs`` (empty if the runs
    carry none, e.g. a store written before comfort was measured)."""
    out = {}
    for name in COMFORT_FIGURES:
        col = f"comfort_{name}"
        if col not in runs or runs[col].isna().all():
            continue
        out[name] = _quantiles(runs[col])
    return out


def motion_distribution(runs: pd.DataFrame) -> dict:
    """{figure: {median, p90, max}} of the motion figures over ``runs`` (outside emergency
    events), the median and the shortest 10-90 % lane change over every CAV's lane change
    [s], and the runs in which the emergency layer braked; empty for stores without them."""
    if "motion_max_lat_accel" not in runs or runs["motion_max_lat_accel"].isna().all():
        return {}
    out: dict[str, Any] = {}
    for name in MOTION_FIGURES:
        out[name] = _quantiles(runs[f"motion_{name}"])
    lcs = [d for cell in runs["motion_lane_change_s"].dropna()
           for d in json.loads(cell) if d is not None]
    out["lane_changes"] = len(lcs)
    out["lane_change_median_s"] = round(float(np.median(lcs)), 3) if lcs else None
    out["lane_change_min_s"] = round(float(np.min(lcs)), 3) if lcs else None
    out["runs_with_emergency"] = int((runs["aeb_steps"].astype(int) > 0).sum())
    return out


def fmt(x: float | None, nd: int = 2) -> str:
    """``x`` with ``nd`` decimals for the reports' tables, "-" for None or NaN."""
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def summary_markdown(summary: dict, title: str, source: str) -> str:
    """Table 3 with the paper's figures beside it."""
    lines = [f"# {title}", "", f"Source: {source}; {summary['scenes']} scenes.",
             f"Faults injected: {summary.get('faults', 'none')}.", "",
             "| strategy | completions | mean completion time [s] | median [s] "
             "| paper: completions | paper: mean [s] | runs with collisions "
             "| solver failures |",
             "|---|---|---|---|---|---|---|---|"]
    for s, r in summary["strategies"].items():
        paper = PAPER_TABLE3.get(s, {})
        lines.append(f"| {s} | {r['completions']} / {r['runs']} | "
                     f"{fmt(r['mean_completion_s'])} | {fmt(r.get('median_completion_s'))} "
                     f"| {paper.get('completions', '-')} | "
                     f"{fmt(paper.get('mean_completion_s'))} | {r['runs_with_collisions']} | "
                     f"{r['solver_failures']} |")
    traffic = {s: r.get("traffic", {}) for s, r in summary["strategies"].items()}
    if any(traffic.values()):
        lines += ["", "What each strategy costs the traffic: NPC delay against free flow "
                  "(mean over the runs, and its mean excess over the passive baseline's on the "
                  f"same scenes), the hardest NPC braking, runs where an NPC braked harder "
                  f"than {HARD_BRAKE:g} m/s², the smallest CAV-NPC time-to-collision:", "",
                  "| strategy | NPC delay [veh·s] | vs passive [veh·s] | hardest NPC braking, "
                  "p90 / max [m/s²] | runs with NPC braking > "
                  f"{HARD_BRAKE:g} m/s² | min TTC CAV-NPC [s] |",
                  "|---|---|---|---|---|---|"]
        for s, t in traffic.items():
            if t:
                lines.append(f"| {s} | {fmt(t['npc_delay_mean_s'], 1)} | "
                             f"{fmt(t.get('npc_delay_vs_passive_s'), 1)} | "
                             f"{fmt(t['npc_brake_p90'])} / {fmt(t['npc_brake_max'])} | "
                             f"{t['runs_npc_hard_braking']} | {fmt(t['min_ttc_cav_npc_s'])} |")
    if any(t.get("npc_lane_changes") or t.get("replay") for t in traffic.values()):
        lines += ["", "The NPCs' lane changes: by the human drivers' model (those that ended "
                  "right ahead of a CAV, and between two CAVs, into a gap of the platoon), "
                  "and of replayed NGSIM tracks (tracks, the recorded lane changes replayed, "
                  "tracks released to the model as a CAV or a model-driven vehicle came "
                  "within reach ahead, or as the track ended):", "",
                  "| strategy | model lane changes | ahead of a CAV | between two CAVs "
                  "(runs) | replayed tracks | recorded lane changes | released: reacted to "
                  "a CAV / behind a model driver | released: track ended |",
                  "|---|---|---|---|---|---|---|---|"]
        for s, t in traffic.items():
            if not t:
                continue
            rep = t.get("replay") or {}
            lines.append(f"| {s} | {t.get('npc_lane_changes', 0)} | "
                         f"{t.get('cut_ins_ahead_of_cav', 0)} | "
                         f"{t.get('cut_ins_between_cavs', 0)} "
                         f"({t.get('runs_with_cut_in_between_cavs', 0)}) | "
                         f"{rep.get('tracks', '-')} | {rep.get('recorded_lane_changes', '-')} | "
                         f"{rep.get('released_reacted', '-')} / "
                         f"{rep.get('released_behind_model', '-')} | "
                         f"{rep.get('released_track_ended', '-')} |")
    dom = summary.get("dominance")
    if dom:
        names = list(dom)
        dom_p = summary.get("dominance_p", {})
        lines += ["", "Dominance: scenes the row's strategy completes and the column's does "
                  "not (in brackets the exact McNemar p of the pair, each pair tested on its "
                  "own):", "", "| | " + " | ".join(names) + " |",
                  "|---" * (len(names) + 1) + "|"]
        lines += [f"| {a} | " + " | ".join(
            "-" if a == b else f"{dom[a][b]}" + (f" ({dom_p[a][b]:.2g})" if a in dom_p else "")
            for b in names) + " |" for a in names]
    comfort = {s: r.get("comfort", {}) for s, r in summary["strategies"].items()}
    if any(comfort.values()):
        lines += ["", "Comfort of the CAVs over the runs of each strategy (median / p90 / max):",
                  "", "| figure | " + " | ".join(comfort) + " |",
                  "|---" * (len(comfort) + 1) + "|"]
        for name, label in COMFORT_FIGURES.items():
            cells = [" / ".join(fmt(c[name][q]) for q in COMFORT_QUANTILES)
                     if name in c else "-" for c in comfort.values()]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    motion = {s: r.get("motion", {}) for s, r in summary["strategies"].items()}
    if any(motion.values()):
        lines += ["", "Motion of the CAVs from their trajectories (simulation/motion.py), "
                  "outside emergency events (median / p90 / max over the runs):", "",
                  "| figure | " + " | ".join(motion) + " |",
                  "|---" * (len(motion) + 1) + "|"]
        for name, label in MOTION_FIGURES.items():
            cells = [" / ".join(fmt(m[name][q]) for q in COMFORT_QUANTILES)
                     if name in m else "-" for m in motion.values()]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("| lane change, 10-90 % [s]: median / shortest (count) | " + " | ".join(
            f"{fmt(m.get('lane_change_median_s'))} / {fmt(m.get('lane_change_min_s'))} "
            f"({m.get('lane_changes', 0)})" if m else "-" for m in motion.values()) + " |")
        lines.append("| runs with emergency braking | " + " | ".join(
            str(m.get("runs_with_emergency", "-")) if m else "-" for m in motion.values())
            + " |")
    errors = summary.get("errors", [])
    if errors:
        lines += ["", f"Runs that failed with an error: {len(errors)} (`--resume` runs them "
                  f"again; they are not in the table above):"]
        lines += [f"- {e['scene_id']} {e['strategy']}: {e['message']}" for e in errors]
    if "facilitator_superset" in summary:
        lines += ["", "Superset check (every scene the passive baseline completed, the "
                  f"facilitator completed too): "
                  f"{'holds' if summary['facilitator_superset'] else 'fails'}."]
        if summary["passive_only_scenes"]:
            lines.append("Scenes completed by the baseline only: "
                         + ", ".join(summary["passive_only_scenes"]))
        if "mcnemar_p" in summary:
            lines += ["", f"Paired on the same scenes: the facilitator completes "
                      f"{summary['facilitator_only_completions']} scenes the baseline does "
                      f"not, the baseline {len(summary['passive_only_scenes'])} the "
                      f"facilitator does not (exact McNemar test: p = "
                      f"{summary['mcnemar_p']:.3g})."]
    return "\n".join(lines) + "\n"


def plot_completion_times(df: pd.DataFrame, strategies: list[str], path: Path,
                          title: str) -> None:
    """Completions per strategy and the distribution of completion times."""
    fig = completion_figure(df, strategies, title)
    savefig_atomic(fig, path, dpi=120)
    plt.close(fig)


def completion_figure(df: pd.DataFrame, strategies: list[str], title: str):
    """The figure of :func:`plot_completion_times`: completions (a count: whole ticks) and
    the share of runs completed by each time (from 0)."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4))
    fixed = {"passive": "tab:gray", "facilitator": "tab:orange"}
    cycle = iter(c for c in STRATEGY_COLOURS if c not in fixed.values())
    colours = {s: fixed.get(s) or next(cycle, None) for s in strategies}
    for s in strategies:
        d = df[(df["strategy"] == s) & df["completed"].astype(bool)]
        t = np.sort(d["completion_time_s"].astype(float).to_numpy())
        n = int((df["strategy"] == s).sum())
        ax0.bar(s, len(t), color=colours.get(s))
        ax0.tick_params(axis="x", labelrotation=30 if len(strategies) > 3 else 0)
        if len(t):
            ax1.step(t, np.arange(1, len(t) + 1) / max(n, 1), where="post",
                     label=f"{s} ({len(t)}/{n})", color=colours.get(s))
    ax0.set_ylabel("runs with every CAV in the TL")
    ax0.set_title("completions")
    ax1.set_xlabel("completion time [s]")
    ax1.set_ylabel("share of runs completed by then")
    ax1.set_title("completion times")
    if ax1.get_legend_handles_labels()[0]:
        ax1.legend(loc="upper left")
    ax1.grid(alpha=0.3)
    ax0.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax1.set_ylim(0.0, 1.0)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def write_report(rows, strategies: list[str], out: Path, title: str, source: str,
                 errors: list[dict] | None = None, faults: str = "none") -> dict:
    """Write results.csv, summary.json, summary.md and completion_times.png into ``out``;
    ``errors`` are the runs that failed (``ResultStore.errors``), ``faults`` the faults
    that were on (:meth:`~platoonlc.config.FaultParams.describe`)."""
    df = results_frame(rows)
    write_text_atomic(out / "results.csv", df.to_csv(index=False))
    summary = summarise_results(df, strategies)
    summary["source"] = source
    summary["faults"] = faults
    summary["errors"] = errors or []
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    write_text_atomic(out / "summary.md", summary_markdown(summary, title, source))
    plot_completion_times(df, strategies, out / "completion_times.png", title)
    return summary
