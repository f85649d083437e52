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
