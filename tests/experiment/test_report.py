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
