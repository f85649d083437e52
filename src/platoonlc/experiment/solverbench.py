"""``bench-solver``: the fast backend against the IPOPT reference, in one process.

1. Closed loop with IPOPT on K fixed synthetic scenes (seed 0), both strategies, recording
   every planner problem (mode and NLP data, trial solves included).
2. Closed loop with the fast backend on the same scene-strategy pairs: the outcome agreement
   is the share of pairs whose completion outcome (every CAV in the TL, or not) is the same,
   and collisions are counted. Behaviour is compared too: how far the CAVs' applied inputs
   of the two closed loops are apart (RMS over the run of the difference of a and of delta)
   and the comfort figures of each (:mod:`platoonlc.simulation.comfort`).
3. Replay: every recorded problem is solved by both backends, in blocks of REPLAY_BLOCK
   problems in their recorded order: a block by one backend, then by the other, which
   backend goes first alternating from block to block, so that both see the same machine
   load over the replay; per backend and mode: solves, failures, median, p90 and p99 wall
   time; agreement of the first input and the objective where both succeed. The speedup is
   the ratio of the medians of this same replay. ``rounds`` > 1 replays the problems that
   many times, each round from the same state, and pools the times (the machine's speed
   varies from minute to minute). Each backend solves problem after problem,
   as a planner does: alternated problem by problem, each solve would start with caches
   that the other backend has just filled, which costs the fast backend about twice its
   time (docs/solver.md, session 28).
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from platoonlc import progress
from platoonlc.config import Config, preset_config
from platoonlc.coordination.strategies import PAPER_STRATEGIES
from platoonlc.experiment.report import COMFORT_FIGURES
from platoonlc.planning.backends import NLPData, make_backend
from platoonlc.planning.problem import Layout
from platoonlc.scenarios.synthetic import synthetic_scenes
from platoonlc.simulation.comfort import input_difference
from platoonlc.simulation.metrics import reported_percentile
from platoonlc.simulation.simulator import simulate

STRATEGY_PAIR = PAPER_STRATEGIES[::-1]  # the baseline first
SCENE_SEED = 0  #: the fixed scenes of the solver benchmark
#: Problems a backend solves in a row in the replay (about 15 s of a closed loop's
#: problems): enough that the first solve of a block, whose caches the other backend has
#: just filled (twice as slow), is one in a thousand, beyond the p99 (in blocks of 100
#: it was the p99's one in a hundred); few enough that each backend's solves spread over
#: the replay and its changes of machine load.
REPLAY_BLOCK = 1000
#: The same for the replays of scripts/qp_bench.py, qp_floor.py and acados_rti.py, whose
#: 700-odd problems of the built-in scene would be one block of REPLAY_BLOCK: a block's
#: cold first solve is one in 250, beyond the p99, and every variant goes first once.
SHORT_REPLAY_BLOCK = 250


def replay_blocks(n: int, variants: Sequence[str], block: int
                  ) -> Iterator[tuple[str, range]]:
    """The order of a replay of ``n`` problems by several ``variants`` (backends, QP paths):
    (variant, the indices of its problems) in blocks of ``block`` problems, each block by
    every variant in turn, in their recorded order; which variant goes first rotates from
    block to block. Each variant thus solves problem after problem, as a planner does,
    and all of them see the same machine load over the replay."""
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    k = len(variants)
    for j, lo in enumerate(range(0, n, block)):
        rows = range(lo, min(lo + block, n))
        for i in range(k):
            yield variants[(j + i) % k], rows


def empty_warm_buffers(problems: Iterable[NLPData]) -> None:
    """Empty the CAVs' warm-start buffers that recorded ``problems`` carry
    (``NLPData.qp_warm``), which a fast replay fills as the planner would: a replay started
    after this starts from where the recording, an IPOPT closed loop, left them."""
    for data in problems:
        if data.qp_warm is not None:
            data.qp_warm.clear()


def _stats(ms: list[float], failures: int) -> dict:
    a = np.asarray(ms, float)
    return {"solves": int(a.size), "failures": int(failures),
            "median_ms": round(float(np.median(a)), 4) if a.size else None,
            "p90_ms": reported_percentile(a, 90), "p99_ms": reported_percentile(a, 99)}


def bench_solver(k_scenes: int, cfg: Config | None = None, show_progress: bool = True,
                 rounds: int = 1) -> dict:
    """Run the three parts of the module docstring; returns the report as a dict. With
    ``rounds`` > 1 the replay runs that many times over the same recorded problems, each
    round from the same state (the warm-start buffers emptied), so that one command gives
    the solve times of several runs: the report's solves, failures and times pool all
    rounds, ``rounds`` lists each round's; the agreement is the first round's (the later
    rounds solve the same problems the same way)."""
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    cfg = cfg or preset_config()
    ipopt_cfg = cfg.replace(planner=dataclasses.replace(cfg.planner, solver="ipopt"))
    fast_cfg = cfg.replace(planner=dataclasses.replace(cfg.planner, solver="fast"))
    scenes = synthetic_scenes(k_scenes, SCENE_SEED, n_cavs=cfg.coordination.n_cavs)
    records: list[tuple[str, Any]] = []
    pairs = [(sc, st) for sc in scenes for st in STRATEGY_PAIR]
    outcomes: list[dict[str, Any]] = []
    bar = progress.bar(total=2 * len(pairs), desc="closed loops", unit="run",
                       show=show_progress)
    for sc, st in pairs:
        ref_run = simulate(sc, st, ipopt_cfg,
                           recorder=lambda mode, data: records.append((mode.value, data)))
        bar.update(1)
        fast_run = simulate(sc, st, fast_cfg)
        bar.update(1)
        ref, fast = ref_run.summary, fast_run.summary
        outcomes.append({"scene": sc.id, "strategy": st, "ipopt_completed": ref.completed,
                         "fast_completed": fast.completed,
                         "ipopt_completion_s": ref.completion_time_s,
                         "fast_completion_s": fast.completion_time_s,
                         "ipopt_collisions": ref.collisions, "fast_collisions": fast.collisions,
                         "input_difference": input_difference(ref_run.cav_inputs,
                                                              fast_run.cav_inputs),
                         "ipopt_comfort": ref.comfort.to_dict(),
                         "fast_comfort": fast.comfort.to_dict()})
    bar.close()
    accel = cfg.vehicle.steer_accel_limited
    backends = {"ipopt": make_backend(ipopt_cfg.planner, "ipopt", accel),
                "fast": make_backend(fast_cfg.planner, "fast", accel)}
    u0 = Layout(cfg.planner.horizon, accel).u_idx(0)
    times: dict[str, defaultdict[Any, list[float]]] = {b: defaultdict(list) for b in backends}
    fails: dict[str, defaultdict[Any, int]] = {b: defaultdict(int) for b in backends}
    du: defaultdict[Any, list[float]] = defaultdict(list)
    gap: defaultdict[Any, list[float]] = defaultdict(list)
    both_failed: defaultdict[Any, int] = defaultdict(int)  # per mode: neither backend solved
    bar = progress.bar(total=2 * len(records) * rounds, desc="replay", unit="solve",
                       show=show_progress)

    def solve(be, data):
        res = be.solve(data)
        bar.update(1)
        return res

    per_round: list[dict] = []
    for rnd in range(rounds):
        empty_warm_buffers(data for _, data in records)
        round_ms: dict[str, list[float]] = {b: [] for b in backends}
        round_fails = dict.fromkeys(backends, 0)
        out: dict[str, list] = {}
        for name, rows in replay_blocks(len(records), ("ipopt", "fast"), REPLAY_BLOCK):
            out[name] = [solve(backends[name], records[i][1]) for i in rows]
            if len(out) < len(backends):
                continue
            for (mode, _), ref, res in zip(records[rows.start:rows.stop], out.pop("ipopt"),
                                           out.pop("fast"), strict=True):
                ok = {}
                for who, r in (("ipopt", ref), ("fast", res)):
                    times[who][mode].append(r.solve_ms)
                    round_ms[who].append(r.solve_ms)
                    ok[who] = r.accepted(backends[who].feasibility_tol)
                    round_fails[who] += 0 if ok[who] else 1
                    fails[who][mode] += 0 if ok[who] else 1
                if rnd > 0:
                    continue
                if not (ok["ipopt"] or ok["fast"]):
                    both_failed[mode] += 1
                if ok["ipopt"] and ok["fast"]:
                    du[mode].append(float(np.max(np.abs(res.w[u0][:2] - ref.w[u0][:2]))))
                    gap[mode].append(abs(res.f - ref.f) / max(abs(ref.f), 1.0))
        per_round.append({b: _stats(round_ms[b], round_fails[b]) for b in backends})
    bar.close()
    report: dict = {}
    for name in backends:
        all_ms = [t for m in times[name].values() for t in m]
        report[name] = _stats(all_ms, sum(fails[name].values()))
        report[name]["by_mode"] = {m: _stats(times[name][m], fails[name][m])
                                   for m in sorted(times[name])}
    all_du = [x for v in du.values() for x in v]
    all_gap = [x for v in gap.values() for x in v]
    report["agreement"] = {
        "max_first_input_diff": round(max(all_du), 6) if all_du else None,
        "median_first_input_diff": round(float(np.median(all_du)), 8) if all_du else None,
        "median_rel_objective_gap": round(float(np.median(all_gap)), 8) if all_gap else None,
        "p99_rel_objective_gap": reported_percentile(all_gap, 99, 6),
        "by_mode": {m: {"max_first_input_diff": round(max(du[m]), 6),
                        "median_rel_objective_gap": round(float(np.median(gap[m])), 8)}
                    for m in sorted(du)},
    }
    same = [o["ipopt_completed"] == o["fast_completed"] for o in outcomes]
    report["speedup"] = (round(report["ipopt"]["median_ms"] / report["fast"]["median_ms"], 2)
                         if report["fast"]["median_ms"] else None)
    report["outcome_agreement"] = round(float(np.mean(same)), 4) if same else None
    report["new_collisions"] = int(sum(max(o["fast_collisions"] - o["ipopt_collisions"], 0)
                                       for o in outcomes))
    report["behaviour"] = _behaviour(outcomes)
    report["both_failed"] = {m: int(both_failed[m]) for m in sorted(times["fast"])}
    report["rounds"] = per_round
    report["scenes"] = k_scenes
    report["problems"] = len(records)
    report["horizon"] = cfg.planner.horizon
    report["qp_solver"] = getattr(backends["fast"], "qp_solver", None)  # the RTI backend's
    report["outcomes"] = outcomes
    return report


def _behaviour(outcomes: list[dict]) -> dict:
    """Medians over the closed-loop pairs: input difference and each backend's comfort."""
    def med(values):
        v = [x for x in values if x is not None]
        return round(float(np.median(v)), 4) if v else None

    diff = [o["input_difference"] for o in outcomes]
    return {
        "median_rms_a": med(d["rms_a"] for d in diff),
        "max_rms_a": max((d["rms_a"] for d in diff if d["rms_a"] is not None), default=None),
        "median_rms_delta": med(d["rms_delta"] for d in diff),
        "max_rms_delta": max((d["rms_delta"] for d in diff if d["rms_delta"] is not None),
                             default=None),
        "comfort": {name: {b: med(o[f"{b}_comfort"][name] for o in outcomes)
                           for b in ("ipopt", "fast")} for name in COMFORT_FIGURES},
    }


def report_markdown(r: dict) -> str:
    """The backend x mode table and the agreement figures."""
    lines = [f"N = {r['horizon']}; the fast backend's QP solver: {r['qp_solver']} "
             "(planner.qp_solver, docs/solver.md)", "",
             "| backend | mode | solves | failures | median [ms] | p90 [ms] | p99 [ms] |",
             "|---|---|---|---|---|---|---|"]
    for name in ("ipopt", "fast"):
        for mode, s in [("all", r[name])] + list(r[name]["by_mode"].items()):
            lines.append(f"| {name} | {mode} | {s['solves']} | {s['failures']} | "
                         f"{s['median_ms']:.3f} | {s['p90_ms']:.3f} | {s['p99_ms']:.3f} |")
    both = r.get("both_failed") or {}
    lines += ["", "A failure is a solve whose plan is not accepted: not converged, or a "
              "bound or row violated by more than the backend's tolerance. Most LC "
              "failures are trial solves that answer LC_feasible (eq. 5): a lane change "
              "that cannot be made at that step has no feasible plan, in either backend. "
              "Problems neither backend solved, by mode: "
              + (", ".join(f"{m} {n}" for m, n in both.items()) or "none") + "."]
    rounds = r.get("rounds") or []
    if len(rounds) > 1:
        lines += ["", f"The replay's {len(rounds)} rounds (the table above pools them):", "",
                  "| round | fast median / p99 [ms] | ipopt median / p99 [ms] | speedup |",
                  "|---|---|---|---|"]
        lines += [f"| {i + 1} | {x['fast']['median_ms']:.3f} / {x['fast']['p99_ms']:.3f} | "
                  f"{x['ipopt']['median_ms']:.3f} / {x['ipopt']['p99_ms']:.3f} | "
                  f"{x['ipopt']['median_ms'] / x['fast']['median_ms']:.2f} |"
                  for i, x in enumerate(rounds)]
    a = r["agreement"]
    lines += ["", f"speedup (IPOPT median / fast median, same replay): {r['speedup']}",
              f"first input, largest difference where both succeed: "
              f"{a['max_first_input_diff']} (median {a['median_first_input_diff']})",
              f"relative objective gap: median {a['median_rel_objective_gap']}, "
              f"p99 {a['p99_rel_objective_gap']}",
              f"closed-loop outcome agreement: {r['outcome_agreement']} over "
              f"{len(r['outcomes'])} scene-strategy pairs; new collisions: "
              f"{r['new_collisions']}"]
    b = r["behaviour"]
    lines += [f"closed-loop CAV inputs, fast against IPOPT (RMS over a run): acceleration "
              f"median {b['median_rms_a']} m/s² (largest {b['max_rms_a']}), steering median "
              f"{b['median_rms_delta']} rad (largest {b['max_rms_delta']})",
              "", "| comfort (median over the closed loops) | ipopt | fast |", "|---|---|---|"]
    lines += [f"| {label} | {b['comfort'][name]['ipopt']} | {b['comfort'][name]['fast']} |"
              for name, label in COMFORT_FIGURES.items()]
    return "\n".join(lines) + "\n"
