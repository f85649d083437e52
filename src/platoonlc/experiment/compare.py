"""Two benchmark outputs against each other, run by run: does the same (scene, strategy)
give the same completion outcome, and does either collide where the other does not?

This is how the fast backend is held to the IPOPT reference in closed loop (issue 3: outcome
agreement >= 0.95, no new collisions), and how any change of configuration can be judged
against a baseline run. Either side may still be running or have been stopped: its stored
runs are read from ``results.sqlite``, and only the pairs present on both sides count.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from platoonlc.errors import DataError
from platoonlc.experiment.report import _fmt, results_frame
from platoonlc.experiment.store import ResultStore

#: Columns of a run that the comparison reads.
KEYS = ["scene_id", "strategy"]
FIELDS = ["completed", "completion_time_s", "collisions"]


def load_runs(out: Path) -> pd.DataFrame:
    """The stored runs of the benchmark folder ``out`` (one row per scene and strategy)."""
    path = out / "results.sqlite"
    if not path.is_file():
        raise DataError(f"{out}: no benchmark results (results.sqlite) there")
    df = results_frame(ResultStore.read_rows(path))
    if df.empty:
        raise DataError(f"{out}: the benchmark has no finished run yet")
    return df[KEYS + FIELDS]


def compare_runs(ref: pd.DataFrame, other: pd.DataFrame) -> dict:
    """Pairwise agreement of ``other`` with ``ref``, per strategy and over all pairs.

    Per group: ``pairs``; ``same_outcome`` and ``outcome_agreement`` (fraction of pairs that
    both complete or both do not); completions of each side and of both; the mean completion
    time of each side over the pairs both complete [s]; runs with a collision on each side;
    ``new_collision_runs`` (other collides, ref does not). ``differing`` and ``collisions``
    list those pairs.
    """
    m = ref.merge(other, on=KEYS, suffixes=("_ref", "_other"))
    m["same"] = m.completed_ref == m.completed_other
    coll_ref, coll_other = m.collisions_ref > 0, m.collisions_other > 0
    groups: dict[str, dict] = {}
    for name, idx in [(s, m.strategy == s) for s in sorted(m.strategy.unique())] + [
            ("all", m.strategy == m.strategy)]:
        g = m[idx]
        both = g[g.completed_ref & g.completed_other]
        groups[name] = {
            "pairs": len(g),
            "same_outcome": int(g.same.sum()),
            "outcome_agreement": round(float(g.same.mean()), 4) if len(g) else None,
            "completed_ref": int(g.completed_ref.sum()),
            "completed_other": int(g.completed_other.sum()),
            "completed_both": len(both),
            "mean_time_both_ref_s": _mean(both.completion_time_s_ref),
            "mean_time_both_other_s": _mean(both.completion_time_s_other),
            "collision_runs_ref": int(coll_ref[idx].sum()),
            "collision_runs_other": int(coll_other[idx].sum()),
            "new_collision_runs": int((coll_other & ~coll_ref)[idx].sum()),
        }
    cols = KEYS + ["completed_ref", "completed_other"]
    return {
        "groups": groups,
        "differing": m.loc[~m.same, cols].to_dict("records"),
        "collisions": m.loc[coll_ref | coll_other,
                            KEYS + ["collisions_ref", "collisions_other"]].to_dict("records"),
    }


def _mean(x: pd.Series) -> float | None:
    return round(float(x.mean()), 2) if len(x) else None


def compare_markdown(result: dict, ref_name: str, other_name: str) -> str:
    """The comparison as a Markdown table plus the lists of differing pairs."""
    g = result["groups"]
    names = list(g)
    rows = [
        ("pairs", lambda x: str(x["pairs"])),
        ("same completion outcome",
         lambda x: f"{x['same_outcome']} ({_fmt(x['outcome_agreement'], 3)})"),
        (f"completed: {ref_name} / {other_name} / both",
         lambda x: f"{x['completed_ref']} / {x['completed_other']} / {x['completed_both']}"),
        (f"mean completion time where both completed, {ref_name} / {other_name} [s]",
         lambda x: f"{_fmt(x['mean_time_both_ref_s'])} / {_fmt(x['mean_time_both_other_s'])}"),
        (f"runs with a collision, {ref_name} / {other_name}",
         lambda x: f"{x['collision_runs_ref']} / {x['collision_runs_other']}"),
        (f"runs that collide with {other_name} only", lambda x: str(x["new_collision_runs"])),
    ]
    lines = [f"| | {' | '.join(names)} |", "|---" * (len(names) + 1) + "|"]
    lines += [f"| {label} | {' | '.join(f(g[n]) for n in names)} |" for label, f in rows]
    for title, key in (("Pairs with different outcomes", "differing"),
                       ("Pairs with a collision", "collisions")):
        items = result[key]
        lines += ["", f"{title}: " + (", ".join(f"{r['scene_id']} {r['strategy']}"
                                                for r in items) if items else "none") + "."]
    return "\n".join(lines) + "\n"
