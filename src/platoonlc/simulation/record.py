"""A run's files, written and read in one place.

A run folder (``simulate``, ``demo``) holds ``trajectories.csv`` (one row per vehicle and
step), ``summary.json`` (:class:`~platoonlc.simulation.metrics.RunSummary` with the run's
configuration, its road the scene's) and, where the CAVs' plans were recorded,
``plans.npz`` (one float32 array per CAV, ``cav_K``); the pictures beside them are drawn
from the record (:mod:`platoonlc.viz`). A benchmark run saved with
``--save-trajectories`` is one Parquet file in the benchmark's ``trajectories/`` folder
(:mod:`platoonlc.simulation.tracks`), whose schema metadata holds the rest of the record.
:class:`RunRecord` is what every reader of a run gets, whichever it came from (``replay``,
``animate``, ``audit``, ``export``).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from platoonlc.errors import ConfigError, DataError
from platoonlc.fileio import atomic_path, write_text_atomic
from platoonlc.models.road import Road
from platoonlc.simulation import tracks

TRAJECTORIES, SUMMARY, PLANS = "trajectories.csv", "summary.json", "plans.npz"
#: The folder of a benchmark's per-run Parquet files (--save-trajectories).
SAVED = "trajectories"


@dataclass(frozen=True)
class RunRecord:
    """What a run left behind.

    Attributes:
        log: one row per vehicle and step (the columns of ``trajectories.csv``).
        road: the run's road (its target side the scene's).
        title: ``SCENE_ID: STRATEGY``.
        facilitator: the facilitator's cav_index, or None.
        completion_time_s: when the platoon completed [s], or None.
        plans: each CAV's executed plans by cav_index, or None (not recorded).
    """

    log: pd.DataFrame
    road: Road
    title: str
    facilitator: int | None
    completion_time_s: float | None
    plans: dict[int, np.ndarray] | None = None

    # -- a run folder ------------------------------------------------------------------

    def write(self, folder: Path, summary: dict[str, Any]) -> None:
        """``trajectories.csv``, ``summary.json`` (``summary``, a RunSummary's dict with the
        run's ``config``) and ``plans.npz`` into ``folder``, each atomically."""
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(folder / TRAJECTORIES) as tmp:
            self.log.to_csv(tmp, index=False, float_format="%.6g")
        write_text_atomic(folder / SUMMARY, json.dumps(summary, indent=2) + "\n")
        if self.plans is not None:
            with atomic_path(folder / PLANS) as tmp, tmp.open("wb") as fh:
                arrays = {f"cav_{k}": v.astype(np.float32) for k, v in self.plans.items()}
                np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]  # (numpy's stub)

    @classmethod
    def read(cls, folder: Path) -> RunRecord:
        """The record of a run folder; a DataError naming what is wrong."""
        csv, summary_file = folder / TRAJECTORIES, folder / SUMMARY
        if not csv.is_file() or not summary_file.is_file():
            hint = (" (a benchmark folder: name a run with --run SCENE_ID:STRATEGY)"
                    if (folder / "results.sqlite").exists() else "")
            raise DataError(f"{folder}: not a run folder (no {TRAJECTORIES} and {SUMMARY})"
                            f"{hint}")
        try:
            summary = json.loads(summary_file.read_text(encoding="utf-8"))
            road = Road(**summary["config"]["road"])
            log = pd.read_csv(csv)
            title = f"{summary['scene_id']}: {summary['strategy']}"
        except (ValueError, KeyError, TypeError) as exc:
            raise DataError(f"{folder}: unreadable run files ({exc})") from None
        return cls(log, road, title, summary.get("facilitator"),
                   summary.get("completion_time_s"), read_plans(folder / PLANS))

    # -- a benchmark's saved run -------------------------------------------------------

    def meta(self) -> dict[str, Any]:
        """The record beside the log, as a saved run's Parquet metadata."""
        return {"road": asdict(self.road), "title": self.title, "facilitator": self.facilitator,
                "completion_time_s": self.completion_time_s}

    def parquet(self) -> bytes:
        """The saved run's file (plans are not kept there)."""
        return tracks.parquet_bytes(self.log, self.meta())

    @classmethod
    def read_saved(cls, benchmark: Path, run: str) -> RunRecord:
        """The run ``run`` (``SCENE_ID:STRATEGY``) of a benchmark folder saved with
        --save-trajectories; a ConfigError or DataError naming what is wrong."""
        from platoonlc.coordination.strategies import strategy_name

        scene_id, sep, strategy = run.rpartition(":")
        if not sep or not scene_id:
            raise ConfigError(f"--run must be SCENE_ID:STRATEGY, got {run!r}")
        folder = benchmark / SAVED
        path = folder / run_file_name(scene_id, strategy_name(strategy))
        if not path.is_file():
            saved = sorted(folder.glob("*.parquet")) if folder.is_dir() else []
            if not saved:
                raise DataError(f"{benchmark}: no saved trajectories (run the benchmark with "
                                f"--save-trajectories)")
            example = saved[0].stem.replace("__", ":", 1)
            raise DataError(f"{benchmark}: no saved run {run}; {len(saved)} runs are saved "
                            f"there, e.g. {example}")
        log, meta = tracks.read_parquet(path)
        try:
            # "completion_s": the key of files saved before session 15
            done = meta["completion_time_s"] if "completion_time_s" in meta else meta[
                "completion_s"]
            return cls(log, Road(**meta["road"]), meta["title"], meta["facilitator"], done)
        except (KeyError, TypeError) as exc:
            raise DataError(f"{path}: incomplete run information ({exc})") from None

    @classmethod
    def load(cls, folder: Path, run: str | None = None) -> RunRecord:
        """A run folder, or with ``run`` a saved run of the benchmark ``folder``."""
        return cls.read(folder) if run is None else cls.read_saved(folder, run)


def read_plans(path: Path) -> dict[int, np.ndarray] | None:
    """The plans a run recorded (``plans.npz``: one array per CAV), or None."""
    if not path.is_file():
        return None
    with np.load(path) as z:
        return {int(k.split("_")[1]): z[k] for k in z.files}


def run_file_name(scene_id: str, strategy: str) -> str:
    """The file name of a run's trajectories in a benchmark's ``trajectories/`` folder."""
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in scene_id)
    return f"{safe}__{strategy.replace(':', '-')}.parquet"
