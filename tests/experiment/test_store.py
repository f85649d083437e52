"""The result store and the atomic writer against damaged, full and read-only storage."""

import json
import sqlite3

import pytest

from platoonlc.experiment.store import ResultStore, StoreError
from platoonlc.fileio import write_text_atomic

SUMMARY = {"completed": True, "collisions": 0}


def _store_with_a_run(folder):
    store = ResultStore.open(folder, "fp", resume=False)
    store.add(0, "s0", "passive", SUMMARY)
    store.close()
    return folder / "results.sqlite"


def _sql(path, statement):
    db = sqlite3.connect(path)
    db.execute(statement)
    db.commit()
    db.close()


def test_a_store_with_a_renamed_column_is_refused_on_resume(tmp_path):
    path = _store_with_a_run(tmp_path)
    _sql(path, "ALTER TABLE runs RENAME COLUMN summary TO result")
    with pytest.raises(StoreError, match="table runs lacks column.*summary"):
        ResultStore.open(tmp_path, "fp", resume=True)
    # and the lock is free again for the next try
    _sql(path, "ALTER TABLE runs RENAME COLUMN result TO summary")
    ResultStore.open(tmp_path, "fp", resume=True).close()


@pytest.mark.parametrize("text", ["{cut", "[1, 2]"])
def test_a_summary_that_is_not_a_json_object_is_named(tmp_path, text):
    path = _store_with_a_run(tmp_path)
    _sql(path, f"UPDATE runs SET summary = '{text}'")
    with pytest.raises(StoreError, match=r"summary of s0 \(passive\) is not"):
        ResultStore.read_rows(path)
    store = ResultStore.open(tmp_path, "fp", resume=True)
    with pytest.raises(StoreError, match="the store is damaged"):
        store.rows()
    store.close()


def test_a_full_store_is_a_store_error_and_keeps_what_it_had(tmp_path):
    store = ResultStore.open(tmp_path, "fp", resume=False)
    store.add(0, "s0", "passive", SUMMARY)
    pages = store._db.execute("PRAGMA page_count").fetchone()[0]
    store._db.execute(f"PRAGMA max_page_count = {pages}")  # SQLITE_FULL from here on
    with pytest.raises(StoreError, match="database or disk is full.*--resume"):
        store.add(1, "s1", "passive", SUMMARY, inputs=b"\0" * 1_000_000)
    assert [r[1] for r in store.rows()] == ["s0"]
    store.close()


@pytest.fixture
def read_only_mount(tmp_path):
    """A read-only bind mount of a folder (needs root and mount; skips, saying so, where
    they are missing)."""
    import shutil
    import subprocess

    src, mnt = tmp_path / "src", tmp_path / "ro"
    src.mkdir()
    mnt.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command: a read-only mount cannot be made here")
    ok = subprocess.run(["mount", "--bind", str(src), str(mnt)], capture_output=True)
    if ok.returncode != 0:
        pytest.skip(f"cannot bind-mount here ({ok.stderr.decode().strip()})")
    try:
        subprocess.run(["mount", "-o", "remount,bind,ro", str(mnt)], check=True,
                       capture_output=True)
        yield src, mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


def test_a_store_on_a_read_only_mount_is_read(read_only_mount):
    src, mnt = read_only_mount
    _store_with_a_run(src)
    assert ResultStore.read_rows(mnt / "results.sqlite") == [(0, "s0", "passive", SUMMARY)]
    assert ResultStore.read_errors(mnt / "results.sqlite") == []


def test_atomic_writes_of_names_near_the_file_system_limit(tmp_path):
    target = tmp_path / ("r" * 246 + ".json")  # 251 bytes, the temporary name would be 270
    write_text_atomic(target, json.dumps(SUMMARY))
    assert json.loads(target.read_text()) == SUMMARY
    assert [p.name for p in tmp_path.iterdir()] == [target.name]
