"""The replay of ``platoonlc bench-solver``."""

import dataclasses

from platoonlc.config import preset_config
from platoonlc.experiment import solverbench


def test_each_backend_replays_a_block_of_problems_in_a_row_the_first_alternating(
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

    block = 7
    monkeypatch.setattr(solverbench, "make_backend", logged)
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
