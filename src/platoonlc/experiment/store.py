"""The result store of a benchmark: one SQLite file, one row per finished (scene, strategy).

Why SQLite: every finished run is one transaction, so a run killed at any moment leaves
either the whole row or none (no half-written files, no lost runs); ``--resume`` reads the
keys that are there and runs only the rest. Only the parent process writes (workers return
their summaries), so there is no write contention. Parquet parts would need one file per
run plus a compaction step for the same guarantee.

The store also keeps a fingerprint of what the runs depend on (the scenes and the config):
resuming with other scenes or another config is refused instead of mixing results.
"""

from __future__ import annotations

import io
import json
import sqlite3
import zlib
from pathlib import Path

import numpy as np

from platoonlc.errors import PlatoonLCError

SELECT_RUNS = ("SELECT scene_index, scene_id, strategy, summary FROM runs "
               "ORDER BY scene_index, strategy")
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    scene_index INTEGER NOT NULL,
    scene_id TEXT NOT NULL,
    strategy TEXT NOT NULL,
    summary TEXT NOT NULL,
    inputs BLOB,
    PRIMARY KEY (scene_index, strategy)
);
CREATE TABLE IF NOT EXISTS errors (
    scene_index INTEGER NOT NULL,
    scene_id TEXT NOT NULL,
    strategy TEXT NOT NULL,
    message TEXT NOT NULL,
    PRIMARY KEY (scene_index, strategy)
);
"""
SELECT_INPUTS = "SELECT scene_id, strategy, inputs FROM runs WHERE inputs IS NOT NULL"


def pack_inputs(inputs: np.ndarray) -> bytes:
    """The CAV input trajectory of a run (steps, n_cav, 2), as float32 .npy, deflated."""
    buf = io.BytesIO()
    np.save(buf, np.asarray(inputs, np.float32), allow_pickle=False)
    return zlib.compress(buf.getvalue())


def unpack_inputs(blob: bytes) -> np.ndarray:
    """Inverse of :func:`pack_inputs`."""
    return np.load(io.BytesIO(zlib.decompress(blob)), allow_pickle=False)


class StoreError(PlatoonLCError):
    """The result folder cannot be used as asked (exists without --resume, or mismatch)."""


class ResultStore:
    """Append-only store of run summaries in ``DIR/results.sqlite``."""

    def __init__(self, path: Path):
        self.path = path
        self._db = sqlite3.connect(path, timeout=30.0, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        self._db.executescript(SCHEMA)
        columns = {row[1] for row in self._db.execute("PRAGMA table_info(runs)")}
        if "inputs" not in columns:  # a store written before input trajectories were kept
            self._db.execute("ALTER TABLE runs ADD COLUMN inputs BLOB")

    @classmethod
    def open(cls, out: Path, fingerprint: str, resume: bool) -> ResultStore:
        """Open the store of ``out``: new (refusing to overwrite), or resumed (refusing a
        different fingerprint)."""
        path = out / "results.sqlite"
        existed = path.exists()
        if existed and not resume:
            raise StoreError(f"{out} already holds benchmark results; pass --resume to "
                             f"continue them or choose another --out")
        out.mkdir(parents=True, exist_ok=True)
        store = cls(path)
        old = store.meta("fingerprint")
        if old is None:
            store.set_meta("fingerprint", fingerprint)
        elif old != fingerprint:
            store.close()
            raise StoreError(f"{out} holds results of other scenes or another config; "
                             f"resume with the same options or choose another --out")
        return store

    def meta(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        self._db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))

    def done(self) -> set[tuple[int, str]]:
        """Keys (scene_index, strategy) of the finished runs."""
        return {(i, s) for i, s in self._db.execute("SELECT scene_index, strategy FROM runs")}

    def add(self, scene_index: int, scene_id: str, strategy: str, summary: dict,
            inputs: bytes | None = None) -> None:
        """Store one finished run (its summary and its packed CAV inputs), atomically."""
        with self._db:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(
                "INSERT OR REPLACE INTO runs (scene_index, scene_id, strategy, summary, inputs) "
                "VALUES (?, ?, ?, ?, ?)",
                (scene_index, scene_id, strategy, json.dumps(summary), inputs))
            self._db.execute("DELETE FROM errors WHERE scene_index = ? AND strategy = ?",
                             (scene_index, strategy))

    def add_error(self, scene_index: int, scene_id: str, strategy: str, message: str) -> None:
        """Record a run that failed with an error (``--resume`` runs it again)."""
        with self._db:
            self._db.execute("BEGIN IMMEDIATE")
            self._db.execute(
                "INSERT OR REPLACE INTO errors (scene_index, scene_id, strategy, message) "
                "VALUES (?, ?, ?, ?)", (scene_index, scene_id, strategy, message))

    def errors(self) -> list[dict]:
        """The runs that failed with an error and have not run since, in scene order."""
        return [{"scene_index": i, "scene_id": sid, "strategy": s, "message": m}
                for i, sid, s, m in self._db.execute(
                    "SELECT scene_index, scene_id, strategy, message FROM errors "
                    "ORDER BY scene_index, strategy")]

    @staticmethod
    def _read_only(path: Path, query: str) -> list[tuple]:
        try:
            db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True, timeout=30.0)
            try:
                return list(db.execute(query))
            finally:
                db.close()
        except sqlite3.Error as exc:
            raise StoreError(f"{path}: not a readable benchmark store ({exc})") from None

    @staticmethod
    def read_rows(path: Path) -> list[tuple[int, str, str, dict]]:
        """The runs stored in ``path``, read-only (a benchmark may be writing to it)."""
        rows = ResultStore._read_only(path, SELECT_RUNS)
        try:
            return [(i, sid, s, json.loads(js)) for i, sid, s, js in rows]
        except json.JSONDecodeError as exc:
            raise StoreError(f"{path}: not a readable benchmark store ({exc})") from None

    @staticmethod
    def read_inputs(path: Path) -> dict[tuple[str, str], np.ndarray]:
        """{(scene_id, strategy): CAV inputs (steps, n_cav, 2)} of the runs of ``path`` that
        kept them, read-only."""
        try:
            return {(sid, s): unpack_inputs(blob)
                    for sid, s, blob in ResultStore._read_only(path, SELECT_INPUTS)}
        except (zlib.error, ValueError) as exc:
            raise StoreError(f"{path}: unreadable input trajectories ({exc})") from None

    def rows(self) -> list[tuple[int, str, str, dict]]:
        """Every stored run, ordered by scene and strategy."""
        return [(i, sid, s, json.loads(js)) for i, sid, s, js in self._db.execute(SELECT_RUNS)]

    def close(self) -> None:
        self._db.close()
