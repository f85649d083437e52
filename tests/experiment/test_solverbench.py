"""The replay of ``platoonlc bench-solver``."""

import dataclasses

import pytest

from platoonlc.config import preset_config
from platoonlc.experiment import solverbench


def _log_solves(monkeypatch, log):
    """Make bench-solver's backends call ``log(backend name, result)`` after each solve."""
    make = solverbench.make_backend

    def logged(pp, solver, accel):
        be = make(pp, solver, accel)
        solve = be.solve

        def log_solve(data):
            res = solve(data)
            log(solver, res)
            return res

        be.solve = log_solve
        return be

    monkeypatch.setattr(solverbench, "make_backend", logged)


def test_each_backend_replays_a_block_of_problems_in_a_row_the_first_alternating(
        monkeypatch):
    # Alternated problem by problem, each solve starts with the caches the other backend
    # has just filled, which doubles the fast backend's time (docs/solver.md, session 28).
    calls: list[str] = []
    _log_solves(monkeypatch, lambda solver, res: calls.append(solver))
    block = 7
    monkeypatch.setattr(solverbench, "REPLAY_BLOCK", block)
    cfg = preset_config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=0.5))
    rep = solverbench.bench_solver(1, cfg, show_progress=False)
    n = rep["problems"]
    assert n > 3 * block and rep["ipopt"]["solves"] == rep["fast"]["solves"] == n
    # block j: its problems through one backend, then through the other, IPOPT first in
    # the even blocks; so the second backend of a block goes on into the next one
    expected: list[str] = []
    for j, lo in enumerate(range(0, n, block)):
        size = min(block, n - lo)
        first, second = ("ipopt", "fast") if j % 2 == 0 else ("fast", "ipopt")
        expected += [first] * size + [second] * size
    assert calls == expected


def test_replay_blocks_rotate_which_variant_goes_first():
    order = [(v, list(rows)) for v, rows in solverbench.replay_blocks(10, ("a", "b", "c"), 4)]
    assert order == [("a", [0, 1, 2, 3]), ("b", [0, 1, 2, 3]), ("c", [0, 1, 2, 3]),
                     ("b", [4, 5, 6, 7]), ("c", [4, 5, 6, 7]), ("a", [4, 5, 6, 7]),
                     ("c", [8, 9]), ("a", [8, 9]), ("b", [8, 9])]
    # every variant solves every problem once, in the recorded order
    for v in "abc":
        assert [i for w, rows in order if w == v for i in rows] == list(range(10))


def test_replay_blocks_refuse_an_empty_block():
    with pytest.raises(ValueError, match="block"):
        list(solverbench.replay_blocks(3, ("a",), 0))


def test_rounds_replay_the_same_problems_from_the_same_state(monkeypatch):
    # Each round starts from the warm-start buffers the recording left (empty), so the fast
    # backend's plans of round 2 are round 1's to the bit; the times pool both rounds.
    plans: list[tuple[str, object]] = []
    _log_solves(monkeypatch, lambda solver, res: plans.append((solver, res.w.copy())))
    cfg = preset_config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=0.5),
                      planner=dataclasses.replace(cfg.planner, qp_warm_start=True))
    rep = solverbench.bench_solver(1, cfg, show_progress=False, rounds=2)
    n = rep["problems"]
    assert rep["fast"]["solves"] == rep["ipopt"]["solves"] == 2 * n
    assert len(rep["rounds"]) == 2
    for r in rep["rounds"]:
        assert r["fast"]["solves"] == n
    assert rep["rounds"][0]["fast"]["failures"] == rep["rounds"][1]["fast"]["failures"]
    fast = [w for who, w in plans if who == "fast"]
    assert len(fast) == 2 * n
    for a, b in zip(fast[:n], fast[n:], strict=True):
        assert a.tobytes() == b.tobytes()
    md = solverbench.report_markdown(rep)
    assert "The replay's 2 rounds" in md
    assert [ln.split(" | ")[0] for ln in md.splitlines() if ln.startswith("| 1 |")
            or ln.startswith("| 2 |")] == ["| 1", "| 2"]
