"""Command-line interface: ``demo``, ``simulate``, ``scenes``, ``benchmark``, ``ablation``,
``compare``, ``calibrate``, ``bench-solver``, ``profile``, ``config``.

Bad input (an unknown strategy, a malformed config or scene file, a negative duration)
prints one line ``platoonlc: error: ...`` and exits with status 2.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import click

from platoonlc import __version__, interrupt, progress
from platoonlc.config import (
    MAX_DURATION_S,
    PRESETS,
    SOLVERS,
    Config,
    config_toml,
    load_config,
    preset_config,
)
from platoonlc.coordination.strategies import (
    PAPER_STRATEGIES,
    STRATEGIES,
    make_strategy,
    strategy_name,
)
from platoonlc.errors import ConfigError, PlatoonLCError, PlatoonLCWarning
from platoonlc.fileio import write_text_atomic
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.scenarios.recorded import require_tracks
from platoonlc.scenarios.scene import Scene, load_scene
from platoonlc.scenarios.sources import SOURCES, make_scenes, scenes_for
from platoonlc.scenarios.synthetic import SIDES
from platoonlc.simulation.record import RunRecord
from platoonlc.simulation.simulator import RunResult, simulate

EXIT_USAGE = 2
#: Exit status of a benchmark in which some runs failed (the others are stored).
EXIT_RUN_ERRORS = 1


class _Path(click.Path):
    """``click.Path`` that refuses an empty value: ``--out ""`` (an unset ``$OUT``) would
    otherwise write into the current directory."""

    def convert(self, value, param, ctx):
        if isinstance(value, str) and not value.strip():
            self.fail("must not be empty", param, ctx)
        return super().convert(value, param, ctx)


def _check_duration(duration: float) -> None:
    if not 0 < duration <= MAX_DURATION_S:
        raise ConfigError(f"--duration must be in (0, {MAX_DURATION_S:g}] s, got {duration!r}")


def _with_options(cfg: Config, duration: float | None = None,
                  solver: str | None = None) -> Config:
    """Apply the command-line overrides of the config file."""
    if duration is not None:
        _check_duration(duration)
        if round(duration / cfg.simulation.dt) < 1:
            raise ConfigError(f"--duration {duration!r} s is shorter than one step "
                              f"({cfg.simulation.dt!r} s)")
        cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=duration))
    if solver is not None:
        cfg = cfg.replace(planner=dataclasses.replace(cfg.planner, solver=solver))
    return cfg


def _duration_option(fn):
    """--duration of the commands that run the closed loop."""
    return click.option("--duration", type=float, default=None,
                        help="Simulated time [s] (default 25).")(fn)


def _solver_option(fn):
    return click.option(
        "--solver", type=click.Choice(SOLVERS), default=None,
        help="Planner backend (default: planner.solver of the config, 'fast').")(fn)


NPC_HELP = ("How the NPCs move: by the traffic model, or (NGSIM scenes) along their "
            "recorded tracks, not reacting (replay) or until a CAV comes within reach "
            "ahead of them (replay-reactive); docs/traffic.md.")


def _npc_option(fn):
    from platoonlc.traffic.human import NPC_MODES

    return click.option("--npc", type=click.Choice(NPC_MODES), default=None,
                        help=NPC_HELP + " Default: traffic.npc of the config, 'model'.")(fn)


def _traffic_option(fn):
    from platoonlc.traffic.human import TRAFFIC_MODELS

    return click.option(
        "--traffic", type=click.Choice(TRAFFIC_MODELS), default=None,
        help="Who drives the NPCs: the paper's idealised EIDM drivers (eidm), human drivers "
             "(human), or SUMO through libsumo (sumo; the sumo extra). Default: "
             "traffic.model of the config (the default preset: human).")(fn)


def _with_traffic(cfg: Config, npc: str | None = None, traffic: str | None = None) -> Config:
    """``cfg`` with ``--npc`` and ``--traffic`` where given (checked together)."""
    changes: dict[str, Any] = {k: v for k, v in (("npc", npc), ("model", traffic))
                               if v is not None}
    if not changes:
        return cfg
    return cfg.replace(traffic=dataclasses.replace(cfg.traffic, **changes))


def _config_options(fn):
    """``--preset NAME`` and ``--config FILE`` (the file overrides the preset's fields)."""
    fn = click.option("--config", "config", type=_Path(dir_okay=False, path_type=Path),
                      default=None, help="TOML file overriding parameters of the preset.")(fn)
    return click.option("--preset", type=click.Choice(PRESETS), default="default",
                        show_default=True,
                        help="Shipped configuration: the default car (comfort limits, RSS, "
                             "a tyre-model plant), per-step (Table 2's rate bounds read per "
                             "step, the former default), the paper's, or realistic "
                             "(platoonlc config --preset NAME shows it).")(fn)


def _net_options(fn):
    """``--net FILE.net.xml`` and ``--edge ID[:LANE]``: a SUMO network's edge as the road."""
    fn = click.option("--edge", "edge", default=None, metavar="ID[:LANE]",
                      help="The edge of --net whose geometry is the road, and SUMO's index "
                           "of the lane that is the OL (default 0, the rightmost).")(fn)
    return click.option("--net", "net", type=_Path(dir_okay=False, path_type=Path),
                        default=None,
                        help="A SUMO network (FILE.net.xml): the road takes the lane width "
                             "and the curvature of its --edge (one curve; the sumo extra; "
                             "docs/traffic.md).")(fn)


def _with_net(cfg: Config, net: Path | None, edge: str | None):
    """``cfg`` with the road of ``--net``/``--edge`` where given, and that road (or None)."""
    if net is None and edge is None:
        return cfg, None
    if net is None or edge is None:
        raise ConfigError("--net and --edge go together: the network and its edge")
    from platoonlc.scenarios.sumo_net import read_net_road

    road = read_net_road(net, edge)
    click.echo(road.describe(), err=True)
    return cfg.replace(road=road.road(cfg.road)), road


def _load(preset: str, config: Path | None) -> Config:
    return load_config(config, base=preset_config(preset))


def run_and_write(scene: Scene, strategy: str, cfg: Config, out: Path,
                  show_progress: bool = True, record_plans: bool = True) -> RunResult:
    """Run one strategy and write trajectories.csv, summary.json, states.png,
    snapshots.png, replay.html (and plans.npz, the plans the CAVs executed)."""
    make_strategy(strategy, len(scene.cavs))  # a bad facilitator:K stops here, not mid-run
    out.mkdir(parents=True, exist_ok=True)
    n_steps = int(round(cfg.simulation.duration / cfg.simulation.dt))
    with progress.bar(total=n_steps, desc=f"{strategy:>11}", unit="step", show=show_progress,
                      leave=True) as bar:
        result = simulate(scene, strategy, cfg, record_plans=record_plans,
                          progress=lambda k, n: bar.update(k - bar.n))
    road = scene.road(cfg.road)
    summary = result.summary.to_dict()
    summary["config"] = cfg.replace(road=road).to_dict()  # the run's road: the scene's side
    rec = RunRecord(result.log, road, f"{scene.id}: {strategy}", result.summary.facilitator,
                    result.summary.completion_time_s, result.plans)
    rec.write(out, summary)
    from platoonlc.viz.plots import plot_snapshots, plot_states  # matplotlib: only here

    plot_states(rec.log, out / "states.png", rec.title)
    plot_snapshots(rec.log, rec.road, out / "snapshots.png", rec.completion_time_s, rec.title)
    _write_replay(out / "replay.html", rec)
    return result


def _write_replay(path: Path, rec: RunRecord) -> None:
    """The replay page of a run's record."""
    from platoonlc.viz.replay import replay_data, write_replay

    write_replay(path, replay_data(rec.log, rec.road, rec.title, rec.facilitator,
                                   rec.completion_time_s, rec.plans))


def comparison_table(results: dict[str, RunResult]) -> str:
    """Markdown table comparing the strategies of one scene."""
    head = ("| strategy | completed | completion time [s] | collisions | min gap [m] "
            "| min TTC [s] | RMS jerk [m/s³] | accel. chatter | solves | failures "
            "| median [ms] | p99 [ms] |")
    rows = [head, "|" + "---|" * 12]
    for name, res in results.items():
        s = res.summary
        ct = "-" if s.completion_time_s is None else f"{s.completion_time_s:.2f}"
        ttc = "inf" if s.min_ttc_s == float("inf") else f"{s.min_ttc_s:.2f}"
        rows.append(f"| {name} | {'yes' if s.completed else 'no'} | {ct} | {s.collisions} "
                    f"| {s.min_gap_m:.2f} | {ttc} | {s.comfort.rms_jerk:.2f} "
                    f"| {s.comfort.accel_chatter} | {s.solver.solves} | {s.solver.failures} "
                    f"| {s.solver.median_ms:.1f} | {s.solver.p99_ms:.1f} |")
    return "\n".join(rows)


@click.group()
@click.version_option(__version__, prog_name="platoonlc")
@click.option("--quiet", is_flag=True,
              help="No progress bars (they are drawn only on a terminal anyway).")
def cli(quiet: bool) -> None:
    """Cooperative lane changes of CAV platoons with a facilitator (Kim & Borrelli)."""
    progress.set_quiet(quiet)


def _force_option(fn):
    return click.option("--force", is_flag=True,
                        help="Overwrite the results of an earlier run in --out.")(fn)


def _claim(out: Path, force: bool, run_files: list[str]) -> None:
    """Refuse an --out that holds an earlier run's results, unless --force."""
    found = [name for name in run_files if (out / name).exists()]
    if found and not force:
        raise ConfigError(f"{out} holds the results of an earlier run ({found[0]}); pass "
                          f"--force to overwrite them or choose another --out")


def _strategy_option(ctx, param, value):
    """--strategy: one name of the library (checked here, K against the platoon later)."""
    if value is None:
        return value
    try:
        return strategy_name(value)
    except ConfigError as exc:
        raise click.BadParameter(str(exc)) from None


STRATEGY_HELP = (f"{', '.join(STRATEGIES)}, or facilitator:K (CAV K as the facilitator); "
                 "docs/strategies.md.")


#: Simulated time of the demo [s] unless --duration or the config file says otherwise: the
#: default car's platoon lane change on the built-in scene takes about 27 s (three lane
#: changes of 3-4 s and the gaps between them), beyond the paper's 25 s of Table 3.
DEMO_DURATION_S = 40.0


@cli.command()
@click.option("--out", "out", type=_Path(file_okay=False, path_type=Path),
              default=Path("out/demo"), show_default=True, help="Output folder.")
@_config_options
@click.option("--duration", type=float, default=None,
              help=f"Simulated time [s] (default {DEMO_DURATION_S:g}, or the config file's).")
@_solver_option
@_traffic_option
@_net_options
@_force_option
def demo(out: Path, preset: str, config: Path | None, duration: float | None,
         solver: str | None, traffic: str | None, net: Path | None, edge: str | None,
         force: bool) -> None:
    """Run the built-in dense scene with both strategies and compare them."""
    _claim(out, force, ["comparison.md", *(f"{s}/summary.json" for s in PAPER_STRATEGIES)])
    cfg = _load(preset, config)
    if duration is None and cfg.simulation.duration == preset_config(preset).simulation.duration:
        duration = DEMO_DURATION_S
    cfg = _with_traffic(_with_options(cfg, duration, solver), traffic=traffic)
    cfg, net_road = _with_net(cfg, net, edge)
    scene = builtin_scene(cfg.coordination.n_cavs)
    if net_road is not None:
        net_road.check_target_sides([scene.target_side])
    results = {}
    for strategy in PAPER_STRATEGIES:
        results[strategy] = run_and_write(scene, strategy, cfg, out / strategy)
    table = comparison_table(results)
    write_text_atomic(out / "comparison.md", table + "\n")
    click.echo(table)
    click.echo(f"\nwrote {out}/<strategy>/{{trajectories.csv,summary.json,states.png,"
               f"snapshots.png,replay.html,plans.npz}} and {out}/comparison.md")


@cli.command("simulate")
@click.option("--strategy", required=True, callback=_strategy_option, help=STRATEGY_HELP)
@click.option("--out", "out", type=_Path(file_okay=False, path_type=Path), required=True)
@_duration_option
@_config_options
@click.option("--scene", "scene_spec", default=None,
              help="Scene FILE.jsonl:INDEX (0-based), FILE.jsonl:SCENE_ID, FILE.json, or a "
                   "CommonRoad highway scenario FILE.xml (its planning problems as the "
                   "platoon; default: the built-in scene).")
@_solver_option
@_npc_option
@_traffic_option
@_net_options
@_force_option
def simulate_cmd(strategy: str, out: Path, duration: float | None, preset: str,
                 config: Path | None, scene_spec: str | None, solver: str | None,
                 npc: str | None, traffic: str | None, net: Path | None, edge: str | None,
                 force: bool) -> None:
    """Run one strategy on one scene and write its results."""
    _claim(out, force, ["summary.json", "trajectories.csv"])
    cfg = _with_traffic(_with_options(_load(preset, config), duration, solver), npc, traffic)
    cfg, net_road = _with_net(cfg, net, edge)
    if scene_spec is not None and not scene_spec.strip():
        raise ConfigError("--scene must not be empty (leave it out for the built-in scene)")
    scene = load_scene(scene_spec) if scene_spec else builtin_scene(cfg.coordination.n_cavs)
    if net_road is not None:
        net_road.check_target_sides([scene.target_side])
    require_tracks(scene, cfg.traffic.npc)  # before anything is written
    res = run_and_write(scene, strategy, cfg, out)
    click.echo(comparison_table({strategy: res}))


def _scenes_file_option(fn):
    return click.option("--scenes", "scenes_file", type=_Path(dir_okay=False, path_type=Path),
                        default=None,
                        help="Run the scenes of this file (JSON lines, as `platoonlc scenes` "
                             "writes; the first --count of them if given) instead of "
                             "drawing them.")(fn)


def _write_jsonl(path: Path, scenes: list[Scene]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, "".join(json.dumps(sc.to_dict()) + "\n" for sc in scenes))


def _source_options(fn):
    fn = click.option("--distinct-platoons", is_flag=True,
                      help="NGSIM scenes: no two with the same data vehicles as CAVs (the "
                           "paper's rule allows it).")(fn)
    fn = click.option("--side", type=click.Choice(SIDES), default="both", show_default=True,
                      help="Synthetic scenes: the Target Lane left or right of the OL, or "
                           "both (drawn per scene).")(fn)
    fn = click.option("--n-cavs", type=int, default=3, show_default=True,
                      help="Platoon size.")(fn)
    fn = click.option("--max-gap", type=float, default=9.0, show_default=True,
                      help="Every bumper gap inside the platoon is below this [m].")(fn)
    fn = click.option("--seed", type=int, default=0, show_default=True)(fn)
    fn = click.option("--count", type=int, default=None,
                      help="Number of scenes (required, but with --scenes FILE).")(fn)
    fn = click.option("--location", default=None,
                      help="Site of a combined NGSIM file (default: the only one).")(fn)
    fn = click.option("--data", type=_Path(dir_okay=False, path_type=Path), default=None,
                      help="NGSIM trajectory file (any public layout).")(fn)
    fn = click.option("--source", type=click.Choice(SOURCES), default="synthetic",
                      show_default=True)(fn)
    return fn


@cli.command("scenes")
@_source_options
@click.option("--out", "out", type=_Path(dir_okay=False, path_type=Path), required=True,
              help="Scenes file to write (JSON lines).")
@click.option("--recorded", is_flag=True,
              help="NGSIM scenes: keep what their NPCs did next in the data, over --duration "
                   "(for simulate --npc replay).")
@click.option("--duration", type=float, default=None,
              help="With --recorded: the seconds of track to keep (default 25).")
@_config_options
def scenes_cmd(source, data, location, count, seed, max_gap, n_cavs, side, distinct_platoons,
               out, recorded, duration, preset, config) -> None:
    """Draw scenes by the paper's rule (NGSIM) or from the calibrated generator."""
    if duration is not None and not recorded:
        raise ConfigError("--duration is for --recorded (the seconds of track to keep)")
    cfg = _with_options(_load(preset, config), duration)
    keep = (cfg.simulation.duration, cfg.road.lane_width) if recorded else None
    scenes, draws, label = make_scenes(source, data, location, count, seed, max_gap, n_cavs, side,
                                       distinct_platoons, keep)
    _write_jsonl(out, scenes)
    click.echo(f"wrote {len(scenes)} scenes to {out} ({label}; {draws} draws)")


def _strategy_list(spec: str) -> list[str]:
    names = [x.strip() for x in spec.split(",") if x.strip()]
    if names == ["all"]:
        return list(STRATEGIES)
    if not names:
        raise ConfigError(f"--strategies: none given; choose from all, "
                          f"{', '.join(STRATEGIES)} or facilitator:K")
    try:
        out = [strategy_name(x) for x in names]
    except ConfigError as exc:
        raise ConfigError(f"--strategies: {exc}") from None
    if len(set(out)) < len(out):
        raise ConfigError(f"--strategies: {spec!r} names a strategy twice")
    return out


@cli.command("benchmark")
@_source_options
@_scenes_file_option
@click.option("--strategies", default="passive,facilitator", show_default=True,
              help="Comma-separated strategies, or all: " + STRATEGY_HELP)
@click.option("--workers", type=int, default=1, show_default=True)
@click.option("--backend", type=click.Choice(("local", "ray")), default="local",
              show_default=True, help="Worker processes, or a Ray cluster.")
@click.option("--ray-address", default=None, help="Join this Ray cluster (default: start one).")
@click.option("--out", "out", type=_Path(file_okay=False, path_type=Path), required=True)
@click.option("--resume", is_flag=True, help="Continue the runs stored in --out.")
@_config_options
@_duration_option
@_solver_option
@click.option("--faults", default=None, metavar="FILE",
              help="Run the fault campaign of FILE (TOML, one table per row; 'default': "
                   "the shipped rows) instead of one benchmark.")
@click.option("--save-trajectories", is_flag=True,
              help="Keep every run's trajectories as OUT/trajectories/SCENE__STRATEGY.parquet "
                   "(for replay --run and animate --run).")
@_npc_option
@_traffic_option
@_net_options
def benchmark_cmd(source, data, location, count, seed, max_gap, n_cavs, side,
                  distinct_platoons, scenes_file,
                  strategies, workers, backend, ray_address, out, resume, preset, config,
                  duration, solver, faults, save_trajectories, npc, traffic, net,
                  edge) -> None:
    """Run every scene with every strategy and write the Table-3 report."""
    import time

    from platoonlc.experiment.report import write_report
    from platoonlc.experiment.runner import run_benchmark

    names = _strategy_list(strategies)
    for name in names:
        make_strategy(name, n_cavs)
    cfg = _with_traffic(_with_options(_load(preset, config), duration, solver), npc, traffic)
    cfg = cfg.replace(coordination=dataclasses.replace(cfg.coordination, n_cavs=n_cavs))
    cfg, net_road = _with_net(cfg, net, edge)
    keep = None if cfg.traffic.npc == "model" else (cfg.simulation.duration,
                                                    cfg.road.lane_width)
    if keep is not None and (cfg.faults.hard_brake_events or faults is not None):
        raise ConfigError(f"--npc {cfg.traffic.npc}: fault campaigns drive NPCs by the "
                          f"model, which a replay does not; use --npc model")
    if faults is not None:
        from platoonlc.experiment.faults import load_fault_rows, run_fault_campaign

        rows = load_fault_rows(faults, cfg)  # checked before any scene is drawn
        if cfg.faults.active:
            click.echo(f"platoonlc: warning: the configuration already injects faults "
                       f"({cfg.faults.describe()}); every fault row, the nominal one too, "
                       f"runs with them (faults.md says so)", err=True)
    scenes, draws, label = scenes_for(scenes_file, source, data, location, count, seed, max_gap,
                                      n_cavs, side, distinct_platoons, keep,
                                      cfg.traffic.npc)
    if net_road is not None:
        net_road.check_target_sides([s.target_side for s in scenes])
        label += f", road: edge {net_road.edge} of {net_road.net.name}"
    label += f", traffic: {cfg.traffic.model}"
    if cfg.traffic.model == "sumo":
        label += f" ({cfg.traffic.sumo_car_following} + {cfg.traffic.sumo_lane_change})"
    if keep is not None:
        label += f", NPCs: {cfg.traffic.npc}"
    t0 = time.perf_counter()
    if faults is not None:
        run_fault_campaign(scenes, names, rows, out, workers, resume=resume, backend=backend,
                           ray_address=ray_address, save_trajectories=save_trajectories)
        _write_jsonl(out / "scenes.jsonl", scenes)
        click.echo((out / "faults.md").read_text(encoding="utf-8"))
        click.echo(f"{len(scenes)} scenes x {len(names)} strategies x {len(rows)} fault rows "
                   f"in {time.perf_counter() - t0:.0f} s wall; wrote {out}/faults.md, "
                   f"faults.json and one benchmark folder per row")
        return
    store = run_benchmark(scenes, names, cfg, out, workers=workers, backend=backend,
                          resume=resume, ray_address=ray_address,
                          save_trajectories=save_trajectories)
    try:
        _write_jsonl(out / "scenes.jsonl", scenes)
        summary = write_report(store.rows(), names, out, f"Table 3: {label}",
                               f"{label}, seed {seed}, {draws} draws", store.errors(),
                               cfg.faults.describe())
    finally:
        store.close()
    click.echo((out / "summary.md").read_text(encoding="utf-8"))
    click.echo(f"{summary['scenes']} scenes x {len(names)} strategies in "
               f"{time.perf_counter() - t0:.0f} s wall ({workers} {backend} "
               f"worker{'' if workers == 1 else 's'}); "
               f"wrote {out}/results.csv, summary.json, summary.md, completion_times.png")
    if summary["errors"]:
        click.echo(f"platoonlc: {len(summary['errors'])} runs failed with an error (listed "
                   f"in {out}/summary.md); --resume runs them again", err=True)
        raise click.exceptions.Exit(EXIT_RUN_ERRORS)


@cli.command("ablation")
@_source_options
@_scenes_file_option
@click.option("--variants", default="all", show_default=True,
              help="Comma-separated variants (see docs/results.md), or all.")
@click.option("--strategies", default="passive,facilitator", show_default=True,
              help="Comma-separated strategies, or all: " + STRATEGY_HELP)
@click.option("--workers", type=int, default=1, show_default=True)
@click.option("--out", "out", type=_Path(file_okay=False, path_type=Path), required=True)
@click.option("--resume", is_flag=True, help="Continue the runs stored in --out.")
@_duration_option
def ablation_cmd(source, data, location, count, seed, max_gap, n_cavs, side,
                 distinct_platoons, scenes_file,
                 variants, strategies, workers, out, resume, duration) -> None:
    """Every deviation from the paper undone one at a time, and the presets, on the same
    scenes: one benchmark per variant and OUT/ablation.md with a row per variant."""
    from platoonlc.experiment.ablation import ablation_markdown, parse_variants, run_ablation

    chosen = parse_variants(variants)
    names = _strategy_list(strategies)
    base = {"coordination": {"n_cavs": n_cavs}}
    if duration is not None:
        _check_duration(duration)
        base["simulation"] = {"duration": duration}
    scenes, _, label = scenes_for(scenes_file, source, data, location, count, seed, max_gap,
                                  n_cavs, side, distinct_platoons)
    table = run_ablation(scenes, names, chosen, out, workers, base, resume)
    _write_jsonl(out / "scenes.jsonl", scenes)
    click.echo(f"# Ablation: {label}, seed {seed}, {len(scenes)} scenes\n")
    click.echo(ablation_markdown(table, names))


@cli.command("calibrate")
@click.option("--data", type=_Path(dir_okay=False, path_type=Path), required=True,
              help="NGSIM trajectory file (any public layout).")
@click.option("--location", default=None, help="Site of a combined NGSIM file.")
@click.option("--out", "out", type=_Path(file_okay=False, path_type=Path),
              default=Path("out/calibration"), show_default=True)
@click.option("--lc-scenes", type=click.IntRange(min=0), default=40, show_default=True,
              help="Synthetic scenes on which to measure the human drivers' lane-change "
                   "rate ([traffic] of the default preset and --config); 0: do not.")
@click.option("--config", "config_path", type=_Path(dir_okay=False, path_type=Path),
              default=None, help="TOML file overriding the default preset ([traffic]).")
def calibrate_cmd(data: Path, location: str | None, out: Path, lc_scenes: int,
                  config_path: Path | None) -> None:
    """Fit the synthetic traffic model to NGSIM data and compare the scenes; measure the
    lane-change rate of the data and of human drivers on synthetic scenes."""
    from platoonlc.experiment.calibration import run_calibration

    cfg = _load("default", config_path)
    res = run_calibration(data, out, location, rate_scenes=lc_scenes, cfg=cfg)
    click.echo(json.dumps(res["model"], indent=2))
    rates = res["lane_changes"]
    if rates:
        click.echo(f"lane changes per vehicle-hour: I-80 {rates['ngsim']['per_vehicle_hour']}, "
                   f"synthetic {rates['synthetic']['per_vehicle_hour']} "
                   f"(ratio {rates['ratio']})")
    d = res["drivers"]
    click.echo("drivers (median, split-half CV): " + ", ".join(
        f"{k} {d[k].get('median', '-')} ({d[k].get('split_half_cv', '-')})" for k in d)
        + " (drivers.md)")
    click.echo(f"embedded model {'matches' if res['embedded_model_matches'] else 'differs'}; "
               f"wrote {out}/model.json, comparison.md, comparison.png, drivers.md, "
               f"drivers.json" + (", lane_changes.md" if rates else ""))


@cli.command("compare")
@click.argument("ref", type=_Path(file_okay=False, path_type=Path))
@click.argument("other", type=_Path(file_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def compare_cmd(ref, other, as_json) -> None:
    """Compare two benchmark folders run by run (REF is the reference, e.g. --solver ipopt):
    outcome agreement, collisions, how far the CAVs' inputs are apart, and comfort."""
    from platoonlc.experiment.compare import (
        compare_markdown,
        compare_runs,
        load_inputs,
        load_runs,
        mismatches,
    )

    ref_runs, other_runs = load_runs(ref), load_runs(other)
    for what in mismatches(ref, other, ref_runs, other_runs):
        warnings.warn(f"not like for like: {what}", PlatoonLCWarning, stacklevel=1)
    result = compare_runs(ref_runs, other_runs, load_inputs(ref), load_inputs(other))
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        click.echo(compare_markdown(result, ref.name, other.name), nl=False)


@cli.command("bench-solver")
@click.option("--scenes", "k", type=int, default=5, show_default=True,
              help="Number of fixed synthetic scenes (both strategies each).")
@click.option("--rounds", type=int, default=1, show_default=True,
              help="Replays of the recorded problems, each from the same state; the solve "
                   "times pool them, and each round's are listed.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@_duration_option
@_config_options
def bench_solver_cmd(k: int, rounds: int, as_json: bool, duration: float | None, preset: str,
                     config: Path | None) -> None:
    """Replay the planner problems of K scenes through both backends; compare them."""
    from platoonlc.experiment.solverbench import bench_solver, report_markdown

    if k < 1:
        raise ConfigError(f"--scenes must be >= 1, got {k}")
    if rounds < 1:
        raise ConfigError(f"--rounds must be >= 1, got {rounds}")
    cfg = _with_options(_load(preset, config), duration)
    report = bench_solver(k, cfg, rounds=rounds)
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(report_markdown(report))


@cli.command("profile")
@click.option("--scenes", "k", type=int, default=3, show_default=True,
              help="Number of fixed synthetic scenes (seed 0).")
@click.option("--strategy", default="facilitator", show_default=True,
              callback=_strategy_option, help=STRATEGY_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@_duration_option
@_config_options
@_solver_option
def profile_cmd(k: int, strategy: str, as_json: bool, duration: float | None, preset: str,
                config: Path | None, solver: str | None) -> None:
    """Where a closed-loop run's time goes: QP, function evaluations, requests, perception,
    simulation, logging (cProfile over K fixed scenes)."""
    from platoonlc.experiment.profile import profile_markdown, profile_runs

    if k < 1:
        raise ConfigError(f"--scenes must be >= 1, got {k}")
    report = profile_runs(k, strategy, _with_options(_load(preset, config), duration, solver))
    click.echo(json.dumps(report, indent=2) if as_json else profile_markdown(report), nl=False)


@cli.command("audit")
@click.argument("run_dir", type=_Path(exists=True, file_okay=False, path_type=Path))
@click.option("--run", default=None, metavar="SCENE_ID:STRATEGY",
              help="A run of a benchmark folder saved with --save-trajectories.")
@click.option("--mu", type=click.FloatRange(0.05, 1.5), default=0.9, show_default=True,
              help="Tyre-road friction of the replay's plant.")
def audit_cmd(run_dir: Path, run: str | None, mu: float) -> None:
    """Audit a run from its trajectories: jerk, lateral acceleration and jerk, lane-change
    durations, and its lane changes replayed through the single-track plant with tyres.
    Writes RUN_DIR/audit.json (audit-SCENE__STRATEGY.json for --run) and prints Markdown."""
    from platoonlc.experiment.audit import audit, audit_markdown
    from platoonlc.models.plant import PlantParams

    rec = RunRecord.load(run_dir, run)
    motion, replays = audit(rec.log, rec.road, PlantParams(model="single_track", mu=mu))
    name = "audit.json" if run is None else (
        "audit-" + run.replace(":", "__").replace("/", "_") + ".json")
    write_text_atomic(run_dir / name, json.dumps(
        {"run": rec.title, "motion": motion.to_dict(),
         "replay": [dataclasses.asdict(r) for r in replays]}, indent=2) + "\n")
    click.echo(audit_markdown(rec.title, motion, replays), nl=False)


@cli.command("replay")
@click.argument("run_dir", type=_Path(exists=True, file_okay=False, path_type=Path))
@click.option("--run", default=None, metavar="SCENE_ID:STRATEGY",
              help="A run of a benchmark folder saved with --save-trajectories.")
@click.option("--out", "out", type=_Path(dir_okay=False, path_type=Path), default=None,
              help="The page to write (default: RUN_DIR/replay.html, or "
                   "RUN_DIR/replay-SCENE__STRATEGY.html for --run).")
def replay_cmd(run_dir: Path, run: str | None, out: Path | None) -> None:
    """Write a self-contained HTML replay of a run, to watch in any browser."""
    rec = RunRecord.load(run_dir, run)
    if out is None:
        out = run_dir / ("replay.html" if run is None else
                         "replay-" + run.replace(":", "__").replace("/", "_") + ".html")
    _write_replay(out, rec)
    click.echo(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")


@cli.command("animate")
@click.argument("run_dir", type=_Path(exists=True, file_okay=False, path_type=Path))
@click.option("--run", default=None, metavar="SCENE_ID:STRATEGY",
              help="A run of a benchmark folder saved with --save-trajectories.")
@click.option("--format", "fmt", type=click.Choice(("gif", "mp4")), default="gif",
              show_default=True)
@click.option("--out", "out", type=_Path(dir_okay=False, path_type=Path), default=None,
              help="The file to write (default: RUN_DIR/animation.FORMAT).")
@click.option("--fps", type=int, default=10, show_default=True,
              help="Frames per second of the file (the run is sampled at this rate).")
def animate_cmd(run_dir: Path, run: str | None, fmt: str, out: Path | None, fps: int) -> None:
    """The bird's-eye animation of a run as a GIF or an MP4, for slides."""
    from platoonlc.viz.animate import animate

    if not 1 <= fps <= 50:
        raise ConfigError(f"--fps must be in 1..50, got {fps}")
    rec = RunRecord.load(run_dir, run)
    out = out or run_dir / f"animation.{fmt}"
    n = animate(rec.log, rec.road, rec.title, rec.facilitator, out, fmt, fps)
    click.echo(f"wrote {out} ({n} frames, {out.stat().st_size / 1e6:.2f} MB)")


@cli.command("export")
@click.argument("run_dir", type=_Path(exists=True, file_okay=False, path_type=Path))
@click.option("--run", default=None, metavar="SCENE_ID:STRATEGY",
              help="A run of a benchmark folder saved with --save-trajectories.")
@click.option("--format", "fmt", type=click.Choice(("commonroad", "sumo")),
              default="commonroad", show_default=True,
              help="commonroad: a CommonRoad scenario (FILE.xml); sumo: a SUMO configuration "
                   "that replays the run (FILE.sumocfg, its network and trajectories beside "
                   "it; the sumo extra).")
@click.option("--out", "out", type=_Path(dir_okay=False, path_type=Path), required=True)
@click.option("--step", type=float, default=None,
              help="The scenario's time step [s], a multiple of the run's (e.g. 0.1, "
                   "CommonRoad's usual; default: the run's).")
def export_cmd(run_dir: Path, run: str | None, fmt: str, out: Path,
               step: float | None) -> None:
    """Export a run: as a CommonRoad scenario (the scene, every vehicle's trajectory and
    one planning problem per CAV, its goal the target lane), or as a SUMO configuration
    that replays it (sumo -c FILE.sumocfg, or sumo-gui)."""
    rec = RunRecord.load(run_dir, run)
    log, road, title = rec.log, rec.road, rec.title
    if fmt == "sumo":
        from platoonlc.traffic.sumo import export_sumo

        if out.suffix != ".sumocfg":
            raise ConfigError(f"--format sumo writes a SUMO configuration: --out must end in "
                              f".sumocfg, got {out.name!r}")
        if step is not None:
            raise ConfigError("--step is for --format commonroad (a SUMO replay keeps the "
                              "run's step)")
        out.parent.mkdir(parents=True, exist_ok=True)
        n, _ = export_sumo(log, road, title, out)
        stem = out.name.removesuffix(".sumocfg")
        click.echo(f"wrote {out} with {stem}.net.xml, {stem}.types.add.xml and {stem}.fcd.xml "
                   f"({n} vehicles); replay: sumo -c {out} (writes {stem}.replayed.fcd.xml)")
        return
    from platoonlc.viz.commonroad import export_commonroad

    n = export_commonroad(log, road, title, out, step)
    size = out.stat().st_size / 1e6
    click.echo(f"wrote {out} ({n} vehicles, {log['cav_index'].nunique()} planning "
               f"problems, {size:.1f} MB)")


@cli.command("config")
@_config_options
def config_cmd(preset: str, config: Path | None) -> None:
    """Print the effective configuration (a preset, a TOML file over it) as TOML."""
    cfg = _load(preset, config)  # a bad file fails before anything is printed
    click.echo(f"# platoonlc {__version__}: preset {preset!r}"
               + (f", then {config}" if config else "") + "; every field with its value. "
               "Units and meanings: the docstrings of platoonlc.config.")
    click.echo(config_toml(cfg), nl=False)


#: what click (>= 8.2) raises for a group called without a command
NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``platoonlc`` console script. SIGTERM ends a command as Ctrl-C
    does (stored results stay, workers stop), and both do so inside IPOPT too
    (:mod:`platoonlc.interrupt`)."""
    with interrupt.installed():
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    with warnings.catch_warnings():
        python_shows = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None) -> None:
            """A platoonlc warning as one line on stderr; others as Python shows them."""
            if issubclass(category, PlatoonLCWarning):
                click.echo(f"platoonlc: warning: {' '.join(str(message).split())}", err=True)
            else:
                python_shows(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        return _run(argv)


def _run(argv: list[str] | None) -> int:
    try:
        status = cli.main(args=argv, prog_name="platoonlc", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except NO_ARGS_IS_HELP as exc:  # plain `platoonlc`: the help, as --help shows it
        click.echo(exc.ctx.get_help() if exc.ctx else exc.format_message())
        return 0
    except click.ClickException as exc:
        click.echo(f"platoonlc: error: {' '.join(exc.format_message().split())}", err=True)
        return EXIT_USAGE
    except click.exceptions.Abort:
        click.echo("platoonlc: aborted", err=True)
        return 130
    except PlatoonLCError as exc:
        click.echo(f"platoonlc: error: {' '.join(str(exc).split())}", err=True)
        return EXIT_USAGE
    except OSError as exc:  # an output path that cannot be written (/proc/x, FILE/x, ...)
        where = f"{exc.filename}: " if exc.filename else ""
        click.echo(f"platoonlc: error: cannot write {where}{exc.strerror or exc}", err=True)
        return EXIT_USAGE
    # Without standalone mode click returns a command's Exit status instead of raising it.
    return status if isinstance(status, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())


def _console() -> None:
    sys.exit(main())
