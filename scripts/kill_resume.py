"""Kill a benchmark at random moments, resume it, and check that nothing was lost.

Runs ``platoonlc benchmark`` twice on the same scenes: once uninterrupted (the reference),
and once killed with SIGKILL (the whole process group: the main process and its workers,
as the OS would kill them) at ``--kills`` moments drawn from a seeded generator, each time
resumed with ``--resume``. It then compares the two stores run by run: every (scene,
strategy) must be present in both, with the same summary (apart from the wall-clock fields:
solve times and run wall time) and the same stored CAV input trajectory, bit for bit.

Writes ``OUT/kill_resume.json`` and ``OUT/kill_resume.md`` and exits 1 if any run differs,
is missing, or errored. Usage (the issue-12 run, about an hour on 2 cores)::

    python scripts/kill_resume.py --out /tmp/kr --count 1000 --workers 2
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from platoonlc.experiment.store import ResultStore

#: Summary fields that measure the machine, not the run (they differ between any two runs).
WALL_CLOCK_FIELDS = ("wall_s",)
WALL_CLOCK_SOLVER_FIELDS = ("median_ms", "p99_ms")
#: Kill moments are drawn in this fraction of the reference wall time (never before the
#: first runs are stored, never after the last).
KILL_WINDOW = (0.1, 0.9)
POLL_S = 0.5  #: how often the driver looks at a running benchmark [s]


def benchmark_cmd(args: argparse.Namespace, out: Path, resume: bool) -> list[str]:
    cmd = [args.platoonlc, "--quiet", "benchmark", "--source", "synthetic", "--count",
           str(args.count), "--seed", str(args.seed), "--workers", str(args.workers),
           "--out", str(out)]
    return cmd + (["--resume"] if resume else [])


def stored_runs(out: Path) -> int:
    path = out / "results.sqlite"
    return len(ResultStore.read_rows(path)) if path.is_file() else 0


def run_to_end(cmd: list[str], log) -> tuple[int, float]:
    t0 = time.monotonic()
    rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
    return rc, time.monotonic() - t0


def run_killed(cmd: list[str], after_s: float, log) -> dict:
    """Start ``cmd`` in its own session and SIGKILL its process group ``after_s`` seconds
    later (or report that it ended first)."""
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    while time.monotonic() - t0 < after_s:
        if proc.poll() is not None:
            return {"killed": False, "rc": proc.returncode, "wall_s": time.monotonic() - t0}
        time.sleep(min(POLL_S, max(0.0, after_s - (time.monotonic() - t0))))
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    return {"killed": True, "rc": proc.returncode, "wall_s": time.monotonic() - t0}


def load(out: Path) -> tuple[dict, dict, list]:
    """({(scene_index, strategy): summary without wall-clock fields}, {key: CAV inputs},
    error rows) of a benchmark folder."""
    path = out / "results.sqlite"
    summaries, index = {}, {}
    for i, scene_id, strategy, d in ResultStore.read_rows(path):
        for key in WALL_CLOCK_FIELDS:
            d.pop(key, None)
        for key in WALL_CLOCK_SOLVER_FIELDS:
            d.get("solver", {}).pop(key, None)
        summaries[(i, strategy)] = d
        index[scene_id] = i
    inputs = {(index[sid], s): u for (sid, s), u in ResultStore.read_inputs(path).items()}
    return summaries, inputs, ResultStore.read_errors(path)


def compare(ref: Path, other: Path) -> dict:
    ref_s, ref_u, ref_err = load(ref)
    oth_s, oth_u, oth_err = load(other)
    keys = sorted(set(ref_s) | set(oth_s))
    missing = [k for k in keys if k not in ref_s or k not in oth_s]
    summary_diff = [k for k in keys if k in ref_s and k in oth_s and ref_s[k] != oth_s[k]]
    input_diff = [k for k in keys if k in ref_u and k in oth_u
                  and not np.array_equal(ref_u[k], oth_u[k])]
    return {"runs_reference": len(ref_s), "runs_resumed": len(oth_s),
            "errors_reference": len(ref_err), "errors_resumed": len(oth_err),
            "missing": [list(k) for k in missing],
            "summary_differs": [list(k) for k in summary_diff],
            "inputs_differ": [list(k) for k in input_diff],
            "collision_runs_reference": sum(bool(s["collisions"]) for s in ref_s.values()),
            "collision_runs_resumed": sum(bool(s["collisions"]) for s in oth_s.values()),
            "completions_reference": sum(bool(s["completed"]) for s in ref_s.values()),
            "completions_resumed": sum(bool(s["completed"]) for s in oth_s.values())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0, help="scene seed of the benchmark")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--kills", type=int, default=2)
    p.add_argument("--kill-seed", type=int, default=12, help="seed of the kill moments")
    p.add_argument("--platoonlc", default=str(Path(sys.executable).with_name("platoonlc")))
    args = p.parse_args(argv)
    if args.out.exists():
        p.error(f"{args.out} exists: give a new folder")
    args.out.mkdir(parents=True)
    ref, resumed = args.out / "reference", args.out / "resumed"
    report: dict = {"count": args.count, "workers": args.workers, "seed": args.seed,
                    "kill_seed": args.kill_seed}

    with open(args.out / "reference.log", "w") as log:
        rc, wall = run_to_end(benchmark_cmd(args, ref, resume=False), log)
    report["reference"] = {"rc": rc, "wall_s": round(wall, 1)}
    print(f"reference: exit {rc}, {wall:.0f} s", flush=True)
    if rc != 0:
        print(f"the reference benchmark failed (exit {rc}): {args.out / 'reference.log'}")
        return 1

    # Kill moments: uniform in the window of the reference's wall time, sorted, so each
    # segment runs from one kill (a fresh start or resume) to the next.
    rng = np.random.default_rng(args.kill_seed)
    moments = np.sort(rng.uniform(*KILL_WINDOW, size=args.kills)) * wall
    segments, start = [], 0.0
    with open(args.out / "resumed.log", "w") as log:
        for i, moment in enumerate(moments):
            before = stored_runs(resumed)
            seg = run_killed(benchmark_cmd(args, resumed, resume=i > 0), moment - start, log)
            seg.update(runs_before=before, runs_after=stored_runs(resumed))
            segments.append(seg)
            print(f"segment {i + 1}: {seg}", flush=True)
            start = moment
        before = stored_runs(resumed)
        rc2, wall2 = run_to_end(benchmark_cmd(args, resumed, resume=args.kills > 0), log)
        segments.append({"killed": False, "rc": rc2, "wall_s": wall2, "runs_before": before,
                         "runs_after": stored_runs(resumed)})
    report["resumed"] = {"segments": segments,
                         "wall_s": round(sum(s["wall_s"] for s in segments), 1)}
    report["comparison"] = cmp = compare(ref, resumed)
    ok = (rc == 0 and rc2 == 0 and not cmp["missing"] and not cmp["summary_differs"]
          and not cmp["inputs_differ"] and cmp["errors_reference"] == 0
          and cmp["errors_resumed"] == 0)
    report["equal"] = ok
    (args.out / "kill_resume.json").write_text(json.dumps(report, indent=2) + "\n")
    lines = [f"# Kill and resume: {args.count} synthetic scenes, {args.workers} workers", "",
             f"- reference (uninterrupted): exit {rc}, {wall:.0f} s wall",
             f"- resumed: {len(segments)} segments, {report['resumed']['wall_s']:.0f} s wall"
             " in all"]
    for i, s in enumerate(segments):
        how = "killed (SIGKILL, process group)" if s["killed"] else f"ended, exit {s['rc']}"
        lines.append(f"  - segment {i + 1}: {s['wall_s']:.0f} s, stored runs "
                     f"{s['runs_before']} -> {s['runs_after']}, {how}")
    lines += ["", "| | reference | resumed |", "|---|---|---|",
              f"| runs | {cmp['runs_reference']} | {cmp['runs_resumed']} |",
              f"| completions | {cmp['completions_reference']} | {cmp['completions_resumed']} |",
              f"| runs with a collision | {cmp['collision_runs_reference']} | "
              f"{cmp['collision_runs_resumed']} |",
              f"| error rows | {cmp['errors_reference']} | {cmp['errors_resumed']} |", "",
              f"Missing on one side: {len(cmp['missing'])}; summaries differing: "
              f"{len(cmp['summary_differs'])}; input trajectories differing: "
              f"{len(cmp['inputs_differ'])}. **{'Equal' if ok else 'NOT equal'}.**"]
    (args.out / "kill_resume.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
