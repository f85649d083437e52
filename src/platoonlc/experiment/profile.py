"""``platoonlc profile``: where the time of a closed-loop run goes.

A fixed set of synthetic scenes (seed 0) runs under :mod:`cProfile`; the report gives the
cumulative time of each part of the loop, as a tree (a part's time includes its children):

* the whole run (``simulate``), and within it:
* the coordination step (FSMs, LC_feasible, requests, solves, V2V), within it the planner
  solves, within those the backend (the QPs, the CasADi function evaluations, the merit
  evaluations of the line search), and beside them the request building (bounds, funnels
  and rollouts) and the perception (predictions of everyone);
* the traffic (the drivers' decisions), the CAVs' emergency layer and the physics of the
  simulator (the plant's integration, the collision check);
* logging (the per-step log and the final frame) and the run's metrics.

Every later speed-up is judged against this in the same run (the machines are shared and
noisy): run it before and after, on the same commit's scenes.
"""

from __future__ import annotations

import cProfile
import pstats
import time

import numpy as np

from platoonlc import progress
from platoonlc.config import Config, preset_config
from platoonlc.coordination.coordinator import TRIAL
from platoonlc.planning.backends import make_backend
from platoonlc.planning.mpc import Mode
from platoonlc.scenarios.synthetic import synthetic_scenes
from platoonlc.simulation.metrics import reported_percentile
from platoonlc.simulation.simulator import Simulation, simulate

SCENE_SEED = 0  #: the fixed scenes of the profile

def _parts(solver: str = "fast"):
    """The parts of a run with the backend ``solver``: (label, depth in the tree,
    functions); a part's time is the cumulative time of its functions, so no function of
    a part may call another of the same part (its time would count twice)."""
    from platoonlc.coordination import coordinator, perception, requests
    from platoonlc.models import plant
    from platoonlc.planning import backends, hpipm, mpc
    from platoonlc.simulation import collisions, comfort, metrics, runlog, safety, simulator
    from platoonlc.traffic import human, model

    rti, ipopt = backends.RTIBackend, backends.IpoptBackend
    return (
        ("closed-loop run", 0, [simulator.simulate]),
        ("coordination step", 1, [coordinator.Coordinator.step]),
        ("planner solves", 2, [mpc.MPCPlanner.solve]),
        # the fast backend's IPOPT rescues run inside its solve
        ("backend", 3, [rti.solve] if solver == "fast" else [ipopt.solve]),
        ("QP (HPIPM)", 4, [rti._solve_qp, hpipm.OcpQP.solve]),
        ("NLP function evaluations", 4, [backends._Buffered.__call__]),
        ("merit evaluations (line search)", 4, [rti._merit]),
        ("IPOPT (rescues, or the ipopt backend)", 4, [ipopt._solve]),
        ("funnels and rollouts", 3, [mpc.MPCPlanner._funnel]),
        ("request building", 2, [requests.RequestBuilder.request]),
        ("perception (predictions)", 2, [perception.predict_all]),
        ("traffic: the drivers' decisions", 1, [human.HumanTraffic.decide,
                                                 model.IdealisedTraffic.decide]),
        ("emergency layer", 1, [safety.EmergencyLayer.act]),
        ("physics: plant and collisions", 1, [plant.VehicleMotion.step,
                                              collisions.CollisionMonitor.check]),
        ("logging", 1, [runlog._log_step, runlog._log_frame]),
        ("metrics", 1, [metrics.summarise, comfort.comfort_stats]),
    )


def _key(fn) -> tuple[str, int, str]:
    code = fn.__code__
    return code.co_filename, code.co_firstlineno, code.co_name


def _cumulative(stats: pstats.Stats, funcs) -> tuple[float, int]:
    """(cumulative seconds, calls) of the functions ``funcs`` in ``stats``."""
    total, calls = 0.0, 0
    for fn in funcs:
        entry = stats.stats.get(_key(fn))  # type: ignore[attr-defined]  # (not in typeshed)
        if entry is not None:
            total += entry[3]
            calls += entry[1]
    return total, calls


def profile_runs(k_scenes: int, strategy: str, cfg: Config | None = None,
                 show_progress: bool = True) -> dict:
    """Run ``strategy`` on ``k_scenes`` fixed scenes under cProfile; the parts of the time."""
    cfg = cfg or preset_config()
    scenes = synthetic_scenes(k_scenes, SCENE_SEED, n_cavs=cfg.coordination.n_cavs)
    # built once per process, outside the profile
    make_backend(cfg.planner, steer_accel=cfg.vehicle.steer_accel_limited)
    prof = cProfile.Profile()
    solves = 0
    wall0 = time.perf_counter()
    for sc in progress.bar(scenes, desc="profile", unit="run", show=show_progress):
        prof.enable()
        res = simulate(sc, strategy, cfg)
        prof.disable()
        solves += res.summary.solver.solves
    wall = time.perf_counter() - wall0
    # The same scenes once more without the profiler: the times a user's runs take, and
    # the solver calls by kind (each CAV's AgentStats.solve_kinds).
    plain = []
    kinds: dict[str, list[float]] = {}
    for sc in scenes:
        run = Simulation(sc, strategy, cfg)
        plain.append(run.run().summary)
        for a in run.coord.agents:
            for kind, ms in zip(a.stats.solve_kinds, a.stats.solve_ms, strict=True):
                kinds.setdefault(kind, []).append(ms)
    stats = pstats.Stats(prof)
    table = _parts(cfg.planner.solver)
    total = _cumulative(stats, table[0][2])[0]
    parts = []
    for label, depth, funcs in table:
        seconds, calls = _cumulative(stats, funcs)
        parts.append({"part": label, "depth": depth, "seconds": round(seconds, 4),
                      "share": round(seconds / total, 4) if total else None, "calls": calls})
    top = sorted(stats.stats.items(),  # type: ignore[attr-defined]  # (not in typeshed)
                 key=lambda kv: kv[1][2], reverse=True)[:15]
    return {"scenes": k_scenes, "strategy": strategy, "solves": solves,
            "wall_s": round(wall, 3), "profiled_s": round(total, 4),
            "ms_per_solve": round(1e3 * total / solves, 4) if solves else None,
            "unprofiled": {
                "run_s_median": round(float(np.median([m.wall_s for m in plain])), 4),
                "solve_ms_median": round(float(np.median(
                    [m.solver.median_ms for m in plain])), 4),
                "solve_ms_p99_max": round(max(m.solver.p99_ms for m in plain), 4)},
            "solves_by_kind": _by_kind(kinds, sum(m.wall_s for m in plain)),
            "parts": parts,
            "top_self_time": [{"function": f"{name} ({filename.rsplit('/', 1)[-1]}:{line})",
                               "self_s": round(tt, 4), "calls": nc}
                              for (filename, line, name), (_cc, nc, tt, _ct, _c) in top]}


#: the kinds of solver calls, in the order of the report, and their names there
KINDS = {Mode.LK.value: "LK", Mode.GR.value: "GR", Mode.LC.value: "LC (a lane change under way)",
         TRIAL: "LC_feasible trials"}


def _by_kind(kinds: dict[str, list[float]], run_s: float) -> list[dict]:
    """Per kind of solver call (:data:`KINDS`): how many, their wall time [s], its share
    of the runs' wall time ``run_s`` [s], the median and p99 of a call [ms] (None for a
    kind without calls)."""
    out = []
    for kind in KINDS:
        ms = np.asarray(kinds.get(kind, []), float)
        seconds = float(ms.sum()) / 1e3
        out.append({"kind": kind, "solves": int(ms.size), "seconds": round(seconds, 4),
                    "share": round(seconds / run_s, 4) if run_s > 0 else None,
                    "median_ms": reported_percentile(ms, 50),
                    "p99_ms": reported_percentile(ms, 99)})
    return out


def profile_markdown(r: dict) -> str:
    """The parts as an indented table, then the functions with the most self time."""
    u = r["unprofiled"]
    lines = [f"{r['scenes']} scenes, {r['strategy']}: {r['profiled_s']:.2f} s profiled "
             f"({r['solves']} solves, {r['ms_per_solve']} ms of run time per solve; profiling "
             f"slows Python code, so compare profiles with profiles)", "",
             f"Without the profiler: {u['run_s_median']:.3f} s per run (median over the "
             f"scenes); solve time median {u['solve_ms_median']:.3f} ms, p99 up to "
             f"{u['solve_ms_p99_max']:.3f} ms.", "",
             "| solver calls, by kind (without the profiler) | calls | seconds | share of the "
             "runs | median [ms] | p99 [ms] |", "|---|---|---|---|---|---|"]
    for k in r["solves_by_kind"]:
        share = "-" if k["share"] is None else f"{100 * k['share']:.1f} %"
        med, p99 = ("-", "-") if k["median_ms"] is None else (f"{k['median_ms']:.3f}",
                                                               f"{k['p99_ms']:.3f}")
        lines.append(f"| {KINDS[k['kind']]} | {k['solves']} | {k['seconds']:.3f} | {share} "
                     f"| {med} | {p99} |")
    lines += ["",
             "| part (includes the parts below it) | seconds | share of the run | calls |",
             "|---|---|---|---|"]
    for p in r["parts"]:
        indent = "› " * p["depth"]
        share = "-" if p["share"] is None else f"{100 * p['share']:.1f} %"
        lines.append(f"| {indent}{p['part']} | {p['seconds']:.3f} | {share} | {p['calls']} |")
    lines += ["", "| function (most self time) | self seconds | calls |", "|---|---|---|"]
    lines += [f"| `{t['function']}` | {t['self_s']:.3f} | {t['calls']} |"
              for t in r["top_self_time"]]
    return "\n".join(lines) + "\n"
