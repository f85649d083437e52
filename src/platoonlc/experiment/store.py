"""The result store of a benchmark: one SQLite file, one row per finished (scene, strategy).

Why SQLite: every finished run is one transaction, so a run killed at any moment leaves
either the whole row or none (no half-written files, no lost runs); ``--resume`` reads the
keys that are there and runs only the rest. Only the parent process writes (workers return
their summaries), so there is no write contention. Parquet parts would need one file per
run plus a compaction step for the same guarantee.

The store also keeps a fingerprint of what the runs depend on (the scenes, the config and
the package version): resuming with other scenes, another config or another release is
refused instead of mixing results. A lock file (``DIR/.lock``, an advisory ``flock`` held
while the store is open) refuses a second benchmark on the same folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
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
SELECT_ERRORS = ("SELECT scene_index, scene_id, strategy, message FROM errors "
                 "ORDER BY scene_index, strategy")
LOCK_NAME = ".lock"  #: the lock file of a benchmark folder
#: The columns each table of a store must have (an older store may lack runs.inputs, which
#: is added on opening).
COLUMNS = {"meta": {"key", "value"},
           "runs": {"scene_index", "scene_id", "strategy", "summary"},
           "errors": {"scene_index", "scene_id", "strategy", "message"}}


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

    def __init__(self, path: Path, lock: int | None = None):
        self.path = path
        self._lock = lock
        try:
            self._db = sqlite3.connect(path, timeout=30.0, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._db.executescript(SCHEMA)
            for table, needed in COLUMNS.items():
                columns = {row[1] for row in self._db.execute(f"PRAGMA table_info({table})")}
                if needed - columns:
                    raise sqlite3.DatabaseError(f"table {table} lacks column(s) "
                                                f"{', '.join(sorted(needed - columns))}")
            columns = {row[1] for row in self._db.execute("PRAGMA table_info(runs)")}
            if "inputs" not in columns:  # a store written before input trajectories were kept
                self._db.execute("ALTER TABLE runs ADD COLUMN inputs BLOB")
        except sqlite3.DatabaseError as exc:
            self._db_close()
            self._unlock()
            raise StoreError(f"{path}: not a benchmark store ({exc}); move it away or "
                             f"choose another --out") from None

    def _db_close(self) -> None:
        db = getattr(self, "_db", None)
        if db is not None:
            db.close()

    @staticmethod
    def _take_lock(out: Path) -> int:
        """An exclusive advisory lock on ``out/.lock`` (StoreError if another holds it)."""
        fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise StoreError(f"{out}: another benchmark (pid {holder}) is writing there; "
                             f"wait for it or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        return fd

    def _unlock(self) -> None:
        if self._lock is not None:
            # The file goes first, while the lock still holds (no stale PID is left); a
            # benchmark that opened it meanwhile finds it locked and says so.
            with contextlib.suppress(OSError):
                os.unlink(self.path.parent / LOCK_NAME)
            os.close(self._lock)  # closing the descriptor releases the flock
            self._lock = None

    def _is_empty(self) -> bool:
        runs = self._db.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
        errors = self._db.execute("SELECT COUNT(*) FROM errors").fetchone()[0]
        return runs == 0 and errors == 0

    @classmethod
    def open(cls, out: Path, fingerprint: str, resume: bool) -> ResultStore:
        """Open the store of ``out``: new (refusing to overwrite), or resumed (refusing a
        different fingerprint)."""
        path = out / "results.sqlite"
        existed = path.exists()
        out.mkdir(parents=True, exist_ok=True)
        store = cls(path, cls._take_lock(out))
        empty = store._is_empty()
        if existed and not resume and not empty:
            store.close()
            raise StoreError(f"{out} already holds benchmark results; pass --resume to "
                             f"continue them or choose another --out")
        if store.meta("fingerprint") != fingerprint:
            if empty:  # new, or left empty by a start that failed: this benchmark's now
                store.set_meta("fingerprint", fingerprint)
                return store
            store.close()
            raise StoreError(f"{out} holds results of other scenes, another config or "
                             f"another platoonlc version; resume with the same options and "
                             f"version, or choose another --out")
        return store

    def meta(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def set_meta(self, key: str, value: str) -> None:
        self._db.execute("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, value))

    def done(self) -> set[tuple[int, str]]:
        """Keys (scene_index, strategy) of the finished runs."""
        return {(i, s) for i, s in self._db.execute("SELECT scene_index, strategy FROM runs")}

    def _write(self, statements: list[tuple[str, tuple]]) -> None:
        """Run ``statements`` as one transaction; a store that cannot take it (a full disk,
        a read-only folder) is a StoreError, and the transaction leaves nothing."""
        try:
            with self._db:
                self._db.execute("BEGIN IMMEDIATE")
                for sql, args in statements:
                    self._db.execute(sql, args)
        except sqlite3.OperationalError as exc:
            raise StoreError(f"{self.path}: cannot store a run ({exc}); the runs stored so "
                             f"far are kept: make room and continue with --resume") from None

    def add(self, scene_index: int, scene_id: str, strategy: str, summary: dict,
            inputs: bytes | None = None) -> None:
        """Store one finished run (its summary and its packed CAV inputs), atomically."""
        self._write([
            ("INSERT OR REPLACE INTO runs (scene_index, scene_id, strategy, summary, inputs) "
             "VALUES (?, ?, ?, ?, ?)",
             (scene_index, scene_id, strategy, json.dumps(summary), inputs)),
            ("DELETE FROM errors WHERE scene_index = ? AND strategy = ?",
             (scene_index, strategy))])

    def add_error(self, scene_index: int, scene_id: str, strategy: str, message: str) -> None:
        """Record a run that failed with an error (``--resume`` runs it again)."""
        self._write([("INSERT OR REPLACE INTO errors (scene_index, scene_id, strategy, "
                      "message) VALUES (?, ?, ?, ?)", (scene_index, scene_id, strategy,
                                                       message))])

    @staticmethod
    def _error_rows(rows) -> list[dict]:
        return [{"scene_index": i, "scene_id": sid, "strategy": s, "message": m}
                for i, sid, s, m in rows]

    def errors(self) -> list[dict]:
        """The runs that failed with an error and have not run since, in scene order."""
        return self._error_rows(self._db.execute(SELECT_ERRORS))

    @staticmethod
    def read_errors(path: Path) -> list[dict]:
        """:meth:`errors` of the store ``path``, read-only."""
        return ResultStore._error_rows(ResultStore._read_only(path, SELECT_ERRORS))

    @staticmethod
    def _read_only(path: Path, query: str) -> list[tuple]:
        """``query`` on the store ``path``, read-only. A store in a folder this process
        cannot write (a read-only mount) cannot take the shared-memory file its write-ahead
        log needs; it is then opened immutable, which is right there: nobody can write it."""
        uri = f"{path.resolve().as_uri()}?mode=ro"
        if not os.access(path.parent, os.W_OK):
            uri += "&immutable=1"
        try:
            db = sqlite3.connect(uri, uri=True, timeout=30.0)
            try:
                return list(db.execute(query))
            finally:
                db.close()
        except sqlite3.Error as exc:
            raise StoreError(f"{path}: not a readable benchmark store ({exc})") from None

    @staticmethod
    def read_meta(path: Path) -> dict[str, str]:
        """The meta table of the store ``path`` (fingerprint, version, config), read-only."""
        return dict(ResultStore._read_only(path, "SELECT key, value FROM meta"))

    @staticmethod
    def read_rows(path: Path) -> list[tuple[int, str, str, dict]]:
        """The runs stored in ``path``, read-only (a benchmark may be writing to it)."""
        return _decoded(path, ResultStore._read_only(path, SELECT_RUNS))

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
        return _decoded(self.path, self._db.execute(SELECT_RUNS))

    def close(self) -> None:
        self._db_close()
        self._unlock()


def _decoded(path: Path, rows) -> list[tuple[int, str, str, dict]]:
    """Stored runs with their summaries decoded (a summary that is not a JSON object is a
    damaged store, named)."""
    out = []
    for i, sid, s, js in rows:
        try:
            summary = json.loads(js)
        except (json.JSONDecodeError, TypeError) as exc:
            raise StoreError(f"{path}: the stored summary of {sid} ({s}) is not JSON "
                             f"({exc}); the store is damaged") from None
        if not isinstance(summary, dict):
            raise StoreError(f"{path}: the stored summary of {sid} ({s}) is not a JSON "
                             f"object; the store is damaged")
        out.append((i, sid, s, summary))
    return out
