"""Two benchmark outputs against each other, run by run: does the same (scene, strategy)
give the same completion outcome, does either collide where the other does not, and do the
CAVs behave alike (how far their closed-loop inputs are apart, and the comfort of each)?

This is how the fast backend is held to the IPOPT reference in closed loop (issue 3: outcome
agreement >= 0.95, no new collisions), and how any change of configuration can be judged
against a baseline run. Either side may still be running or have been stopped: its stored
runs are read from ``results.sqlite``, and only the pairs present on both sides count.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from platoonlc.errors import DataError
from platoonlc.experiment.report import COMFORT_FIGURES, fmt, results_frame
from platoonlc.experiment.stats import mcnemar_exact
from platoonlc.experiment.store import ResultStore
from platoonlc.simulation.comfort import input_difference

#: Columns of a run that the comparison reads (and the comfort columns, where present).
KEYS = ["scene_id", "strategy"]
FIELDS = ["completed", "completion_time_s", "collisions"]
COMFORT_COLUMNS = [f"comfort_{name}" for name in COMFORT_FIGURES]


def _store(out: Path) -> Path:
    path = out / "results.sqlite"
    if not path.is_file():
        raise DataError(f"{out}: no benchmark results (results.sqlite) there")
    return path


def _scene_digests(out: Path) -> dict[str, str]:
    """{scene id: digest of the scene} from ``out/scenes.jsonl`` (empty while a benchmark
    is still running: the file is written at its end)."""
    path = out / "scenes.jsonl"
    if not path.is_file():
        return {}
    digests = {}
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DataError(f"{path}: not UTF-8 text") from None
    for n, line in enumerate(text.splitlines(), 1):
        if line.strip():
            try:
                d = json.loads(line)
                sid = str(d["id"])
            except (json.JSONDecodeError, RecursionError, TypeError, KeyError):
                raise DataError(f"{path}:{n}: not a scene (cut off or damaged; the "
                                f"benchmark writes the file whole at its end)") from None
            digests[sid] = hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()
    return digests


def load_runs(out: Path) -> pd.DataFrame:
    """The stored runs of the benchmark folder ``out`` (one row per scene and strategy),
    with the digest of each run's scene where the folder has its scenes file."""
    df = results_frame(ResultStore.read_rows(_store(out)))
    if df.empty:
        raise DataError(f"{out}: the benchmark has no finished run yet")
    digests = _scene_digests(out)
    df = df[KEYS + FIELDS + [c for c in COMFORT_COLUMNS if c in df]].copy()
    if digests:
        df["scene_digest"] = df["scene_id"].map(digests)
    return df


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


#: How many differing config fields a mismatch warning names.
NAMED_FIELDS = 4


def mismatches(ref: Path, other: Path, ref_runs: pd.DataFrame,
               other_runs: pd.DataFrame) -> list[str]:
    """What makes two benchmark folders not like for like: other platoonlc versions, other
    configs (the fields that differ, e.g. the duration or the preset's), other scene sets.
    Stores written before the version and config were kept are checked on scenes only."""
    found = []
    a, b = ResultStore.read_meta(_store(ref)), ResultStore.read_meta(_store(other))
    if a.get("version") and b.get("version") and a["version"] != b["version"]:
        found.append(f"the folders were run by platoonlc {a['version']} and {b['version']}")
    if a.get("config") and b.get("config"):
        fa, fb = _flat(json.loads(a["config"])), _flat(json.loads(b["config"]))
        diff = sorted(k for k in fa.keys() | fb.keys() if fa.get(k) != fb.get(k))
        if diff:
            named = ", ".join(f"{k} {fa.get(k)!r} vs {fb.get(k)!r}"
                              for k in diff[:NAMED_FIELDS])
            more = f" and {len(diff) - NAMED_FIELDS} more" if len(diff) > NAMED_FIELDS else ""
            found.append(f"the configs differ in {len(diff)} field(s): {named}{more}")
    sa, sb = set(ref_runs["scene_id"]), set(other_runs["scene_id"])
    if sa != sb:
        found.append(f"the folders hold other scenes ({len(sa - sb)} only in {ref.name}, "
                     f"{len(sb - sa)} only in {other.name}); the {len(sa & sb)} in both are "
                     f"compared")
    return found


def load_inputs(out: Path) -> dict:
    """{(scene_id, strategy): CAV inputs (steps, n_cav, 2)} of the runs of ``out`` that kept
    them (every run of this version does)."""
    return ResultStore.read_inputs(_store(out))


def compare_runs(ref: pd.DataFrame, other: pd.DataFrame, ref_inputs: dict | None = None,
                 other_inputs: dict | None = None) -> dict:
    """Pairwise agreement of ``other`` with ``ref``, per strategy and over all pairs.

    Per group: ``pairs``; ``same_outcome`` and ``outcome_agreement`` (fraction of pairs that
    both complete or both do not); completions of each side and of both; ``gained`` and
    ``lost`` (the pairs only ``other`` completes, only ``ref``) with ``mcnemar_p``, the
    exact two-sided p-value of McNemar's test on them (:func:`mcnemar_exact`); the mean completion
    time of each side over the pairs both complete [s]; runs with a collision on each side;
    ``new_collision_runs`` (other collides, ref does not). ``differing`` and ``collisions``
    list those pairs. ``behaviour`` holds, per group, how far the CAVs' inputs of the two
    sides are apart over the pairs whose inputs both sides kept (the RMS over steps and
    CAVs of the difference of a [m/s^2] and of delta [rad], its median and largest value
    over the pairs) and the median comfort figures of each side.
    """
    m = ref.merge(other, on=KEYS, suffixes=("_ref", "_other"))
    if "scene_digest_ref" in m and "scene_digest_other" in m:
        # The same id is not the same scene (synthetic ids count from 0 for every seed).
        m = m[m.scene_digest_ref == m.scene_digest_other]
    if m.empty:
        raise DataError("the two benchmarks have no run in common (same scene id and "
                        "strategy); compare benchmarks of the same scenes")
    m["same"] = m.completed_ref == m.completed_other
    coll_ref, coll_other = m.collisions_ref > 0, m.collisions_other > 0
    groups: dict[str, dict] = {}
    for name, idx in [(s, m.strategy == s) for s in sorted(m.strategy.unique())] + [
            ("all", m.strategy == m.strategy)]:
        g = m[idx]
        both = g[g.completed_ref & g.completed_other]
        gained = int((g.completed_other & ~g.completed_ref).sum())
        lost = int((g.completed_ref & ~g.completed_other).sum())
        groups[name] = {
            "pairs": len(g),
            "same_outcome": int(g.same.sum()),
            "outcome_agreement": round(float(g.same.mean()), 4) if len(g) else None,
            "completed_ref": int(g.completed_ref.sum()),
            "completed_other": int(g.completed_other.sum()),
            "completed_both": len(both),
            "gained": gained,
            "lost": lost,
            "mcnemar_p": mcnemar_exact(gained, lost),
            "mean_time_both_ref_s": _mean(both.completion_time_s_ref),
            "mean_time_both_other_s": _mean(both.completion_time_s_other),
            "collision_runs_ref": int(coll_ref[idx].sum()),
            "collision_runs_other": int(coll_other[idx].sum()),
            "new_collision_runs": int((coll_other & ~coll_ref)[idx].sum()),
        }
    cols = KEYS + ["completed_ref", "completed_other"]
    diffs = {}
    for key in zip(m.scene_id, m.strategy, strict=True):
        if ref_inputs and other_inputs and key in ref_inputs and key in other_inputs:
            diffs[key] = input_difference(ref_inputs[key], other_inputs[key])
    behaviour = {}
    for name in groups:
        g = m if name == "all" else m[m.strategy == name]
        d = [diffs[k] for k in zip(g.scene_id, g.strategy, strict=True)
             if k in diffs and diffs[k]["steps"]]
        behaviour[name] = {
            "input_pairs": len(d),
            **{f"{stat}_{q}": _q([x[stat] for x in d], q) for stat in ("rms_a", "rms_delta")
               for q in ("median", "max")},
            "comfort": {fig: {side: _q(g[f"comfort_{fig}_{side}"].dropna(), "median")
                              for side in ("ref", "other")}
                        for fig in COMFORT_FIGURES
                        if f"comfort_{fig}_ref" in g and f"comfort_{fig}_other" in g},
        }
    return {
        "groups": groups,
        "behaviour": behaviour,
        "differing": m.loc[~m.same, cols].to_dict("records"),
        "collisions": m.loc[coll_ref | coll_other,
                            KEYS + ["collisions_ref", "collisions_other"]].to_dict("records"),
    }


def _q(x, which: str) -> float | None:
    """Median or largest value of ``x`` (None if empty)."""
    x = np.asarray(list(x), float)
    if x.size == 0:
        return None
    return round(float(np.median(x) if which == "median" else np.max(x)), 4)


def _mean(x: pd.Series) -> float | None:
    return round(float(x.mean()), 2) if len(x) else None


def compare_markdown(result: dict, ref_name: str, other_name: str) -> str:
    """The comparison as a Markdown table plus the lists of differing pairs."""
    g, b = result["groups"], result.get("behaviour", {})
    names = list(g)
    rows: list[tuple[str, Callable[[str], str]]] = [
        ("pairs", lambda n: str(g[n]["pairs"])),
        ("same completion outcome",
         lambda n: f"{g[n]['same_outcome']} ({fmt(g[n]['outcome_agreement'], 3)})"),
        (f"completed: {ref_name} / {other_name} / both",
         lambda n: f"{g[n]['completed_ref']} / {g[n]['completed_other']} / "
                   f"{g[n]['completed_both']}"),
        (f"completed by {other_name} only / by {ref_name} only (exact McNemar p)",
         lambda n: f"{g[n]['gained']} / {g[n]['lost']} ({g[n]['mcnemar_p']:.3g})"),
        (f"mean completion time where both completed, {ref_name} / {other_name} [s]",
         lambda n: f"{fmt(g[n]['mean_time_both_ref_s'])} / "
                   f"{fmt(g[n]['mean_time_both_other_s'])}"),
        (f"runs with a collision, {ref_name} / {other_name}",
         lambda n: f"{g[n]['collision_runs_ref']} / {g[n]['collision_runs_other']}"),
        (f"runs that collide with {other_name} only", lambda n: str(g[n]["new_collision_runs"])),
    ]
    if b:
        rows += [
            ("pairs with both input trajectories", lambda n: str(b[n]["input_pairs"])),
            ("CAV acceleration difference, RMS over a run: median / max [m/s²]",
             lambda n: f"{fmt(b[n]['rms_a_median'], 3)} / {fmt(b[n]['rms_a_max'], 3)}"),
            ("CAV steering difference, RMS over a run: median / max [rad]",
             lambda n: f"{fmt(b[n]['rms_delta_median'], 4)} / "
                       f"{fmt(b[n]['rms_delta_max'], 4)}"),
        ]
        def comfort_cell(fig: str) -> Callable[[str], str]:
            return lambda n: (f"{fmt(b[n]['comfort'][fig]['ref'])} / "
                              f"{fmt(b[n]['comfort'][fig]['other'])}")

        for fig, label in COMFORT_FIGURES.items():
            if all(fig in b[n]["comfort"] for n in names):
                rows.append((f"median {label}, {ref_name} / {other_name}", comfort_cell(fig)))
    lines = [f"| | {' | '.join(names)} |", "|---" * (len(names) + 1) + "|"]
    lines += [f"| {label} | {' | '.join(f(n) for n in names)} |" for label, f in rows]
    for title, key in (("Pairs with different outcomes", "differing"),
                       ("Pairs with a collision", "collisions")):
        items = result[key]
        lines += ["", f"{title}: " + (", ".join(f"{r['scene_id']} {r['strategy']}"
                                                for r in items) if items else "none") + "."]
    return "\n".join(lines) + "\n"
