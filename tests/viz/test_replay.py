"""replay.html: the packed data, and the page played in a real headless Chromium."""

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import simulate
from platoonlc.viz.replay import replay_data, write_replay

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def page_file(tmp_path_factory):
    cfg = Config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=4.0))
    scene = builtin_scene()
    res = simulate(scene, "facilitator", cfg, record_plans=True)
    path = tmp_path_factory.mktemp("replay") / "replay.html"
    data = replay_data(res.log, scene.road(cfg.road), "builtin: facilitator </script>", 1,
                       None, res.plans)
    write_replay(path, data)
    return path, data, res


def test_the_data_are_packed_and_complete(page_file):
    path, data, res = page_file
    assert data["frames"] == 80 and len(data["vehicles"]) == res.log.vehicle_id.nunique()
    i = next(k for k, v in enumerate(data["vehicles"]) if v["cav"] == 1)
    cav1 = res.log[res.log.cav_index == 1]
    np.testing.assert_allclose(np.array(data["tracks"][i]["s"]) / 100, cav1.s, atol=0.006)
    assert set(data["plans"]) == {"1", "2", "3"} and len(data["plans"]["1"]) == 80
    text = path.read_text()
    assert "http" not in text.split('<script id="data"')[0]  # nothing fetched
    assert "</script> " not in text.split('<script id="data"')[1].split("</script>")[0]
    assert path.stat().st_size < 3_000_000


def test_a_step_without_a_plan_draws_none(page_file):
    # A failed solve leaves the step's plan NaN: the page gets null there, not integers made
    # from NaN.
    _, _, res = page_file
    plans = {k: v.copy() for k, v in res.plans.items()}
    plans[2][5] = np.nan
    cfg = Config()
    data = replay_data(res.log, builtin_scene().road(cfg.road), "t", 1, None, plans)
    assert data["plans"]["2"][5] is None
    assert data["plans"]["2"][4] is not None and data["plans"]["1"][5] is not None


def _browser():
    if CHROMIUM is None:
        pytest.skip("no Chromium here (make test installs Debian's chromium with apt)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright package is not installed (pip install -e '.[test]')")
    return sync_playwright


def _open(p, path):
    """(browser, page, errors) with ``path`` open in headless Chromium; ``errors`` collects
    the page's console errors and exceptions."""
    browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=["--no-sandbox"])
    page = browser.new_page(viewport={"width": 1200, "height": 900})
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(Path(path).resolve().as_uri())
    return browser, page, errors


def test_the_page_plays_in_headless_chromium(page_file, tmp_path):
    path, data, _ = page_file
    sync_playwright = _browser()
    with sync_playwright() as p:
        browser, page, errors = _open(p, path)
        try:
            page.wait_for_function("window.replay && window.replay.frames === 80")
            assert page.title() == "builtin: facilitator </script>"
            before = page.evaluate("JSON.stringify(window.replay.screen)")
            shot_a = page.locator("#road").screenshot()
            page.click("#play")
            page.wait_for_function("window.replay.t > 1.0", timeout=10_000)
            page.click("#play")  # pause
            assert page.evaluate("window.replay.playing") is False
            t_paused = page.evaluate("window.replay.t")
            page.click("#fwd")
            assert page.evaluate("window.replay.t") == pytest.approx(t_paused + 0.05)
            after = page.evaluate("JSON.stringify(window.replay.screen)")
            shot_b = page.locator("#road").screenshot()
            # the vehicles moved on the screen, and the picture changed
            a = {v["id"]: v for v in json.loads(before)}
            b = {v["id"]: v for v in json.loads(after)}
            moved = [vid for vid in a.keys() & b.keys() if a[vid] != b[vid]]
            assert len(moved) >= 3
            assert shot_a != shot_b
            assert errors == []
        finally:
            browser.close()


def test_replay_animate_and_export_from_the_cli(tmp_path):
    from tests.test_cli import run

    out = tmp_path / "run"
    assert run("simulate", "--strategy", "facilitator", "--duration", "1.0", "--out",
               str(out)).returncode == 0
    assert (out / "replay.html").stat().st_size > 0 and (out / "plans.npz").exists()
    r = run("replay", str(out), "--out", str(tmp_path / "again.html"))
    assert r.returncode == 0 and "MB" in r.stdout, r.stderr
    page = (tmp_path / "again.html").read_text()
    assert '"plans":{' in page and "builtin-dense: facilitator" in page
    r = run("animate", str(out), "--format", "gif", "--fps", "5")
    assert r.returncode == 0 and (out / "animation.gif").read_bytes()[:6] == b"GIF89a", r.stderr
    r = run("animate", str(out), "--format", "mp4", "--fps", "5")
    if "imageio-ffmpeg" in r.stderr or "platoonlc[video]" in r.stderr:
        pytest.skip("imageio-ffmpeg is not installed (make test installs the video extra)")
    assert r.returncode == 0 and b"ftyp" in (out / "animation.mp4").read_bytes()[:16], r.stderr
    assert run("replay", str(tmp_path)).returncode == 2  # not a run folder


def test_benchmark_trajectories_as_parquet_and_replay_of_one_run(tmp_path):
    import pandas as pd

    from platoonlc.simulation.tracks import read_parquet
    from tests.test_cli import run

    out = tmp_path / "bench"
    r = run("benchmark", "--source", "synthetic", "--count", "2", "--duration", "1",
            "--save-trajectories", "--out", str(out))
    assert r.returncode == 0, r.stderr
    files = sorted((out / "trajectories").glob("*.parquet"))
    assert [f.name for f in files] == ["synthetic-0000__facilitator.parquet",
                                       "synthetic-0000__passive.parquet",
                                       "synthetic-0001__facilitator.parquet",
                                       "synthetic-0001__passive.parquet"]
    log, meta = read_parquet(files[0])
    sim = run("simulate", "--strategy", "facilitator", "--duration", "1", "--out",
              str(tmp_path / "one"), "--scene", f"{out / 'scenes.jsonl'}:0")
    assert sim.returncode == 0
    csv = pd.read_csv(tmp_path / "one" / "trajectories.csv")
    assert list(log.columns) == list(csv.columns)  # the same columns, typed
    assert log["s"].dtype == "float64" and log["vehicle_id"].dtype.kind == "i"
    pd.testing.assert_series_equal(log["s"], csv["s"], rtol=1e-5, check_names=False)
    assert meta["title"] == "synthetic-0000: facilitator"
    r = run("replay", str(out), "--run", "synthetic-0001:passive")
    assert r.returncode == 0, r.stderr
    assert (out / "replay-synthetic-0001__passive.html").exists()
    r = run("replay", str(out), "--run", "synthetic-0009:passive")  # saved, but not run
    assert r.returncode == 2 and "no saved run synthetic-0009:passive" in r.stderr, r.stderr
    r = run("replay", str(out))
    assert r.returncode == 2 and "--run" in r.stderr


def test_commonroad_export_reads_back(tmp_path):
    pytest.importorskip("commonroad", reason="commonroad-io is not installed (make test "
                        "installs it)")
    import warnings

    import pandas as pd
    from commonroad.common.file_reader import CommonRoadFileReader

    from tests.test_cli import run

    out = tmp_path / "run"
    assert run("simulate", "--strategy", "passive", "--duration", "1.0", "--out",
               str(out)).returncode == 0
    xml = tmp_path / "scene.xml"
    r = run("export", str(out), "--format", "commonroad", "--out", str(xml))
    assert r.returncode == 0, r.stderr
    log = pd.read_csv(out / "trajectories.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        scenario, problem_set = CommonRoadFileReader(str(xml)).open()
    assert scenario.dt == pytest.approx(0.05)
    assert len(scenario.dynamic_obstacles) == log.vehicle_id.nunique()
    assert len(scenario.lanelet_network.lanelets) == 2
    for obs in scenario.dynamic_obstacles[:5]:
        mine = log[log.vehicle_id == obs.obstacle_id - 1000].reset_index(drop=True)
        states = obs.prediction.trajectory.state_list
        assert len(states) + 1 == len(mine)
        k = 10
        st = states[k - 1]
        assert st.time_step == k
        np.testing.assert_allclose(st.position, [mine.x[k], mine.y[k]], atol=1e-3)
        assert st.velocity == pytest.approx(mine.v[k], abs=1e-3)
    # valid against commonroad-io's XSD, with one planning problem per CAV whose goal is
    # the target lanelet and whose ego is the CAV's obstacle
    from lxml import etree

    from platoonlc.viz.commonroad import OBSTACLE_BASE, TL_ID, schema_path

    schema = etree.XMLSchema(etree.parse(str(schema_path())))
    assert schema.validate(etree.parse(str(xml))), schema.error_log.last_error
    cav_ids = sorted(log[log.role == "cav"].groupby("cav_index").vehicle_id.first())
    problems = problem_set.planning_problem_dict
    assert sorted(problems) == [501, 502, 503]
    for k, pid in enumerate(sorted(problems)):
        pp = problems[pid]
        assert pp.goal.lanelets_of_goal_position[0] == [TL_ID]
        assert pp.initial_state.velocity == pytest.approx(
            log[log.vehicle_id == cav_ids[k]].v.iat[0], abs=1e-3)
        assert OBSTACLE_BASE + cav_ids[k] in {o.obstacle_id for o in scenario.dynamic_obstacles}
    # a coarser time step keeps every other state; a step that is no multiple is refused
    coarse = tmp_path / "coarse.xml"
    r = run("export", str(out), "--out", str(coarse), "--step", "0.1")
    assert r.returncode == 0 and "planning problems" in r.stdout, r.stderr
    assert coarse.stat().st_size < 0.6 * xml.stat().st_size
    r = run("export", str(out), "--out", str(tmp_path / "bad.xml"), "--step", "0.07")
    assert r.returncode == 2 and "multiple of the run's time step" in r.stderr


def _lane_change_log(frames=60, dt=0.05):
    """A log of one CAV in the OL and one human driver that moves from the OL into the TL
    (3.8 m) between frames 20 and 40."""
    import pandas as pd

    rows = []
    for f in range(frames):
        tau = min(max((f - 20) / 20, 0.0), 1.0)
        y = 3.8 * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        for vid, cav, s, e_y in ((1, 1, 10.0 + 0.75 * f, 0.0), (7, None, 30.0 + 0.75 * f, y)):
            rows.append({"t": round(f * dt, 6), "vehicle_id": vid,
                         "role": "cav" if cav else "npc", "cav_index": cav, "lane": "OL",
                         "s": s, "e_y": e_y, "e_psi": 0.0, "v": 15.0, "a": 0.0, "delta": 0.0,
                         "length": 4.5, "width": 1.9, "mode": "LK" if cav else ""})
    return pd.DataFrame(rows)


def test_a_human_drivers_lane_change_is_marked_in_the_data():
    data = replay_data(_lane_change_log(), Config().road, "t", None, None)
    npc = next(v for v in data["vehicles"] if v["cav"] is None)
    first, last = npc["lc"][0]
    # off the lane centres by more than 0.3 m: a stretch inside the move of frames 20-40
    assert npc["lc"] == [[first, last]] and 20 < first < 30 < last < 40
    assert "lc" not in next(v for v in data["vehicles"] if v["cav"] == 1)


def test_the_page_marks_lane_changes_says_why_no_plans_and_jumps_on_a_click(tmp_path):
    path = tmp_path / "lc.html"
    write_replay(path, replay_data(_lane_change_log(), Config().road, "lc", None, None))
    sync_playwright = _browser()
    with sync_playwright() as p:
        browser, page, errors = _open(p, path)
        try:
            page.wait_for_function("window.replay && window.replay.frames === 60")
            assert page.evaluate("window.replay.npcLaneChanges") == 1
            assert "human driver changing lanes (1" in page.inner_text("#legend-lc")
            assert "did not record them" in page.inner_text("#legend-plans")
            page.evaluate("window.replay.show(5)")
            assert page.evaluate("window.replay.npcChanging") == []
            page.evaluate("window.replay.show(30)")
            assert page.evaluate("window.replay.npcChanging") == [7]
            # a click on a panel, three quarters along its plot area, jumps there
            canvas = page.locator("#panels canvas").first
            box = canvas.bounding_box()
            left = box["x"] + 40  # the panel's left margin (CSS pixels)
            page.mouse.click(left + 0.75 * (box["x"] + box["width"] - left), box["y"] + 30)
            assert abs(page.evaluate("window.replay.frame") - round(0.75 * 59)) <= 1
            assert errors == []
        finally:
            browser.close()
