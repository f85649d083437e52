"""The real console script, run as a subprocess."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

EXE = shutil.which("platoonlc") or str(Path(sys.executable).with_name("platoonlc"))


def run(*args, env=None):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=300, env=env)


def test_simulate_writes_every_result_file(tmp_path):
    out = tmp_path / "run"
    r = run("simulate", "--strategy", "passive", "--duration", "1.0", "--out", str(out))
    assert r.returncode == 0, r.stderr
    for name in ("trajectories.csv", "summary.json", "states.png", "snapshots.png"):
        assert (out / name).stat().st_size > 0
    log = pd.read_csv(out / "trajectories.csv")
    assert list(log.columns) == ["t", "vehicle_id", "role", "cav_index", "lane", "s", "e_y",
                                 "e_psi", "v", "a", "delta", "length", "width", "mode",
                                 "x", "y", "heading"]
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


def test_scenes_then_simulate_one_of_them(tmp_path):
    scenes = tmp_path / "scenes.jsonl"
    r = run("scenes", "--source", "synthetic", "--count", "2", "--seed", "3", "--out",
            str(scenes))
    assert r.returncode == 0, r.stderr
    assert "wrote 2 scenes" in r.stdout and "draws" in r.stdout
    lines = scenes.read_text().splitlines()
    assert len(lines) == 2
    scene = json.loads(lines[1])
    assert {"id", "source", "frame", "lanes", "v_des", "vehicles"} <= set(scene)
    assert {"id", "role", "cav_index", "lane", "s", "v", "length", "width"} == set(
        scene["vehicles"][0])
    out = tmp_path / "run"
    r = run("simulate", "--strategy", "facilitator", "--duration", "1.0", "--scene",
            f"{scenes}:1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["scene_id"] == scene["id"]


def test_scenes_from_a_malformed_ngsim_file(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("Vehicle_ID,Frame_ID,Local_Y\n1,2,3\n")
    r = run("scenes", "--source", "ngsim", "--data", str(bad), "--count", "1", "--out",
            str(tmp_path / "s.jsonl"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "missing column" in r.stderr
    assert not (tmp_path / "s.jsonl").exists()


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_ctrl_c_and_sigterm_end_a_run_inside_ipopt_within_seconds(tmp_path, sig):
    # CasADi takes a KeyboardInterrupt raised while IPOPT runs for that solve's failure;
    # a run with the IPOPT backend spends nearly all its time there, and went on to its
    # end (platoonlc.interrupt).
    import signal
    import time

    proc = subprocess.Popen([EXE, "simulate", "--strategy", "passive", "--solver", "ipopt",
                             "--duration", "40", "--out", str(tmp_path / "run")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PLATOONLC_LOG_INTERVAL": "0.5"})
    assert proc.stderr is not None
    first = proc.stderr.readline()  # the run's first progress line: it is solving
    assert "step" in first, first
    time.sleep(1.0)
    sent = time.monotonic()
    proc.send_signal(getattr(signal, sig))
    try:
        _, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError(f"the run went on 30 s after {sig}") from None
    took = time.monotonic() - sent
    assert proc.returncode == 130 and "aborted" in err, err
    assert took < 5.0, f"it took {took:.1f} s to stop"


@pytest.mark.parametrize("args, says", [(["--scenes", "0"], "--scenes must be >= 1"),
                                        (["--rounds", "0"], "--rounds must be >= 1"),
                                        (["--rounds", "x"], "--rounds")])
def test_bench_solver_refuses_bad_counts_in_one_line(args, says):
    r = run("bench-solver", *args)
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_bench_solver_smoke_run_works_and_agrees():
    """The CI smoke run: it works and the backends agree; its speed is never checked."""
    r = run("bench-solver", "--scenes", "1", "--duration", "1.5", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    for name in ("ipopt", "fast"):
        assert {"solves", "failures", "median_ms", "p90_ms", "p99_ms"} <= set(rep[name])
        assert rep[name]["solves"] == rep["problems"] > 0
    assert rep["speedup"] > 0
    assert rep["outcome_agreement"] == 1.0 and rep["new_collisions"] == 0
    assert rep["fast"]["failures"] <= rep["ipopt"]["failures"] + 0.01 * rep["problems"]
    assert rep["agreement"]["median_first_input_diff"] < 1e-2
    assert rep["agreement"]["median_rel_objective_gap"] < 1e-2
    from platoonlc.planning import hpipm

    assert rep["horizon"] == 80
    assert rep["qp_solver"] == ("native" if hpipm.available() else "casadi")
    # failures neither backend solved are counted per mode, and the table says what they are
    assert set(rep["both_failed"]) == set(rep["fast"]["by_mode"])
    from platoonlc.experiment.solverbench import report_markdown

    assert "answer LC_feasible" in report_markdown(rep)


def test_config_prints_the_effective_configuration_as_toml(tmp_path):
    import tomllib

    from platoonlc.config import apply_overrides, preset_config

    for preset in ("default", "per-step", "paper", "realistic"):
        r = run("config", "--preset", preset)
        assert r.returncode == 0, r.stderr
        printed = tomllib.loads(r.stdout)
        # What it prints is the whole configuration: read back, it is the preset itself.
        assert apply_overrides(preset_config("default"), printed) == preset_config(preset)
    over = tmp_path / "c.toml"
    over.write_text("[planner]\nhorizon = 30\n")
    r = run("config", "--preset", "paper", "--config", str(over))
    assert tomllib.loads(r.stdout)["planner"]["horizon"] == 30
    r = run("config", "--preset", "nonsense")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


def test_ablation_runs_each_variant_on_the_same_scenes(tmp_path):
    out = tmp_path / "abl"
    r = run("ablation", "--count", "1", "--duration", "1", "--variants",
            "default,slots-as-printed", "--workers", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    table = json.loads((out / "ablation.json").read_text())
    assert [row["variant"] for row in table] == ["default", "slots-as-printed"]
    assert table[1]["overrides"] == {"coordination": {"slot_formula": "printed"}}
    assert all(row["runs"] == 2 for row in table)
    md = (out / "ablation.md").read_text()
    assert md.count("| default |") == 2 and md.count("| slots-as-printed | slots |") == 2
    for v in ("default", "slots-as-printed"):
        assert (out / v / "results.sqlite").is_file()
    r = run("ablation", "--count", "1", "--variants", "nonsense", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and "unknown nonsense" in r.stderr


def test_profile_says_where_the_time_goes():
    r = run("profile", "--scenes", "1", "--duration", "1", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    parts = {p["part"]: p for p in rep["parts"]}
    run_s = parts["closed-loop run"]["seconds"]
    assert run_s > 0 and parts["closed-loop run"]["share"] == 1.0
    # The tree: a part never takes more than the part it belongs to.
    assert parts["QP (HPIPM)"]["seconds"] <= parts["backend"]["seconds"] <= (
        parts["planner solves"]["seconds"]) <= parts["coordination step"]["seconds"] <= run_s
    assert parts["QP (HPIPM)"]["calls"] >= rep["solves"] > 0
    assert parts["logging"]["calls"] == 21  # 20 steps and the final frame
    # The unprofiled pass: real run and solve times, a solve shorter than a run.
    u = rep["unprofiled"]
    assert 0 < u["solve_ms_median"] <= u["solve_ms_p99_max"] < 1e3 * u["run_s_median"]
    # The solver calls by kind: every kind listed, every call counted once, all within
    # the run's time (a second of the default scene: all LK, a kind without calls empty).
    kinds = {k["kind"]: k for k in rep["solves_by_kind"]}
    assert list(kinds) == ["LK", "GR", "LC", "trial"]
    assert sum(k["solves"] for k in kinds.values()) == rep["solves"] == kinds["LK"]["solves"]
    assert 0 < kinds["LK"]["seconds"] and sum(k["share"] for k in kinds.values()) < 1.0
    assert kinds["GR"]["solves"] == 0 and kinds["GR"]["median_ms"] is None
    assert run("profile", "--scenes", "0").returncode == 2


@pytest.mark.parametrize("args, says", [
    (["scenes", "--count", "2", "--n-cavs", "0"], "--n-cavs must be in 2..6"),
    (["scenes", "--count", "2", "--n-cavs", "1"], "--n-cavs must be in 2..6"),
    (["scenes", "--count", "2", "--n-cavs", "-2"], "--n-cavs must be in 2..6"),
    (["scenes", "--count", "2", "--seed", "-1"], "--seed must be >= 0"),
    (["scenes", "--count", "2", "--distinct-platoons"], "--distinct-platoons is for --source"),
    (["simulate", "--strategy", "passive", "--duration", "inf"], "--duration must be in"),
    (["simulate", "--strategy", "passive", "--duration", "nan"], "--duration must be in"),
])
def test_bad_values_get_one_line_and_exit_2(tmp_path, args, says):
    r = run(*args, "--out", str(tmp_path / "out.jsonl"))
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out.jsonl").exists()


def test_an_output_path_that_cannot_be_written_gets_one_line(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    for args in (["scenes", "--count", "1", "--out", str(blocker / "x.jsonl")],
                 ["simulate", "--strategy", "passive", "--duration", "0.1", "--out",
                  str(blocker / "x")]):
        r = run(*args)
        assert r.returncode == 2 and "cannot write" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


def test_a_scene_id_with_math_markup_is_plotted_as_text(tmp_path):
    from platoonlc.scenarios.builtin import builtin_scene

    scene = builtin_scene().to_dict()
    scene["id"] = r"$\foo$ 50%"
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "run"
    r = run("simulate", "--strategy", "passive", "--duration", "0.1", "--scene", str(path),
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "states.png").stat().st_size > 0 and (out / "snapshots.png").stat().st_size > 0


def test_every_strategy_from_the_cli_and_the_all_benchmark(tmp_path):
    r = run("simulate", "--strategy", "facilitator:last", "--duration", "0.5", "--out",
            str(tmp_path / "sim"))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "sim" / "summary.json").read_text())[
        "strategy"] == "facilitator:last"
    r = run("simulate", "--strategy", "facilitator:7", "--out", str(tmp_path / "x"))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr
    assert "only 3 CAVs" in r.stderr and not (tmp_path / "x").exists()
    out = tmp_path / "bench"
    r = run("benchmark", "--source", "synthetic", "--count", "2", "--side", "right",
            "--strategies", "all", "--duration", "0.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["strategies"]) == ["passive", "facilitator", "facilitator:last",
                                           "leader-first", "last-first", "auto"]
    assert set(summary["dominance"]["auto"]) == set(summary["strategies"]) - {"auto"}
    assert "npc_delay_mean_s" in summary["strategies"]["auto"]["traffic"]
    md = (out / "summary.md").read_text()
    assert "| leader-first |" in md and "Dominance" in md and "NPC delay" in md
    scenes = [json.loads(x) for x in (out / "scenes.jsonl").read_text().splitlines()]
    assert {s["target_side"] for s in scenes} == {-1}
    r = run("benchmark", "--source", "ngsim", "--data", "x.csv", "--side", "left",
            "--count", "1", "--out", str(tmp_path / "n"))
    assert r.returncode == 2 and "--side" in r.stderr


def _ngsim_cases(tmp_path):
    """Malformed NGSIM files written here (the fixtures of tests/scenarios/test_ngsim.py)."""
    import gzip

    from tests.scenarios.test_ngsim import ROWS, write_site_csv

    good = write_site_csv(tmp_path / "good.csv")
    text = good.read_text().splitlines()
    cases = {}
    (tmp_path / "header.csv").write_text(text[0] + "\n")
    cases["header.csv"] = "no data rows"
    (tmp_path / "extra.csv").write_text("\n".join(text[:2] + [text[2] + ",9,9"] + text[3:]))
    cases["extra.csv"] = "Expected 18 fields"
    (tmp_path / "plain.csv.gz").write_text(good.read_text())
    cases["plain.csv.gz"] = "named .gz but not gzip-compressed"
    write_site_csv(tmp_path / "inf.csv", [ROWS[0], (2, 10, float("inf"), 15.0, 6.0, 30.0, 2)])
    cases["inf.csv"] = "Local_Y"
    metres = [(v, f, y * FT_M, ln * FT_M, w * FT_M, sp * FT_M, lane)
              for v, f, y, ln, w, sp, lane in ROWS]
    write_site_csv(tmp_path / "metres.csv", metres)
    cases["metres.csv"] = "looks like it is in metres"
    with gzip.open(tmp_path / "real.csv.gz", "wt") as fh:
        fh.write(good.read_text())
    blob = gzip.compress(good.read_bytes() * 100)
    (tmp_path / "cut.csv.gz").write_bytes(blob[: len(blob) // 2])
    cases["cut.csv.gz"] = "the gzip file is cut off"  # not taken for Ctrl-C
    (tmp_path / "long.csv").write_text(text[0] + "\n" + "9" * 100_000 + "\n")
    cases["long.csv"] = "long.csv:2: a line longer than"
    (tmp_path / "id.csv").write_text("\n".join(text[:2] + ["9" * 20 + text[2][1:]]) + "\n")
    cases["id.csv"] = "id.csv:3: column Vehicle_ID: 1e+20 is not an integer"
    (tmp_path / "twice.csv").write_text("\n".join(
        [text[0].replace("Time_Headway", "Local_Y")] + text[1:]) + "\n")
    cases["twice.csv"] = "column Local_Y appears 2 times"
    write_site_csv(tmp_path / "jump.csv", ROWS[:4] + [(2, 11, 5133.3, 0.0, 0.0, 33.0, 2)])
    cases["jump.csv"] = "jump.csv:6: vehicle 2 moves 1525.0 m between frames 10 and 11"
    return cases


FT_M = 0.3048


def test_bad_ngsim_files_get_one_line_and_exit_2(tmp_path):
    from tests.scenarios.test_ngsim import ROWS, write_site_csv

    for name, says in _ngsim_cases(tmp_path).items():
        r = run("scenes", "--source", "ngsim", "--data", str(tmp_path / name), "--count", "1",
                "--out", str(tmp_path / "s.jsonl"))
        assert r.returncode == 2 and says in r.stderr, (name, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    r = run("scenes", "--source", "ngsim", "--data", str(tmp_path / "good.csv"), "--location",
            "i-80", "--count", "1", "--out", str(tmp_path / "s.jsonl"))
    assert r.returncode == 2 and "--location" in r.stderr
    # A real gzip file reads like the plain one (then fails on the rule: 2 vehicles only).
    r = run("scenes", "--source", "ngsim", "--data", str(tmp_path / "real.csv.gz"), "--count",
            "1", "--out", str(tmp_path / "s.jsonl"))
    assert r.returncode == 2 and "qualified" in r.stderr, r.stderr
    # Data that reads but looks wrong: one warning line naming it, then the run goes on.
    write_site_csv(tmp_path / "overlap.csv", [*ROWS, (4, 10, 101.0, 0.0, 0.0, 30.0, 2)])
    r = run("scenes", "--source", "ngsim", "--data", str(tmp_path / "overlap.csv"),
            "--count", "1", "--out", str(tmp_path / "s.jsonl"))
    warning, error = r.stderr.strip().splitlines()
    assert warning.startswith("platoonlc: warning: ") and "vehicles 1 and 4" in warning
    assert r.returncode == 2 and "qualified" in error, r.stderr


def test_no_subcommand_prints_the_help_and_python_m_works():
    r = run()
    assert r.returncode == 0 and r.stdout.startswith("Usage: platoonlc")
    assert "\n  simulate" in r.stdout and r.stderr == ""  # the help as --help shows it
    m = subprocess.run([sys.executable, "-m", "platoonlc", "--version"], capture_output=True,
                       text=True, timeout=60)
    assert m.returncode == 0 and "platoonlc, version" in m.stdout
    assert (Path(__file__).parents[1] / "LICENSE").read_text().startswith("MIT License")


def test_progress_bars_only_on_a_terminal(tmp_path):
    # stderr is a pipe here: no bar, whatever the command (and none with --quiet either).
    r = run("simulate", "--strategy", "passive", "--duration", "0.2", "--out",
            str(tmp_path / "a"))
    assert r.returncode == 0 and "step/s" not in r.stderr and "%|" not in r.stderr
    from platoonlc import progress

    progress.set_quiet(False)
    assert progress.shown() is sys.stderr.isatty()
    progress.set_quiet(True)
    assert not progress.shown()
    progress.set_quiet(False)


def _stderr_on_a_terminal(*args, size=(24, 100)) -> str:
    """Run the CLI with its standard error on a pseudo-terminal of ``size`` (lines,
    columns); what it drew there."""
    import os
    import pty

    master, slave = pty.openpty()
    import fcntl
    import struct
    import termios

    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", *size, 0, 0))
    proc = subprocess.Popen([EXE, *args], stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=120)
    os.close(master)
    return b"".join(chunks).decode(errors="replace")


def test_progress_bars_are_drawn_on_a_terminal_unless_quiet(tmp_path):
    drawn = _stderr_on_a_terminal("simulate", "--strategy", "passive", "--duration", "0.2",
                                  "--out", str(tmp_path / "a"))
    assert "step" in drawn and "100%" in drawn, drawn
    # a terminal that reports a size of 0 x 0 (script -qc) gets a bar of 80 columns
    drawn = _stderr_on_a_terminal("simulate", "--strategy", "passive", "--duration", "0.2",
                                  "--out", str(tmp_path / "zero"), size=(0, 0))
    assert "100%" in drawn, drawn
    quiet = _stderr_on_a_terminal("--quiet", "simulate", "--strategy", "passive",
                                  "--duration", "0.2", "--out", str(tmp_path / "b"))
    assert "step" not in quiet, quiet
    assert (tmp_path / "b" / "summary.json").exists()  # it ran, without a bar


def test_a_run_folder_is_not_overwritten_without_force(tmp_path):
    out = tmp_path / "run"
    args = ["simulate", "--strategy", "passive", "--duration", "0.2", "--out", str(out)]
    assert run(*args).returncode == 0
    before = (out / "summary.json").read_text()
    r = run(*args)
    assert r.returncode == 2 and "--force" in r.stderr and len(r.stderr.splitlines()) == 1
    assert (out / "summary.json").read_text() == before
    assert run(*args, "--force").returncode == 0
    # no temporary files are left beside the results
    assert not [p.name for p in out.iterdir() if ".tmp" in p.name]


def test_atomic_writes_leave_the_old_file_or_the_new_one(tmp_path):
    from platoonlc.fileio import atomic_path, write_text_atomic

    target = tmp_path / "trajectories.csv"
    write_text_atomic(target, "old\n")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half a fi")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "old\n"  # the interrupted write changed nothing
    assert [p.name for p in tmp_path.iterdir()] == ["trajectories.csv"]  # nor left debris
    write_text_atomic(target, "new\n")
    assert target.read_text() == "new\n"


def test_fault_campaign_from_a_fault_file(tmp_path):
    rows = tmp_path / "faults.toml"
    rows.write_text("[nominal]\n\n[late-and-lossy.faults]\nv2v_latency_steps = 4\n"
                    "v2v_loss = 0.2\n\n[with-aeb.aeb]\nenabled = true\n")
    out = tmp_path / "fc"
    r = run("benchmark", "--source", "synthetic", "--count", "1", "--duration", "1",
            "--faults", str(rows), "--save-trajectories", "--out", str(out))
    assert r.returncode == 0, r.stderr
    # the benchmark options reach every row's benchmark
    assert len(list((out / "late-and-lossy" / "trajectories").glob("*.parquet"))) == 2
    table = json.loads((out / "faults.json").read_text())
    assert [row["row"] for row in table] == ["nominal", "late-and-lossy", "with-aeb"]
    assert table[2]["strategies"]["passive"]["runs_with_aeb"] == 0  # 1 s of calm traffic
    assert table[0]["strategies"]["facilitator"]["v2v_lost"] == 0
    assert table[1]["strategies"]["facilitator"]["v2v_lost"] > 0
    md = (out / "faults.md").read_text()
    # every row says which faults were on and whether the emergency layer was
    assert ("| late-and-lossy | V2V latency 4 steps; V2V loss 0.2 | on | facilitator |" in md
            and "| nominal | none | on | passive |" in md and "runs with AEB braking" in md)
    assert "Faults injected: V2V latency 4 steps; V2V loss 0.2." in (
        out / "late-and-lossy" / "summary.md").read_text()
    assert (out / "late-and-lossy" / "summary.md").exists()
    for text, says in (("[bad.faults]\nv2v_loss = 2.0\n", "v2v_loss"),
                       ("[bad.faults]\nwarp = 1\n", "unknown config field"),
                       ("not toml [", "fault file")):
        rows.write_text(text)
        r = run("benchmark", "--source", "synthetic", "--count", "1", "--faults", str(rows),
                "--out", str(tmp_path / "bad"))
        assert r.returncode == 2 and says in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


def test_upper_bounds_on_counts_and_workers(tmp_path):
    r = run("scenes", "--count", str(10**12), "--out", str(tmp_path / "s.jsonl"))
    assert r.returncode == 2 and "--count must be in 1..100000" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    # More workers than CPUs: a warning line, and no more workers than runs are started.
    import os

    many = 50 * (os.cpu_count() or 1)
    r = run("benchmark", "--source", "synthetic", "--count", "1", "--duration", "0.5",
            "--strategies", "passive", "--workers", str(many), "--out", str(tmp_path / "b"))
    assert r.returncode == 0, r.stderr
    warning = [ln for ln in r.stderr.splitlines() if ln.startswith("platoonlc: warning:")]
    from platoonlc.planning import hpipm

    # (and, where the native QP path is off, the line that says so: the benchmark's own)
    fallback = hpipm.unavailable_reason() is not None
    assert len(warning) == 1 + fallback and f"--workers {many} on" in warning[0], r.stderr


def test_faults_in_the_config_are_named_in_every_report(tmp_path):
    cfg = tmp_path / "lossy.toml"
    cfg.write_text("[faults]\nv2v_loss = 0.3\n")
    out = tmp_path / "plain"
    r = run("benchmark", "--source", "synthetic", "--count", "1", "--duration", "0.5",
            "--strategies", "passive", "--config", str(cfg), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "Faults injected: V2V loss 0.3." in (out / "summary.md").read_text()
    assert json.loads((out / "summary.json").read_text())["faults"] == "V2V loss 0.3"
    # A fault campaign over such a config warns, and its nominal row is not labelled clean.
    rows = tmp_path / "rows.toml"
    rows.write_text("[nominal]\n")
    out = tmp_path / "campaign"
    r = run("benchmark", "--source", "synthetic", "--count", "1", "--duration", "0.5",
            "--strategies", "passive", "--config", str(cfg), "--faults", str(rows),
            "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and "V2V loss 0.3" in r.stderr
    assert "| nominal | V2V loss 0.3 | on | passive |" in (out / "faults.md").read_text()


_BAD_CONFIGS = [
    (b"[simulation]\nduration = 1.0 # \xff\xfe\n", "not UTF-8"),
    (b"[simulation]\nduration = inf\n", "simulation.duration"),
    (b"[simulation]\nduration = 1e9\n", "simulation.duration"),
    (b"[simulation]\nseed = -1\n", "simulation.seed"),
    (b"[road]\ncurvature = nan\n", "road.curvature"),
    (b"[planner]\nc_s = nan\n", "planner.c_s"),
    (b"[simulation]\nnpc_lateral_gain = nan\n", "simulation.npc_lateral_gain"),
    (b"[planner]\nmax_iter = 0\n", "planner.max_iter"),
    (b"[planner]\ntol = -1\n", "planner.tol"),
    (b"[faults]\nv2v_loss = 1.5\n", "faults.v2v_loss"),
    (b"[coordination]\nn_cavs = 7\n", "coordination.n_cavs must be in 2..6"),
    (b"[planner]\nhorizon = 10000\n", "planner.horizon must be in 2..400"),
    (b"[planner]\nhorizon = 9223372036854775807\n", "planner.horizon must be in 2..400"),
    (b"[coordination]\nrear_safe_decel = nan\n", "coordination.rear_safe_decel"),
    (b"[coordination]\nrestart_after_s = -0.5\n", "coordination.restart_after_s"),
    (b"[planner]\nbrake_jerk = -2\n", "planner.brake_jerk"),
    (b"[simulation]\ndt = 100.0\n", "at least one step"),
    (b"[planner]\ndt = 0.1\n[simulation]\ndt = 0.05\n", "planner.dt = 0.1 is simulation.dt now"),
    (b"[traffic]\nmodel = \"vissim\"\n", "traffic.model"),
    (b"[traffic]\nreaction_min = 2.0\n", "traffic.reaction_min"),
]


@pytest.mark.parametrize("text, says", _BAD_CONFIGS)
def test_bad_config_files_through_the_real_cli(tmp_path, text, says):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(text)
    r = run("simulate", "--strategy", "passive", "--config", str(cfg), "--out",
            str(tmp_path / "o"))
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_config_with_a_bad_file_prints_nothing_but_the_error(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[coordination]\nrear_safe_decel = -1\n")
    r = run("config", "--config", str(cfg))
    assert r.returncode == 2 and r.stdout == "" and "rear_safe_decel" in r.stderr


def _scene_files(tmp_path):
    from platoonlc.scenarios.builtin import builtin_scene

    good = builtin_scene().to_dict()
    cases = []
    raw = tmp_path / "utf.json"
    raw.write_bytes(b'{"id": "\xff\xfe"}')
    cases.append((str(raw), "not UTF-8"))
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    cases.append((str(deep), "nested too deeply"))
    inf = tmp_path / "inf.json"
    inf.write_text(json.dumps(good).replace('"frame": null', '"frame": Infinity'))
    cases.append((str(inf), "frame must be an integer, got inf"))
    seven = json.loads(json.dumps(good))
    seven["vehicles"] += [{"id": 900 + k, "role": "cav", "cav_index": 4 + k, "lane": "OL",
                           "s": -100.0 - 10 * k, "v": 10.0, "length": 4.47, "width": 2.0}
                          for k in range(4)]
    (tmp_path / "seven.json").write_text(json.dumps(seven))
    cases.append((str(tmp_path / "seven.json"), "7 CAVs"))
    lines = tmp_path / "s.jsonl"
    lines.write_text(json.dumps(good) + "\n")
    cases.append((f"{lines}:²", "no scene with id"))  # not an index: a scene id (none such)
    rep = json.loads(json.dumps(good))
    rep["vehicles"][1]["id"] = rep["vehicles"][0]["id"]
    (tmp_path / "rep.json").write_text(json.dumps(rep))
    cases.append((str(tmp_path / "rep.json"), "repeat"))
    frac = json.loads(json.dumps(good))
    frac["vehicles"][0]["id"] = 7.9
    (tmp_path / "frac.json").write_text(json.dumps(frac))
    cases.append((str(tmp_path / "frac.json"), "vehicle id"))
    return cases


def test_bad_scene_files_through_the_real_cli(tmp_path):
    for spec, says in _scene_files(tmp_path):
        r = run("simulate", "--strategy", "passive", "--scene", spec, "--out",
                str(tmp_path / "o"))
        assert r.returncode == 2 and says in r.stderr, (spec, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_more_bad_cli_values(tmp_path):
    for args, says in ((["scenes", "--count", "2", "--n-cavs", "50"], "--n-cavs must be in"),
                       (["scenes", "--count", "1", "--out", "/proc/x/s.jsonl"], "cannot write"),
                       (["benchmark", "--count", "1", "--out", "/proc/x"], "cannot write")):
        if "--out" not in args:
            args = [*args, "--out", str(tmp_path / "s.jsonl")]
        r = run(*args)
        assert r.returncode == 2 and says in r.stderr, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("text, field", [
    ("[plant]\nmodel = 'rigid'\n", "plant.model"),
    ("[plant]\nmu = 2.5\n", "plant.mu"),
    ("[vehicle]\nlat_jerk_max = -1.0\n", "vehicle.lat_jerk_max"),
    ("[planner]\nsafe_distance = 'fast'\n", "planner.safe_distance"),
    ("[coordination]\nlc_duration_s = -6.0\n", "coordination.lc_duration_s"),
    ("[planner]\nsafe_distance = 'rss'\nrss_brake = 9.5\n", "aeb.decel"),
])
def test_bad_physical_fields_are_one_line_and_exit_2(tmp_path, text, field):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    r = run("simulate", "--strategy", "passive", "--preset", "default", "--out",
            str(tmp_path / "o"), "--config", str(cfg))
    assert r.returncode == 2 and field in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_the_physical_preset_runs_and_reports_its_motion(tmp_path):
    out = tmp_path / "run"
    r = run("simulate", "--strategy", "facilitator", "--preset", "default", "--duration",
            "2.0", "--out", str(out))
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["motion"]) >= {"max_long_jerk", "max_lat_accel", "max_lat_jerk",
                                      "lane_change_s", "emergency_steps"}
    assert summary["first_collision"] is None


def test_demo_runs_both_strategies_and_a_config_files_duration_wins(tmp_path):
    # --duration, else the config file's simulation.duration, else the demo's own 40 s.
    conf = tmp_path / "c.toml"
    conf.write_text("[simulation]\nduration = 0.5\n")
    for args in (["--duration", "0.5"], ["--config", str(conf)]):
        out = tmp_path / args[0].strip("-")
        r = run("demo", "--out", str(out), *args)
        assert r.returncode == 0, r.stderr
        assert "| facilitator |" in (out / "comparison.md").read_text()
        for strategy in ("facilitator", "passive"):
            summary = json.loads((out / strategy / "summary.json").read_text())
            assert summary["config"]["simulation"]["duration"] == 0.5
            assert summary["config"]["plant"]["model"] == "single_track"  # the default car


@pytest.mark.parametrize("args, says", [
    (["simulate", "--strategy", "passive", "--out", ""], "'--out': must not be empty"),
    (["benchmark", "--source", "synthetic", "--count", "1", "--out", ""],
     "'--out': must not be empty"),
    (["scenes", "--count", "1", "--out", " "], "'--out': must not be empty"),
    (["simulate", "--strategy", "passive", "--out", "OUT", "--scene", ""],
     "--scene must not be empty"),
    (["simulate", "--strategy", "passive", "--out", "OUT", "--duration", "0.01"],
     "shorter than one step"),
    (["benchmark", "--source", "synthetic", "--count", "1", "--out", "OUT", "--duration",
      "0.01"], "shorter than one step"),
])
def test_empty_paths_and_zero_step_runs_are_refused(tmp_path, args, says):
    # An unset $OUT must not write into the current directory; a run of no step has
    # nothing to measure. Both are refused before anything runs (issue 23).
    args = [str(tmp_path / "out") if a == "OUT" else a for a in args]
    r = subprocess.run([EXE, *args], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert r.returncode == 2 and says in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_benchmark_runs_the_scenes_of_a_file(tmp_path):
    scenes = tmp_path / "s.jsonl"
    assert run("scenes", "--count", "2", "--seed", "3", "--out", str(scenes)).returncode == 0
    ids = [json.loads(line)["id"] for line in scenes.read_text().splitlines()]
    out = tmp_path / "b"
    r = run("benchmark", "--scenes", str(scenes), "--count", "1", "--strategies", "passive",
            "--duration", "0.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert pd.read_csv(out / "results.csv")["scene_id"].tolist() == ids[:1]
    for argv, says in ((["--count", "3"], "--count must be in 1..2"),
                       (["--source", "ngsim"], "takes no --source"),
                       (["--n-cavs", "4"], "pass --n-cavs to match")):
        r = run("benchmark", "--scenes", str(scenes), *argv, "--out", str(tmp_path / "x"))
        assert r.returncode == 2 and says in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    r = run("benchmark", "--out", str(tmp_path / "y"))
    assert r.returncode == 2 and "--count is required" in r.stderr, r.stderr
    # several scenes in a file named .json: named as such, not "Extra data"
    two = tmp_path / "two.json"
    two.write_text(scenes.read_text())
    r = run("simulate", "--strategy", "passive", "--scene", str(two), "--out",
            str(tmp_path / "z"))
    assert r.returncode == 2 and "holds 2 scenes: name one" in r.stderr, r.stderr


def test_off_a_terminal_long_work_logs_plain_progress_lines(tmp_path):
    # stderr is a pipe: no bar, but once an interval has passed a line with the figures
    # (here every 0.2 s; by default every 30 s), one per line, and the last one at the end.
    env = {**os.environ, "PLATOONLC_LOG_INTERVAL": "0.2"}
    r = subprocess.run([EXE, "simulate", "--strategy", "passive", "--duration", "2",
                        "--out", str(tmp_path / "a")], capture_output=True, text=True,
                       timeout=300, env=env)
    assert r.returncode == 0 and "\r" not in r.stderr and "%|" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "steps (" in ln]
    assert len(lines) >= 2, r.stderr
    assert lines[-1].startswith("passive: 40/40 steps (100 %)") and "ETA" in lines[-1]
    assert len(set(lines)) == len(lines)
