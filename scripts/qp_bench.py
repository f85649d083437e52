#!/usr/bin/env python3
"""QP-only and whole-solve times of the fast backend, the native QP path (started cold, and
warm-started as each CAV's planner does, planner.qp_warm_start) against CasADi's HPIPM
plugin, on the problems recorded from the built-in scene (facilitator), in one process,
each path solving blocks of the problems in a row (``replay_blocks``: alternated problem
by problem, each solve would start with the caches the others have just filled); thread
CPU time.

    python scripts/qp_bench.py PRESET SECONDS     # e.g. default 12, per-step 12
"""

import dataclasses
import sys
import time

import numpy as np

from platoonlc.config import preset_config
from platoonlc.experiment.solverbench import SHORT_REPLAY_BLOCK, replay_blocks
from platoonlc.planning.backends import RTIBackend
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import simulate


def _qp_alone_ms(be: RTIBackend, d) -> float:
    """One QP at the problem's initial guess, its data already evaluated (warm-started from
    ``d.qp_warm`` as it stands, which the caller passes as a copy)."""
    be.load(d)
    if be.qp_solver == "native":
        qp, warm = be._native_for(d)
        be._blocks()
        c = time.thread_time()
        qp.solve(warm=warm, tol_comp=d.qp_tol_comp)
    else:
        be._data()
        c = time.thread_time()
        be._solve_qp()
    return 1e3 * (time.thread_time() - c)


def main(preset: str, seconds: float) -> None:
    cfg = preset_config(preset)
    # Recorded with the warm start on, so that the committed solves carry their CAV's
    # buffers (the warm-started variant replays them; the others start cold).
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=seconds),
                      planner=dataclasses.replace(cfg.planner, qp_warm_start=True))
    records = []
    simulate(builtin_scene(), "facilitator", cfg,
             recorder=lambda mode, data: records.append((mode.value, data)))
    acc = cfg.vehicle.steer_accel_limited
    paths = {"casadi": "casadi", "native": "native", "native, warm-started": "native"}
    bes = {k: RTIBackend(dataclasses.replace(cfg.planner, qp_solver=q), acc)
           for k, q in paths.items()}
    buffers: dict[int, dict] = {}  # the warm-started path's buffers, one set per CAV
    solve = {k: [] for k in bes}
    qp = {k: [] for k in bes}
    modes = {k: {} for k in bes}
    for k, rows in replay_blocks(len(records), list(bes), SHORT_REPLAY_BLOCK):
        for i in rows:
            mode, d = records[i]
            warm = None
            if k.endswith("warm-started") and d.qp_warm is not None:
                warm = buffers.setdefault(id(d.qp_warm), {})
            qp[k].append(_qp_alone_ms(bes[k], dataclasses.replace(
                d, qp_warm=None if warm is None else {b: v.copy() for b, v in warm.items()})))
            c = time.thread_time()
            bes[k].solve(dataclasses.replace(d, qp_warm=warm))
            t = 1e3 * (time.thread_time() - c)
            solve[k].append(t)
            modes[k].setdefault(mode, []).append(t)
    names = sorted(modes["native"])
    print(f"{preset}: N = {cfg.planner.horizon}, {len(records)} problems of the built-in "
          f"scene ({seconds:g} s, facilitator), in blocks of {SHORT_REPLAY_BLOCK}")
    print("| QP path | QP alone median / p99 [ms] | solve median / p90 / p99 [ms] | "
          + " | ".join(f"{m} median [ms]" for m in names) + " |")
    for k in bes:
        a, b = np.array(qp[k]), np.array(solve[k])
        by_mode = " | ".join(f"{np.median(modes[k][m]):.3f}" for m in names)
        print(f"| {k} | {np.median(a):.3f} / {np.percentile(a, 99):.3f} | "
              f"{np.median(b):.3f} / {np.percentile(b, 90):.3f} / "
              f"{np.percentile(b, 99):.3f} | {by_mode} |")


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
