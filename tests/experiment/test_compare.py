"""Two benchmark outputs against each other, run by run."""

import json

import numpy as np
import pandas as pd
import pytest

from platoonlc.experiment.compare import compare_markdown, compare_runs
from tests.test_cli import run


def frame(rows):
    return pd.DataFrame(rows, columns=["scene_id", "strategy", "completed",
                                       "completion_time_s", "collisions"])


REF = frame([("a", "passive", True, 10.0, 0), ("a", "facilitator", True, 12.0, 0),
             ("b", "passive", False, None, 1), ("b", "facilitator", False, None, 0),
             ("c", "facilitator", True, 20.0, 0)])
OTHER = frame([("a", "passive", True, 11.0, 0), ("a", "facilitator", False, None, 2),
               ("b", "passive", False, None, 0), ("b", "facilitator", True, 15.0, 0)])


def test_behaviour_measures_how_far_the_inputs_are_apart():
    ref_in = {("a", "passive"): np.zeros((20, 3, 2))}
    other_in = {("a", "passive"): np.zeros((20, 3, 2)) + [0.3, 0.0]}
    res = compare_runs(REF, OTHER, ref_in, other_in)
    b = res["behaviour"]
    assert b["passive"]["input_pairs"] == 1 and b["facilitator"]["input_pairs"] == 0
    assert b["passive"]["rms_a_median"] == pytest.approx(0.3)
    assert b["passive"]["rms_delta_max"] == 0.0
    assert b["facilitator"]["rms_a_median"] is None


def test_known_answer():
    res = compare_runs(REF, OTHER)
    g = res["groups"]
    # c/facilitator is on one side only, so 4 pairs.
    assert g["all"]["pairs"] == 4 and g["all"]["same_outcome"] == 2
    assert g["all"]["outcome_agreement"] == 0.5
    assert g["passive"] == {"pairs": 2, "same_outcome": 2, "outcome_agreement": 1.0,
                            "completed_ref": 1, "completed_other": 1, "completed_both": 1,
                            "gained": 0, "lost": 0, "mcnemar_p": 1.0,
                            "mean_time_both_ref_s": 10.0, "mean_time_both_other_s": 11.0,
                            "collision_runs_ref": 1, "collision_runs_other": 0,
                            "new_collision_runs": 0}
    assert g["facilitator"]["new_collision_runs"] == 1
    # a/facilitator lost, b/facilitator gained: one each way.
    assert (g["facilitator"]["gained"], g["facilitator"]["lost"]) == (1, 1)
    assert g["facilitator"]["mcnemar_p"] == 1.0
    assert g["facilitator"]["mean_time_both_ref_s"] is None
    assert {(r["scene_id"], r["strategy"]) for r in res["differing"]} == {
        ("a", "facilitator"), ("b", "facilitator")}
    md = compare_markdown(res, "ref", "other")
    assert "| runs that collide with other only | 1 | 0 | 1 |" in md
    assert "| completed by other only / by ref only (exact McNemar p) | 1 / 1 (1) |" in md


def test_cli_compares_two_benchmark_folders(tmp_path):
    from tests.experiment.test_benchmark import ARGS

    out = tmp_path / "one"
    assert run(*ARGS, "--count", "2", "--duration", "1", "--out", str(out)).returncode == 0
    r = run("compare", str(out), str(out), "--json")
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    g = res["groups"]["all"]
    assert g["pairs"] == 4 and g["outcome_agreement"] == 1.0 and g["new_collision_runs"] == 0
    # Behaviour: every run kept its CAV inputs; a folder against itself differs by nothing.
    b = res["behaviour"]["all"]
    assert b["input_pairs"] == 4 and b["rms_a_max"] == 0.0 and b["rms_delta_max"] == 0.0
    assert set(b["comfort"]) >= {"max_jerk", "rms_jerk", "accel_reversals"}
    assert b["comfort"]["max_jerk"]["ref"] == b["comfort"]["max_jerk"]["other"] > 0
    md = run("compare", str(out), str(out)).stdout
    assert "CAV acceleration difference, RMS over a run" in md


def test_cli_rejects_a_folder_without_results_and_a_broken_store(tmp_path):
    r = run("compare", str(tmp_path), str(tmp_path))
    assert r.returncode == 2 and "no benchmark results" in r.stderr
    (tmp_path / "results.sqlite").write_bytes(b"not a database at all" * 100)
    r = run("compare", str(tmp_path), str(tmp_path))
    assert r.returncode == 2 and "not a readable benchmark store" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_damaged_stores_and_scene_files_get_one_line(tmp_path):
    import shutil
    import sqlite3

    out = tmp_path / "ok"
    args = ["benchmark", "--source", "synthetic", "--count", "1", "--duration", "0.5",
            "--strategies", "passive"]
    assert run(*args, "--out", str(out)).returncode == 0

    def damaged(name, statement=None, scenes=None):
        folder = tmp_path / name
        shutil.copytree(out, folder)
        if statement:
            db = sqlite3.connect(folder / "results.sqlite")
            db.execute(statement)
            db.commit()
            db.close()
        if scenes:
            text = (folder / "scenes.jsonl").read_text()
            (folder / "scenes.jsonl").write_text(text[: len(text) // 2])
        return folder

    cases = [
        (["compare", str(out), str(damaged("cut", scenes=True))], "scenes.jsonl:1: not a scene"),
        (["compare", str(out), str(damaged("nojson", "UPDATE runs SET summary = '{'"))],
         "is not JSON"),
        ([*args, "--resume", "--out", str(damaged(
            "renamed", "ALTER TABLE runs RENAME COLUMN summary TO s"))], "lacks column"),
    ]
    for argv, says in cases:
        r = run(*argv)
        assert r.returncode == 2 and says in r.stderr, (argv, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_unlike_folders_are_compared_with_a_warning(tmp_path):
    args = ["benchmark", "--source", "synthetic", "--strategies", "passive"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert run(*args, "--count", "1", "--duration", "0.5", "--save-trajectories",
               "--out", str(a)).returncode == 0
    assert run(*args, "--count", "2", "--duration", "1", "--out", str(b)).returncode == 0
    assert not (a / ".lock").exists()  # a finished benchmark leaves no lock behind
    r = run("compare", str(a), str(b))
    assert r.returncode == 0, r.stderr
    warned = [ln for ln in r.stderr.splitlines() if ln.startswith("platoonlc: warning:")]
    assert len(warned) == 2, r.stderr
    assert "simulation.duration 0.5 vs 1.0" in warned[0]
    assert "0 only in a, 1 only in b" in warned[1]
    r = run("compare", str(a), str(a))
    assert "warning" not in r.stderr, r.stderr
    # A run that is not there, in a folder that saved its runs: named, with one that is.
    r = run("replay", str(a), "--run", "nope:passive", "--out", str(tmp_path / "r.html"))
    assert r.returncode == 2 and "no saved run nope:passive" in r.stderr, r.stderr
    assert "e.g. synthetic-0000:passive" in r.stderr and "--save-trajectories" not in r.stderr
    r = run("replay", str(b), "--run", "synthetic-0000:passive")  # b saved none
    assert r.returncode == 2 and "run the benchmark with --save-trajectories" in r.stderr
