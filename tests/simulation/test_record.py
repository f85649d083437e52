"""A run's files: written and read by one owner, RunRecord."""

import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from platoonlc.config import preset_config
from platoonlc.errors import DataError
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation import tracks
from platoonlc.simulation.record import RunRecord, run_file_name
from platoonlc.simulation.simulator import simulate


@pytest.fixture(scope="module")
def record():
    cfg = preset_config("default")
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=0.5))
    scene = builtin_scene()
    res = simulate(scene, "facilitator", cfg, record_plans=True)
    summary = res.summary.to_dict()
    summary["config"] = cfg.to_dict()
    return RunRecord(res.log, scene.road(cfg.road), f"{scene.id}: facilitator",
                     res.summary.facilitator, res.summary.completion_time_s,
                     res.plans), summary


def test_a_run_folder_reads_back_what_was_written(tmp_path, record):
    rec, summary = record
    rec.write(tmp_path, summary)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plans.npz", "summary.json",
                                                          "trajectories.csv"]
    back = RunRecord.read(tmp_path)
    assert (back.road, back.title, back.facilitator, back.completion_time_s) == (
        rec.road, rec.title, rec.facilitator, rec.completion_time_s)
    assert list(back.log.columns) == list(rec.log.columns)
    for col in rec.log.columns:
        if not pd.api.types.is_numeric_dtype(rec.log[col]):
            assert back.log[col].fillna("").tolist() == rec.log[col].fillna("").tolist(), col
        else:  # the CSV keeps 6 significant digits
            np.testing.assert_allclose(back.log[col].astype(float),
                                       rec.log[col].astype(float), rtol=1e-5, atol=1e-9,
                                       equal_nan=True, err_msg=col)
    assert back.plans.keys() == rec.plans.keys()
    for k in rec.plans:
        np.testing.assert_allclose(back.plans[k], rec.plans[k], rtol=1e-6)
    (tmp_path / "summary.json").write_text("{}")
    with pytest.raises(DataError, match="unreadable run files"):
        RunRecord.read(tmp_path)


def test_a_saved_benchmark_run_reads_back_and_files_of_the_old_key_still_read(tmp_path,
                                                                           record):
    rec, _ = record
    scene_id, strategy = rec.title.split(": ")
    folder = tmp_path / "trajectories"
    folder.mkdir()
    path = folder / run_file_name(scene_id, strategy)
    tracks.write_parquet(path, rec.parquet())
    back = RunRecord.load(tmp_path, f"{scene_id}:{strategy}")
    assert (back.road, back.title, back.completion_time_s) == (rec.road, rec.title,
                                                               rec.completion_time_s)
    meta = rec.meta()
    meta["completion_s"] = meta.pop("completion_time_s")  # as saved before session 15
    tracks.write_parquet(path, tracks.parquet_bytes(rec.log, meta))
    assert RunRecord.read_saved(tmp_path, f"{scene_id}:{strategy}").title == rec.title
    with pytest.raises(DataError, match="no saved run"):
        RunRecord.read_saved(tmp_path, f"{scene_id}:passive")
    assert json.loads(json.dumps(rec.meta()))["title"] == rec.title
