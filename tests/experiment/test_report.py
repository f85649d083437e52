"""The Table-3 report when no run finished."""

import json

from platoonlc.experiment.report import write_report


def test_a_benchmark_whose_every_run_failed_still_gets_its_report(tmp_path):
    errors = [{"scene_index": 0, "scene_id": "synthetic-0000", "strategy": "passive",
               "message": "RuntimeError: boom"}]
    summary = write_report([], ["passive", "facilitator"], tmp_path, "t", "s", errors)
    assert summary["scenes"] == 0
    assert summary["strategies"]["passive"]["completions"] == 0
    assert summary["strategies"]["facilitator"]["runs"] == 0
    md = (tmp_path / "summary.md").read_text()
    assert "| passive | 0 / 0 |" in md and "synthetic-0000 passive: RuntimeError: boom" in md
    assert json.loads((tmp_path / "summary.json").read_text())["errors"] == errors
    assert (tmp_path / "completion_times.png").stat().st_size > 0


def test_the_shipped_fault_rows_parse_and_the_aeb_rows_switch_it_on():
    from platoonlc.config import Config
    from platoonlc.experiment.faults import load_fault_rows

    rows = load_fault_rows("default", Config())
    assert list(rows)[:7] == ["nominal", "latency-100ms", "latency-200ms", "loss-20",
                              "latency-200ms-loss-20", "noise", "hard-braking"]
    on = {name for name, cfg in rows.items() if cfg.aeb.enabled}
    assert on == {"nominal-aeb", "latency-100ms-aeb", "hard-braking-aeb"}
    assert rows["hard-braking-aeb"].faults == rows["hard-braking"].faults
    assert rows["latency-100ms-aeb"].faults == rows["latency-100ms"].faults


def test_the_report_has_the_motion_of_the_runs():
    from platoonlc.experiment.report import results_frame, summarise_results, summary_markdown

    def summary(lat, lcs, aeb):
        return {"completed": True, "completion_time_s": 10.0, "collisions": 0,
                "collisions_cav_at_fault": 0, "first_collision": None,
                "solver": {"failures": 0, "solves": 10, "median_ms": 1.0},
                "aeb_steps": aeb,
                "motion": {"max_long_jerk": 2.0, "max_long_decel": 1.0, "max_lat_accel": lat,
                           "max_lat_jerk": 1.0, "lane_change_s": lcs, "emergency_steps": 0}}
    rows = [(0, "a", "facilitator", summary(1.0, [3.0, None, 4.0], 0)),
            (1, "b", "facilitator", summary(3.0, [5.0], 7))]
    s = summarise_results(results_frame(rows), ["facilitator"])
    m = s["strategies"]["facilitator"]["motion"]
    assert m["max_lat_accel"] == {"median": 2.0, "p90": 2.8, "max": 3.0}
    assert m["lane_changes"] == 3 and m["lane_change_median_s"] == 4.0
    assert m["lane_change_min_s"] == 3.0 and m["runs_with_emergency"] == 1
    md = summary_markdown(s, "t", "synthetic")
    assert "| lane change, 10-90 % [s]: median / shortest (count) | 4.00 / 3.00 (3) |" in md


def test_results_csv_has_the_facilitator_as_a_whole_number_and_the_figure_whole_ticks():
    from platoonlc.experiment.report import completion_figure, results_frame

    def summary(done, fac):
        return {"completed": done, "completion_time_s": 12.0 if done else None,
                "collisions": 0, "facilitator": fac,
                "solver": {"failures": 0, "solves": 10, "median_ms": 1.0}}
    rows = [(0, "a", "facilitator", summary(True, 1)), (0, "a", "passive", summary(False, None)),
            (1, "b", "facilitator", summary(True, 2)), (1, "b", "passive", summary(True, None))]
    df = results_frame(rows)
    csv = df.to_csv(index=False).splitlines()
    col = csv[0].split(",").index("facilitator")
    assert sorted(line.split(",")[col] for line in csv[1:]) == ["", "", "1", "2"]
    fig = completion_figure(df, ["passive", "facilitator"], "t")
    counts, ecdf = fig.axes
    assert all(float(t).is_integer() for t in counts.get_yticks())
    assert ecdf.get_ylim() == (0.0, 1.0)


def test_the_benchmark_line_counts_its_workers_in_good_english(tmp_path):
    from tests.test_cli import run

    r = run("benchmark", "--source", "synthetic", "--count", "1", "--duration", "0.5",
            "--workers", "1", "--preset", "per-step", "--out", str(tmp_path / "b"))
    assert r.returncode == 0, r.stderr
    assert "(1 local worker)" in r.stdout


def test_the_report_pairs_the_strategies_scene_by_scene():
    from platoonlc.experiment.report import results_frame, summarise_results, summary_markdown

    def summary(done):
        return {"completed": done, "completion_time_s": 10.0 if done else None,
                "collisions": 0, "collisions_cav_at_fault": 0, "first_collision": None,
                "solver": {"failures": 0, "solves": 10, "median_ms": 1.0}}
    # (facilitator, passive) per scene: 4 by the facilitator only, 1 by the baseline only.
    outcomes = [(True, False)] * 4 + [(False, True), (True, True), (False, False)]
    rows = []
    for i, (fac, pas) in enumerate(outcomes):
        rows += [(i, f"s{i}", "facilitator", summary(fac)), (i, f"s{i}", "passive", summary(pas))]
    s = summarise_results(results_frame(rows), ["passive", "facilitator"])
    assert s["facilitator_only_completions"] == 4 and s["passive_only_scenes"] == ["s4"]
    assert not s["facilitator_superset"]
    assert s["mcnemar_p"] == 2 * (1 + 5) / 32
    assert s["dominance"] == {"passive": {"facilitator": 1}, "facilitator": {"passive": 4}}
    assert s["dominance_p"]["passive"]["facilitator"] == s["mcnemar_p"]
    assert s["dominance_p"]["facilitator"]["passive"] == s["mcnemar_p"]
    md = summary_markdown(s, "t", "synthetic")
    assert "| passive | - | 1 (0.38) |" in md and "| facilitator | 4 (0.38) | - |" in md
    assert ("the facilitator completes 4 scenes the baseline does not, the baseline 1 the "
            "facilitator does not (exact McNemar test: p = 0.375)") in md
