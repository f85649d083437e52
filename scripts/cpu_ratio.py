"""The CPU time of one benchmark at two commits, alternated round by round.

Issue 20 asks how much less CPU the same ten-scene paired benchmark takes than at the
commit before it, "measured on one machine in one sitting, alternated". This machine's speed
moves by a third from minute to minute, so one pair of runs says little. This script:

1. checks out both revisions as git worktrees (in ``OUT/trees``);
2. runs each once to fill its numba cache (a first run in a fresh tree compiles the kernels);
3. runs ``platoonlc benchmark`` at each ``--rounds`` times, alternating which goes first;
4. measures each benchmark's CPU (user + sys of the process and its workers), and checks
   that each revision's ``results.csv`` is the same in every round, the time columns
   aside.

Both revisions run on the interpreter and packages of this environment (``PYTHONPATH`` set to
the worktree's ``src``). Writes ``OUT/cpu_ratio.json`` and ``OUT/cpu_ratio.md``.
Usage (the issue-20 measurement, about 20 minutes for 5 rounds)::

    python scripts/cpu_ratio.py --ref acca2c8 --new HEAD --rounds 5 --out /tmp/ratio
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
from pathlib import Path

import pandas as pd

from platoonlc import progress
from platoonlc.experiment.report import TIME_COLUMNS

#: The warm-up benchmark's scene count (both strategies: most kernels compiled).
WARM_UP_COUNT = 2
#: The console script, as a user runs it (its workers import it as spawn's main module,
#: where ``python -m platoonlc``'s do not).
_SCRIPT = Path(sys.executable).with_name("platoonlc")
PLATOONLC = [str(_SCRIPT)] if _SCRIPT.is_file() else [sys.executable, "-m", "platoonlc"]


def fail(message: str) -> None:
    print(f"cpu_ratio: {message}", file=sys.stderr)
    sys.exit(2)


def commit(repo: Path, rev: str) -> str:
    """The commit ``rev`` names in ``repo``."""
    sha = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--quiet",
                          f"{rev}^{{commit}}"], capture_output=True, text=True)
    if sha.returncode != 0:
        fail(f"{rev!r} is not a commit of {repo}")
    return sha.stdout.strip()


def benchmark(tree: Path, out: Path, args: argparse.Namespace, count: int) -> float:
    """Run the benchmark of ``tree`` into ``out``; its CPU time (user + sys of the process
    and of the workers it waited for) [s]."""
    cmd = [*PLATOONLC, "benchmark", "--source", "synthetic", "--count", str(count),
           "--seed", str(args.seed), "--workers", str(args.workers), "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(tree / "src")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        fail(f"the benchmark of {tree.name} failed: {done.stderr.strip()[-300:]}")
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def results(out: Path) -> pd.DataFrame:
    df = pd.read_csv(out / "results.csv")
    return df.drop(columns=[c for c in TIME_COLUMNS if c in df])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="acca2c8", help="the revision before (default acca2c8)")
    ap.add_argument("--new", default="HEAD", help="the revision measured (default HEAD)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--count", type=int, default=10, help="synthetic scenes (default 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    if args.rounds < 1 or args.count < 1 or args.workers < 1:
        fail("--rounds, --count and --workers must be at least 1")
    repo = Path(__file__).resolve().parents[1]
    args.out.mkdir(parents=True, exist_ok=True)
    commits = {name: commit(repo, getattr(args, name)) for name in ("ref", "new")}
    trees = {name: args.out / "trees" / name for name in commits}
    for path in trees.values():
        if path.exists():
            fail(f"{path} exists (a run stopped midway?): remove it, or choose another --out")
    try:
        for name, path in trees.items():
            subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", "-f",
                            str(path), commits[name]], check=True, capture_output=True)
        measure(args, commits, trees)
    finally:
        for path in trees.values():
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force",
                            str(path)], check=False, capture_output=True)


def measure(args: argparse.Namespace, commits: dict[str, str], trees: dict[str, Path]) -> None:
    """The warm-ups and the alternated rounds; writes the report."""
    cpu: dict[str, list[float]] = {"ref": [], "new": []}
    same = {"ref": True, "new": True}
    first: dict[str, pd.DataFrame] = {}
    bar = progress.bar(total=2 * (args.rounds + 1), unit="benchmark", desc="cpu_ratio")
    for name, tree in trees.items():
        benchmark(tree, args.out / f"warm-up-{name}", args, WARM_UP_COUNT)
        bar.update(1)
    for r in range(args.rounds):
        for name in (("ref", "new") if r % 2 == 0 else ("new", "ref")):
            out = args.out / f"{name}-{r + 1}"
            cpu[name].append(round(benchmark(trees[name], out, args, args.count), 2))
            df = results(out)
            same[name] &= first.setdefault(name, df).equals(df)
            bar.update(1)
    bar.close()
    ratios = [a / b for a, b in zip(cpu["ref"], cpu["new"], strict=True)]
    report = {
        "commits": commits, "count": args.count, "seed": args.seed, "workers": args.workers,
        "cpu_s": cpu, "ratios": [round(x, 3) for x in ratios],
        "median_ratio": round(statistics.median(ratios), 3),
        "ratio_of_medians": round(statistics.median(cpu["ref"])
                                  / statistics.median(cpu["new"]), 3),
        "ratio_of_sums": round(sum(cpu["ref"]) / sum(cpu["new"]), 3),
        "results_same_every_round": same,
    }
    (args.out / "cpu_ratio.json").write_text(json.dumps(report, indent=1) + "\n")
    lines = [f"# CPU of `benchmark --source synthetic --count {args.count} --seed {args.seed}"
             f" --workers {args.workers}`, alternated", "",
             f"ref {args.ref} ({commits['ref'][:7]}), new {args.new} ({commits['new'][:7]})",
             "", "| round | ref [s] | new [s] | ref / new |", "|---|---|---|---|"]
    lines += [f"| {r + 1} | {a:.1f} | {b:.1f} | {x:.2f}× |"
              for r, (a, b, x) in enumerate(zip(cpu["ref"], cpu["new"], ratios, strict=True))]
    lines += ["", f"Median ratio {report['median_ratio']:.2f}×, ratio of the medians "
              f"{report['ratio_of_medians']:.2f}×, of the sums {report['ratio_of_sums']:.2f}×. "
              f"Each revision's results.csv the same in every round (the time columns "
              f"aside): ref {'yes' if same['ref'] else 'NO'}, new "
              f"{'yes' if same['new'] else 'NO'}."]
    (args.out / "cpu_ratio.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
