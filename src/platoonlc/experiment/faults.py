"""The fault campaign: the same scenes and strategies under each row of a fault file.

A fault file is TOML, one table per row, each holding config sections over the preset
(``[latency-100ms.faults] v2v_latency_steps = 2``); ``default`` names the shipped file
(``platoonlc/presets/faults.toml``: nominal, 100 and 200 ms latency, 20 % loss, both,
perception noise, hard braking; then nominal, 100 ms latency and hard braking again with
the CAVs' emergency braking on). Every row runs through :func:`run_benchmark` into its own
resumable store (``OUT/<row>/``); ``OUT/faults.md`` and ``faults.json`` hold one line per row
and strategy: completions, runs with a collision, runs where a CAV was the rear vehicle of
a collision (at fault), the smallest CAV-NPC time-to-collision, solver failures, what the
channel lost, and how often emergency braking acted.
"""

from __future__ import annotations

import importlib.resources
import json
import tomllib
from pathlib import Path
from typing import Any

import pandas as pd

from platoonlc.config import Config, apply_overrides
from platoonlc.errors import ConfigError
from platoonlc.experiment.ablation import run_configs
from platoonlc.experiment.report import fmt, results_frame, write_report
from platoonlc.fileio import write_text_atomic
from platoonlc.scenarios.scene import Scene

#: the name of the shipped fault file
SHIPPED = "default"


def load_fault_rows(spec: str | Path, base: Config) -> dict[str, Config]:
    """{row name: its config} from the fault file ``spec`` (or the shipped one)."""
    if str(spec) == SHIPPED:
        text = importlib.resources.files("platoonlc.presets").joinpath(
            "faults.toml").read_text(encoding="utf-8")
        where = "the shipped fault file"
    else:
        try:
            text = Path(spec).read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read fault file {spec}: {exc.strerror}") from None
        except UnicodeDecodeError:
            raise ConfigError(f"fault file {spec}: not UTF-8 text") from None
        where = f"fault file {spec}"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if not data:
        raise ConfigError(f"{where}: no rows (one TOML table per row)")
    rows = {}
    for name, overrides in data.items():
        if not isinstance(overrides, dict):
            raise ConfigError(f"{where}: row {name!r} must be a table")
        if not name.replace("-", "").replace("_", "").replace(".", "").isalnum():
            raise ConfigError(f"{where}: row name {name!r} must be letters, digits, - _ .")
        try:
            rows[name] = apply_overrides(base, overrides)
        except ConfigError as exc:
            raise ConfigError(f"{where}, row {name!r}: {exc}") from None
    return rows


def fault_row(name: str, rows, strategies: list[str], summary: dict, cfg: Config) -> dict:
    """The table line of one fault row from its stored runs, their Table-3 summary
    (:func:`write_report`) and its config: its figures, the faults that were on and whether
    the emergency layer was, plus the collisions with a CAV at fault and the plans the
    channel lost."""
    df = results_frame(rows)
    out: dict[str, Any] = {"row": name, "faults": cfg.faults.describe(), "aeb": cfg.aeb.enabled,
           "strategies": {}}
    for s in strategies:
        r = summary["strategies"][s]
        d = df[df.strategy == s]
        lost = d["faults_v2v_lost"] if "faults_v2v_lost" in d else pd.Series(dtype=float)
        aeb = d["aeb_steps"] if "aeb_steps" in d else pd.Series(dtype=float)
        out["strategies"][s] = {
            "runs": r["runs"], "completions": r["completions"],
            "runs_with_collisions": r["runs_with_collisions"],
            "runs_with_cav_at_fault": int((d["collisions_cav_at_fault"] > 0).sum()),
            "min_ttc_cav_npc_s": r["traffic"].get("min_ttc_cav_npc_s"),
            "solver_failures": r["solver_failures"],
            "v2v_lost": int(lost.sum()),
            "runs_with_aeb": int((aeb > 0).sum()),
            "aeb_steps": int(aeb.sum()),
        }
    return out


def run_fault_campaign(scenes: list[Scene], strategies: list[str], rows: dict[str, Config],
                       out: Path, workers: int, resume: bool = False,
                       **benchmark_options) -> list[dict]:
    """Run every row on ``scenes`` and write ``out/faults.{json,md}`` (and each row's own
    report in ``out/<row>/``)."""

    def row_of(name, store):
        runs = store.rows()
        summary = write_report(runs, strategies, out / name, f"Fault row {name}",
                               f"{len(scenes)} scenes, fault row {name}", store.errors(),
                               rows[name].faults.describe())
        return fault_row(name, runs, strategies, summary, rows[name])

    def write(table):
        write_text_atomic(out / "faults.json", json.dumps(table, indent=2) + "\n")
        write_text_atomic(out / "faults.md", faults_markdown(table, strategies))

    return run_configs(scenes, strategies, rows, out, workers, resume, row_of, write,
                       **benchmark_options)


def faults_markdown(table: list[dict], strategies: list[str]) -> str:
    """One line per fault row and strategy."""
    lines = ["| row | faults on | emergency layer | strategy | completions | runs with a "
             "collision | of them a CAV at fault | min TTC CAV-NPC [s] | solver failures | "
             "plans lost | runs with AEB braking (CAV-steps) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in table:
        for s in strategies:
            r = row["strategies"][s]
            aeb = "on" if row.get("aeb") else "off"
            lines.append(f"| {row['row']} | {row.get('faults', '?')} | {aeb} | {s} | "
                         f"{r['completions']} / {r['runs']} | "
                         f"{r['runs_with_collisions']} | {r['runs_with_cav_at_fault']} | "
                         f"{fmt(r['min_ttc_cav_npc_s'])} | {r['solver_failures']} | "
                         f"{r['v2v_lost']} | {r['runs_with_aeb']} ({r['aeb_steps']}) |")
    return "\n".join(lines) + "\n"
