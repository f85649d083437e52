#!/usr/bin/env python3
"""How far the native QP path is from its floor: the QPs recorded from the built-in scene
(facilitator), each solved cold as the fast backend solves it, against the same QP without
a single inequality (its dynamics and cost only: an LQ problem, which the interior-point
method solves with one Riccati recursion), with the backend's partial condensing and
without; thread CPU time, in one process, each variant solving blocks of the problems in
a row (``replay_blocks``: alternated problem by problem, each solve would start with the
caches the others have just filled).

    python scripts/qp_floor.py PRESET SECONDS     # e.g. default 12, per-step 12

It prints a Markdown table: per QP the median time, interior-point iterations and time per
iteration, and the LQ problem's time (one recursion, the method's set-up included).
"""

import dataclasses
import sys
import time

import numpy as np

from platoonlc.config import preset_config
from platoonlc.experiment.solverbench import SHORT_REPLAY_BLOCK, replay_blocks
from platoonlc.planning import hpipm
from platoonlc.planning.backends import NATIVE_QP_OPTIONS, NU, RTIBackend
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import simulate


def _lq_records(full: np.ndarray, nx: int, nu: int) -> np.ndarray:
    """The stage records of the QP without its rows (native/ocp_qp.c's layout with ng =
    0): dynamics, cost and the box bounds' columns, which no variable uses here."""
    boxes = 2 * (nx + nu)  # the box bounds' columns, last in a record
    dyn_cost = hpipm.stage_size(nx, nu, 0) - boxes
    return np.ascontiguousarray(np.hstack([full[:, :dyn_cost], full[:, -boxes:]]))


def main(preset: str, seconds: float) -> None:
    cfg = preset_config(preset)
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=seconds))
    if hpipm.unavailable_reason() is not None:
        raise SystemExit(f"the native QP path is {hpipm.unavailable_reason()}")
    records = []
    simulate(builtin_scene(), "facilitator", cfg,
             recorder=lambda mode, data: records.append(data))
    be = RTIBackend(dataclasses.replace(cfg.planner, qp_solver="native"),
                    cfg.vehicle.steer_accel_limited)
    lay, n = be._lay, be._lay.n
    step = np.zeros_like(be._step)
    unboxed = np.zeros(step.size, np.intc)
    cond = NATIVE_QP_OPTIONS["cond_stages"]
    lq = {label: hpipm.OcpQP(n, lay.nx, NU, 0, np.zeros((n + 1, hpipm.stage_size(lay.nx, NU, 0))),
                             step, unboxed, **{**NATIVE_QP_OPTIONS, "cond_stages": c})
          for label, c in (("condensed", cond), ("not condensed", 0))}
    times: dict[str, list[float]] = {"QP": [], **{f"LQ, {k}": [] for k in lq}}
    iters = []
    for k, rows in replay_blocks(len(records), list(times), SHORT_REPLAY_BLOCK):
        for i in rows:
            d = records[i]
            be.load(d)
            qp, _ = be._native_for(d)
            be._blocks()
            solver = qp
            if k != "QP":
                solver = lq[k.split(", ", 1)[1]]
                solver.blocks[:] = _lq_records(be._records, lay.nx, NU)
            c = time.thread_time()
            solver.solve(tol_comp=d.qp_tol_comp)
            times[k].append(1e6 * (time.thread_time() - c))
            if k == "QP":
                iters.append(solver.info[1])
    it = np.array(iters)
    qp_t = np.array(times["QP"])
    print(f"{preset}: N = {n}, {len(records)} QPs of the built-in scene ({seconds:g} s, "
          f"facilitator), partial condensing to {cond} stages, cold starts, in blocks of "
          f"{SHORT_REPLAY_BLOCK}")
    print("| problem | median [us] | p90 [us] | IPM iterations, median | per iteration, "
          "median [us] |")
    print("|---|---|---|---|---|")
    print(f"| the QP | {np.median(qp_t):.0f} | {np.percentile(qp_t, 90):.0f} | "
          f"{np.median(it):.0f} | {np.median(qp_t / np.maximum(it, 1)):.1f} |")
    for k in lq:
        t = np.array(times[f"LQ, {k}"])
        print(f"| its LQ problem, {k} (one Riccati recursion) | {np.median(t):.0f} | "
              f"{np.percentile(t, 90):.0f} | 1 | {np.median(t):.1f} |")


if __name__ == "__main__":
    main(sys.argv[1], float(sys.argv[2]))
