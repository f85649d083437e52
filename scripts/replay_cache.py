"""What the other backend's solve between two fast solves costs (docs/solver.md, session 28).

Records every planner problem of K synthetic scenes (seed 0, both strategies) in closed
loop with IPOPT, as ``bench-solver`` does, and replays them through one fast backend three
ways, ROUNDS times in turn: the problems one after another (as a planner solves them);
each after an IPOPT solve of the same problem (``bench-solver``'s replay before
session 28); each after a pass over SWEEP_MB of memory. Prints the fast backend's median,
p90 and p99 wall time of each, and whether its plans are the same to the bit in all
three (the warm-start buffers are emptied before each replay).

    python scripts/replay_cache.py [PRESET] [K] [ROUNDS]    # default: per-step 1 2
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from platoonlc.config import preset_config
from platoonlc.experiment.solverbench import empty_warm_buffers
from platoonlc.planning.backends import make_backend
from platoonlc.scenarios.synthetic import synthetic_scenes
from platoonlc.simulation.simulator import simulate

#: Memory swept between two solves in the third replay [MiB] (twice this machine's L3).
SWEEP_MB = 64


def main(preset: str = "per-step", k: int = 1, rounds: int = 2) -> None:
    cfg = preset_config(preset)
    ipopt_cfg = cfg.replace(planner=dataclasses.replace(cfg.planner, solver="ipopt"))
    records = []
    for scene in synthetic_scenes(k, 0, n_cavs=cfg.coordination.n_cavs):
        for strategy in ("passive", "facilitator"):
            simulate(scene, strategy, ipopt_cfg, recorder=lambda m, d: records.append(d))
    accel = cfg.vehicle.steer_accel_limited
    fast = make_backend(cfg.planner, "fast", accel)
    ipopt = make_backend(ipopt_cfg.planner, "ipopt", accel)
    sweep = np.ones(SWEEP_MB * 2**20 // 8)
    between = {"in a row": None, "after IPOPT": ipopt.solve,
               f"after {SWEEP_MB} MiB": lambda _: sweep.sum()}
    first: list[np.ndarray] | None = None
    print(f"{len(records)} problems, N = {cfg.planner.horizon}")
    for r in range(rounds):
        for name, other in between.items():
            empty_warm_buffers(records)
            ms, plans = [], []
            for data in records:
                if other is not None:
                    other(data)
                res = fast.solve(data)
                ms.append(res.solve_ms)
                plans.append(res.w)
            if first is None:
                first = plans
            same = all(np.array_equal(a, b) for a, b in zip(plans, first, strict=True))
            p50, p90, p99 = np.percentile(ms, [50, 90, 99])
            print(f"round {r + 1}, {name:13s} median {p50:.4f} p90 {p90:.4f} p99 {p99:.4f} ms;"
                  f" the same plans: {same}", flush=True)


if __name__ == "__main__":
    args = sys.argv[1:]
    main(args[0] if args else "per-step", int(args[1]) if len(args) > 1 else 1,
         int(args[2]) if len(args) > 2 else 2)
