"""The real console script, run as a subprocess."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

EXE = shutil.which("platoonlc") or str(Path(sys.executable).with_name("platoonlc"))


def run(*args):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=300)


def test_simulate_writes_every_result_file(tmp_path):
    out = tmp_path / "run"
    r = run("simulate", "--strategy", "passive", "--duration", "1.0", "--out", str(out))
    assert r.returncode == 0, r.stderr
    for name in ("trajectories.csv", "summary.json", "states.png", "snapshots.png"):
        assert (out / name).stat().st_size > 0
    log = pd.read_csv(out / "trajectories.csv")
    assert list(log.columns) == ["t", "vehicle_id", "role", "cav_index", "lane", "s", "e_y",
                                 "e_psi", "v", "a", "delta", "length", "width", "mode"]
    summary = json.loads((out / "summary.json").read_text())
    for key in ("strategy", "completed", "completion_time_s", "collisions", "min_gap_m",
                "min_ttc_s", "solver"):
        assert key in summary
    assert set(summary["solver"]) >= {"solves", "failures", "median_ms", "p99_ms"}
    assert "| passive |" in r.stdout


@pytest.mark.parametrize("args,needle", [
    (["simulate", "--strategy", "bogus", "--out", "x"], "--strategy"),
    (["simulate", "--strategy", "passive", "--out", "x", "--duration", "-3"], "--duration"),
    (["simulate", "--strategy", "passive", "--out", "x", "--duration", "abc"], "--duration"),
    (["simulate", "--out", "x"], "--strategy"),
    (["simulate", "--strategy", "passive", "--out", "x", "--scene", "/nope.jsonl:0"], "nope"),
    (["nosuchcommand"], "nosuchcommand"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, needle):
    r = subprocess.run([EXE, *args], capture_output=True, text=True, cwd=tmp_path, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr


def test_bad_config_field_is_named(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[planner]\nhorizon = 'long'\n")
    r = run("simulate", "--strategy", "passive", "--out", str(tmp_path / "o"), "--config",
            str(cfg))
    assert r.returncode == 2
    assert "planner.horizon" in r.stderr and "'long'" in r.stderr
    assert not (tmp_path / "o").exists()
