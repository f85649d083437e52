"""The benchmark runner: report files, resume after a kill, refusal to mix, the Ray backend."""

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

from platoonlc.experiment.report import TIME_COLUMNS
from tests.test_cli import EXE, run

#: A tiny benchmark: 3 synthetic scenes x 2 strategies, 2 s each.
ARGS = ["benchmark", "--source", "synthetic", "--count", "3", "--seed", "4", "--duration", "2"]


def stored(out) -> int:
    db = out / "results.sqlite"
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(db, timeout=5) as con:
            return con.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def results(out) -> pd.DataFrame:
    return pd.read_csv(out / "results.csv").drop(columns=list(TIME_COLUMNS))


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "full"
    r = run(*ARGS, "--workers", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out, r


def test_report_files(uninterrupted):
    out, r = uninterrupted
    for name in ("results.csv", "summary.json", "summary.md", "completion_times.png",
                 "scenes.jsonl"):
        assert (out / name).stat().st_size > 0
    df = pd.read_csv(out / "results.csv")
    assert len(df) == 6 and set(df.strategy) == {"passive", "facilitator"}
    assert {"scene_id", "completed", "completion_time_s", "collisions", "min_gap_m",
            "solver_failures"} <= set(df.columns)
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["strategies"]) == {"passive", "facilitator"}
    assert "facilitator_superset" in summary
    assert "| passive |" in (out / "summary.md").read_text() and "| passive |" in r.stdout
    # Comfort per run in results.csv, and its distribution per strategy in the report.
    assert {"comfort_max_jerk", "comfort_rms_jerk", "comfort_max_steer_rate",
            "comfort_max_lat_accel", "comfort_accel_reversals"} <= set(df.columns)
    assert (df.comfort_max_jerk > 0).all()
    fac = summary["strategies"]["facilitator"]["comfort"]
    assert fac["max_jerk"]["median"] <= fac["max_jerk"]["p90"] <= fac["max_jerk"]["max"]
    assert fac["max_jerk"]["max"] == pytest.approx(
        df[df.strategy == "facilitator"].comfort_max_jerk.max(), abs=1e-3)
    assert "| largest jerk [m/s³] |" in (out / "summary.md").read_text()


def test_resume_after_a_kill_redoes_nothing_and_loses_nothing(uninterrupted, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([EXE, *ARGS, "--workers", "1", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    while stored(out) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the runner and its worker processes, mid-run
    proc.wait()
    done = stored(out)
    assert 1 <= done < 6, f"the kill should land mid-run, {done} runs were stored"
    again = run(*ARGS, "--workers", "1", "--out", str(out))
    assert again.returncode == 2 and "--resume" in again.stderr  # refuses to overwrite
    r = run(*ARGS, "--workers", "1", "--out", str(out), "--resume")
    assert r.returncode == 0, r.stderr
    assert f"resuming: {done} of 6 runs already stored, {6 - done} to run" in r.stderr
    pd.testing.assert_frame_equal(results(out), results(uninterrupted[0]))


def test_resume_with_other_scenes_is_refused(uninterrupted, tmp_path):
    out = tmp_path / "mix"
    assert run(*ARGS, "--out", str(out)).returncode == 0
    r = run(*ARGS[:-2], "--duration", "2", "--seed", "5", "--out", str(out), "--resume")
    assert r.returncode == 2 and "holds results of other scenes, another config" in r.stderr


@pytest.mark.parametrize("extra, needle", [
    (["--strategies", "passive,bogus"], "--strategies"),
    (["--workers", "0"], "--workers"),
    (["--count", "0"], "--count"),
    (["--source", "ngsim"], "--data"),
    (["--backend", "slurm"], "--backend"),
])
def test_bad_benchmark_options(tmp_path, extra, needle):
    args = [a for a in ARGS if a not in ("--count", "3")] if "--count" in extra else list(ARGS)
    r = run(*args, "--out", str(tmp_path / "x"), *extra)
    assert r.returncode == 2
    assert needle in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_ray_backend_on_two_local_cpus(uninterrupted, tmp_path):
    pytest.importorskip("ray", reason="Ray is the optional extra platoonlc[ray]")
    out = tmp_path / "ray"
    r = run(*ARGS, "--workers", "2", "--backend", "ray", "--out", str(out))
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(results(out), results(uninterrupted[0]))


@pytest.fixture
def ray_head():
    """A real single-node Ray cluster (``ray start --head``) with token authentication,
    stopped (its whole process group) afterwards; yields (address, client environment)."""
    pytest.importorskip("ray", reason="Ray is the optional extra platoonlc[ray]")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": secrets.token_hex(16),
           "RAY_USAGE_STATS_ENABLED": "0"}
    tmp = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's sockets live there
    ray_exe = str(Path(sys.executable).with_name("ray"))
    head = subprocess.Popen([ray_exe, "start", "--head", "--block", f"--port={port}",
                             "--num-cpus=2", "--include-dashboard=false",
                             "--disable-usage-stats", f"--temp-dir={tmp}"],
                            env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert head.poll() is None and time.monotonic() < deadline, "no Ray head"
                time.sleep(0.5)
        yield f"127.0.0.1:{port}", env
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGKILL)  # what is left of the group
        head.wait(timeout=30)
        shutil.rmtree(tmp, ignore_errors=True)


def test_ray_backend_joins_a_running_cluster(uninterrupted, ray_head, tmp_path):
    address, env = ray_head
    out = tmp_path / "joined"
    r = run(*ARGS, "--workers", "2", "--backend", "ray", "--ray-address", address,
            "--out", str(out), env=env)
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(results(out), results(uninterrupted[0]))


def test_ray_address_where_no_cluster_answers_is_one_line_and_fast(tmp_path):
    pytest.importorskip("ray", reason="Ray is the optional extra platoonlc[ray]")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "x"
    t0 = time.monotonic()
    r = run(*ARGS, "--backend", "ray", "--ray-address", f"127.0.0.1:{port}", "--out", str(out))
    assert r.returncode == 2
    assert "no Ray cluster answers" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert time.monotonic() - t0 < 30
    assert not out.exists()


def _workers_of(pid: int) -> list[int]:
    """Process ids of the spawned worker processes below ``pid``."""
    out = []
    for child in Path("/proc").iterdir():
        if not child.name.isdigit():
            continue
        try:
            stat = (child / "stat").read_text().rsplit(")", 1)[1].split()
            cmd = (child / "cmdline").read_bytes()
        except OSError:
            continue
        if int(stat[1]) == pid and b"spawn_main" in cmd:
            out.append(int(child.name))
    return out


def test_a_worker_killed_by_the_os_is_an_error_row_not_a_stop(uninterrupted, tmp_path):
    out = tmp_path / "oom"
    proc = subprocess.Popen([EXE, *ARGS, "--workers", "2", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    victims = []
    while not victims and time.monotonic() < deadline and proc.poll() is None:
        if stored(out) >= 1:
            victims = _workers_of(proc.pid)
        time.sleep(0.05)
    assert victims, "no worker process to kill"
    os.kill(victims[0], signal.SIGKILL)  # as the OOM killer would
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1, err  # the benchmark went on, and says runs failed
    assert "failed with an error" in err and "--resume" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["errors"] and all("worker process died" in e["message"]
                                     for e in summary["errors"])
    assert "Runs that failed with an error" in (out / "summary.md").read_text()
    assert stored(out) + len(summary["errors"]) == 6
    # --resume runs the failed ones again; then the results equal an uninterrupted run.
    r = run(*ARGS, "--workers", "2", "--out", str(out), "--resume")
    assert r.returncode == 0, r.stderr
    assert json.loads((out / "summary.json").read_text())["errors"] == []
    pd.testing.assert_frame_equal(results(out), results(uninterrupted[0]))


def test_store_bad_states_are_one_line_and_exit_2(uninterrupted, tmp_path):
    # A corrupt store, resumed.
    bad = tmp_path / "corrupt"
    bad.mkdir()
    (bad / "results.sqlite").write_bytes(b"this is not SQLite" * 200)
    r = run(*ARGS, "--out", str(bad), "--resume")
    assert r.returncode == 2 and "not a benchmark store" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    # A start that failed before any run (Ray missing, or a fake Ray address) leaves no
    # store that refuses the next run.
    failed = tmp_path / "failed"
    r = run(*ARGS, "--backend", "ray", "--ray-address", "127.0.0.1:1", "--out", str(failed))
    assert r.returncode == 2
    empty = tmp_path / "empty"
    empty.mkdir()
    from platoonlc.experiment.store import ResultStore

    ResultStore.open(empty, "an earlier, failed start", resume=False).close()
    r = run(*ARGS, "--count", "1", "--duration", "0.5", "--out", str(empty))
    assert r.returncode == 0, r.stderr
    # compare with no run in common
    other = tmp_path / "other"
    assert run(*ARGS, "--count", "1", "--seed", "9", "--duration", "0.5", "--out",
               str(other)).returncode == 0
    r = run("compare", str(empty), str(other))
    assert r.returncode == 2 and "no run in common" in r.stderr, r.stderr


def test_the_fingerprint_holds_the_version_and_a_second_benchmark_is_locked_out(tmp_path):
    from platoonlc.config import Config
    from platoonlc.experiment import runner
    from platoonlc.experiment.store import ResultStore, StoreError
    from platoonlc.scenarios.builtin import builtin_scene

    scenes, cfg = [builtin_scene()], Config()
    a = runner.fingerprint(scenes, cfg)
    old = runner.__version__
    try:
        runner.__version__ = "0.0.0-other"
        assert runner.fingerprint(scenes, cfg) != a
    finally:
        runner.__version__ = old
    first = ResultStore.open(tmp_path, a, resume=False)
    try:
        with pytest.raises(StoreError, match=f"pid {os.getpid()}"):
            ResultStore.open(tmp_path, a, resume=True)
        # and from another process, through the real CLI
        r = run(*ARGS, "--out", str(tmp_path), "--resume")
        assert r.returncode == 2 and "another benchmark" in r.stderr, r.stderr
    finally:
        first.close()
    ResultStore.open(tmp_path, a, resume=True).close()  # free again once closed


def test_the_kill_and_resume_check_sees_a_changed_or_missing_run(uninterrupted, tmp_path):
    """scripts/kill_resume.py's run-by-run comparison (the 1000-scene check of
    docs/results.md): equal to itself, and every kind of difference is caught."""
    import importlib.util

    import numpy as np

    from platoonlc.experiment.store import pack_inputs

    path = Path(__file__).parents[2] / "scripts" / "kill_resume.py"
    spec = importlib.util.spec_from_file_location("kill_resume", path)
    kr = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(kr)
    ref = uninterrupted[0]
    same = kr.compare(ref, ref)
    assert same["runs_reference"] == same["runs_resumed"] == 6
    assert not (same["missing"] or same["summary_differs"] or same["inputs_differ"])
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(ref / "results.sqlite", other / "results.sqlite")
    with sqlite3.connect(other / "results.sqlite") as con:
        (summary,), = con.execute("SELECT summary FROM runs WHERE scene_index = 0 AND "
                                  "strategy = 'passive'")
        d = json.loads(summary)
        d["wall_s"] += 1.0  # the machine's figures may differ ...
        con.execute("UPDATE runs SET summary = ? WHERE scene_index = 0 AND "
                    "strategy = 'passive'", (json.dumps(d),))
    assert not kr.compare(ref, other)["summary_differs"]
    with sqlite3.connect(other / "results.sqlite") as con:
        d["min_gap_m"] += 1e-9  # ... the run's may not
        con.execute("UPDATE runs SET summary = ? WHERE scene_index = 0 AND "
                    "strategy = 'passive'", (json.dumps(d),))
        con.execute("UPDATE runs SET inputs = ? WHERE scene_index = 1",
                    (pack_inputs(np.zeros((1, 3, 2))),))
        con.execute("DELETE FROM runs WHERE scene_index = 2 AND strategy = 'facilitator'")
    diff = kr.compare(ref, other)
    assert diff["summary_differs"] == [[0, "passive"]]
    assert sorted(diff["inputs_differ"]) == [[1, "facilitator"], [1, "passive"]]
    assert diff["missing"] == [[2, "facilitator"]]


def _children_of(pid: int) -> list[int]:
    """Process ids of every process whose parent is ``pid`` (workers, resource tracker)."""
    out = []
    for child in Path("/proc").iterdir():
        if child.name.isdigit():
            try:
                stat = (child / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(stat[1]) == pid:
                out.append(int(child.name))
    return out


def _cmdline(pid: int) -> str:
    """The command line of ``pid``, for a message (empty once it has ended)."""
    try:
        return (Path("/proc") / str(pid) / "cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie waiting for its reaper has ended)."""
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] \
            != "Z"
    except OSError:
        return False


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killing_the_benchmark_leaves_no_process_behind(uninterrupted, tmp_path, sig):
    out = tmp_path / f"orphans-{sig.name}"
    proc = subprocess.Popen([EXE, *ARGS, "--workers", "2", "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    workers: list[int] = []
    while len(workers) < 2 and time.monotonic() < deadline and proc.poll() is None:
        workers = _workers_of(proc.pid)
        time.sleep(0.05)
    assert len(workers) == 2, "the benchmark started no workers"
    children = _children_of(proc.pid)
    os.kill(proc.pid, sig)  # the parent alone, as `kill` or the OOM killer would
    _, err = proc.communicate(timeout=30)
    if sig == signal.SIGTERM:  # handled as Ctrl-C: one line, the status of an abort
        assert proc.returncode == 130 and "aborted" in err
    gone = time.monotonic() + 10
    while any(_alive(c) for c in children) and time.monotonic() < gone:
        time.sleep(0.1)
    left = [c for c in children if _alive(c)]
    assert not left, f"processes left behind: {left}"
    # What was stored resumes to the uninterrupted results.
    r = run(*ARGS, "--workers", "2", "--out", str(out), "--resume")
    assert r.returncode == 0, r.stderr
    pd.testing.assert_frame_equal(results(out), results(uninterrupted[0]))


def test_sigterm_stops_a_benchmark_mid_run_within_seconds(tmp_path):
    # One run of 120 s takes half a minute of CPU or more: SIGTERM must not wait for it.
    out = tmp_path / "long"
    proc = subprocess.Popen([EXE, "benchmark", "--source", "synthetic", "--count", "1",
                             "--seed", "4", "--duration", "120", "--strategies", "passive",
                             "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    workers: list[int] = []
    while not workers and time.monotonic() < deadline and proc.poll() is None:
        workers = _workers_of(proc.pid)
        time.sleep(0.05)
    assert workers, "the benchmark started no worker"
    time.sleep(2.0)  # the worker is in its run now
    children = _children_of(proc.pid)
    sent = time.monotonic()
    os.kill(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    took = time.monotonic() - sent
    assert proc.returncode == 130 and "aborted" in err, err
    assert took < 5.0, f"the parent took {took:.1f} s to stop"
    # Its children end within the same 5 s: the worker is terminated, and multiprocessing's
    # resource tracker ends when it reads the end of its pipe, a moment after the parent.
    names = {c: _cmdline(c) for c in children}
    while any(_alive(c) for c in children) and time.monotonic() < sent + 5.0:
        time.sleep(0.05)
    left = [names[c] for c in children if _alive(c)]
    assert not left, f"processes left behind 5 s after SIGTERM: {left}"
    assert not (out / "results.csv").exists()  # nothing of the unfinished run


def test_the_workers_get_one_blas_thread_unless_the_user_chose(monkeypatch):
    from platoonlc.experiment import runner

    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    with runner._worker_env():
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    assert "OPENBLAS_NUM_THREADS" not in os.environ
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")
    with runner._worker_env():
        assert os.environ["OPENBLAS_NUM_THREADS"] == "2"
    assert os.environ["OPENBLAS_NUM_THREADS"] == "2"


def test_a_benchmark_on_the_fallback_qp_path_says_so(tmp_path):
    """Where the native QP path is off, the benchmark warns that its results are the
    plugin's (LC_feasible admits fewer lane changes with it, docs/results.md); with the
    plugin chosen in the config it does not."""
    short = ["benchmark", "--source", "synthetic", "--count", "1", "--duration", "0.5",
             "--strategies", "passive"]
    env = {**os.environ, "PLATOONLC_NATIVE_QP": "0"}
    r = run(*short, "--out", str(tmp_path / "auto"), env=env)
    assert r.returncode == 0, r.stderr
    assert "warning: the native QP path is turned off (PLATOONLC_NATIVE_QP=0)" in r.stderr
    cfg = tmp_path / "plugin.toml"
    cfg.write_text('[planner]\nqp_solver = "casadi"\n')
    r = run(*short, "--config", str(cfg), "--out", str(tmp_path / "plugin"), env=env)
    assert r.returncode == 0, r.stderr
    assert "native QP path" not in r.stderr


def test_the_cpu_ratio_script_names_a_bad_revision_in_one_line(tmp_path):
    """scripts/cpu_ratio.py (issue 20's alternated CPU measurement): bad input is one line
    and exit status 2, before any worktree or benchmark."""
    script = Path(__file__).parents[2] / "scripts" / "cpu_ratio.py"
    for extra, word in ((["--ref", "no-such-revision"], "not a commit"),
                        (["--rounds", "0"], "at least 1")):
        r = subprocess.run([sys.executable, str(script), *extra, "--out", str(tmp_path)],
                           capture_output=True, text=True)
        assert r.returncode == 2, r.stderr
        assert r.stderr.count("\n") == 1 and word in r.stderr
    assert not (tmp_path / "trees").exists()
