"""The replay of ``platoonlc bench-solver``."""

import dataclasses

from platoonlc.config import preset_config
from platoonlc.experiment import solverbench


def test_each_backend_replays_a_closed_loops_problems_in_a_row_the_first_alternating(
        monkeypatch):
    # Alternated problem by problem, each solve starts with the caches the other backend
    # has just filled, which doubles the fast backend's time (docs/solver.md, session 28).
    calls: list[str] = []
    make = solverbench.make_backend

    def logged(pp, solver, accel):
        be = make(pp, solver, accel)
        solve = be.solve

        def log_solve(data):
            calls.append(solver)
            return solve(data)

        be.solve = log_solve
        return be

    monkeypatch.setattr(solverbench, "make_backend", logged)
    cfg = preset_config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=0.5))
    rep = solverbench.bench_solver(1, cfg, show_progress=False)
    runs: list[tuple[str, int]] = []  # (backend, solves in a row)
    for name in calls:
        if runs and runs[-1][0] == name:
            runs[-1] = (name, runs[-1][1] + 1)
        else:
            runs.append((name, 1))
    pairs = len(rep["outcomes"])
    assert pairs == 2 and rep["problems"] > 0
    # one closed loop's problems through one backend, then through the other; the first
    # backend alternates from closed loop to closed loop (so runs 2 and 3 merge)
    assert [name for name, _ in runs] == ["ipopt", "fast", "ipopt"]
    assert runs[0][1] + runs[1][1] + runs[2][1] == 2 * rep["problems"]
    assert runs[1][1] == rep["problems"]
    assert rep["ipopt"]["solves"] == rep["fast"]["solves"] == rep["problems"]
