"""Where a command's scenes come from: drawn from a source (synthetic, or extracted from
NGSIM data) or read from a scene file (:func:`scenes_for`, :func:`make_scenes`). The
messages name the command-line options, since that is where the arguments come from."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from platoonlc.errors import ConfigError, DataWarning
from platoonlc.scenarios.recorded import require_tracks
from platoonlc.scenarios.scene import MAX_CAVS, MIN_CAVS, Scene, load_scenes
from platoonlc.scenarios.synthetic import synthetic_scenes

SOURCES = ("synthetic", "ngsim")


#: The most scenes one command draws (the study has 200; a million runs is years of CPU).
MAX_SCENES = 100_000


def scenes_for(scenes_file: Path | None, source: str, data: Path | None,
               location: str | None, count: int | None, seed: int, max_gap: float,
               n_cavs: int, side: str, distinct: bool = False,
               recorded: tuple[float, float] | None = None,
               npc: str = "model") -> tuple[list[Scene], int, str]:
    """The scenes of a command: those of ``scenes_file``, or drawn (:func:`make_scenes`).
    ``recorded``: (duration [s], lane width [m]) of the NGSIM tracks the scenes must
    carry for ``traffic.npc`` = ``npc``."""
    if scenes_file is None:
        return make_scenes(source, data, location, count, seed, max_gap, n_cavs, side,
                           distinct, recorded)
    if data is not None or source != "synthetic" or distinct:
        raise ConfigError("--scenes FILE runs the scenes of a file: it takes no --source, "
                          "--data or --distinct-platoons")
    scenes = load_scenes(scenes_file)
    if count is not None:
        if not 1 <= count <= len(scenes):
            raise ConfigError(f"--count must be in 1..{len(scenes)} (the scenes of "
                              f"{scenes_file}), got {count}")
        scenes = scenes[:count]
    sizes = {len(sc.cavs) for sc in scenes}
    if sizes != {n_cavs}:
        raise ConfigError(f"{scenes_file}: its scenes have {', '.join(map(str, sorted(sizes)))} "
                          f"CAVs; pass --n-cavs to match")
    for sc in scenes:
        require_tracks(sc, npc)
    return scenes, sum(sc.draws or 1 for sc in scenes), f"scenes of {scenes_file.name}"


def make_scenes(source: str, data: Path | None, location: str | None, count: int | None,
                seed: int, max_gap: float, n_cavs: int, side: str = "both",
                distinct: bool = False, recorded: tuple[float, float] | None = None,
                ) -> tuple[list[Scene], int, str]:
    """Scenes of a source: (scenes, draws made, a label of the source); with ``recorded``
    = (duration [s], lane width [m]) NGSIM scenes carry their NPCs' recorded tracks
    (:mod:`platoonlc.scenarios.recorded`)."""

    from platoonlc.scenarios.extract import ExtractionRule, extract_scenes, platoon_of
    from platoonlc.scenarios.ngsim import read_ngsim

    if count is None:
        raise ConfigError("--count is required: how many scenes to draw")
    if not 1 <= count <= MAX_SCENES:
        raise ConfigError(f"--count must be in 1..{MAX_SCENES}, got {count}")
    if not MIN_CAVS <= n_cavs <= MAX_CAVS:
        raise ConfigError(f"--n-cavs must be in {MIN_CAVS}..{MAX_CAVS}, got {n_cavs}")
    if seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {seed}")
    if not max_gap > 0:
        raise ConfigError(f"--max-gap must be > 0, got {max_gap}")
    if source == "synthetic" and distinct:
        raise ConfigError("--distinct-platoons is for --source ngsim (synthetic platoons are "
                          "all distinct)")
    if source == "synthetic" and recorded is not None:
        raise ConfigError("recorded tracks (--npc replay, --recorded) come from NGSIM data: "
                          "use --source ngsim")
    if source == "synthetic":
        if data is not None:
            raise ConfigError("--data is for --source ngsim")
        scenes = synthetic_scenes(count, seed, n_cavs=n_cavs, max_gap=max_gap, sides=side)
        return scenes, sum(sc.draws or 1 for sc in scenes), "synthetic (calibrated to I-80 cam 6)"
    if data is None:
        raise ConfigError("--source ngsim needs --data PATH")
    if side != "both":
        raise ConfigError("--side is for --source synthetic (an NGSIM scene's side is its "
                          "lane pair's)")
    traj = read_ngsim(data, location)
    rule = ExtractionRule(n_cavs=n_cavs, max_gap=max_gap, distinct_platoons=distinct)
    scenes, draws = extract_scenes(traj, count, np.random.default_rng(seed), rule)
    if recorded is not None:
        from platoonlc.scenarios.recorded import lane_centres, recorded_tracks

        centres = lane_centres(traj)
        if not centres:
            warnings.warn(f"{data}: no lateral positions (Local_X absent or one value "
                          f"everywhere): the replayed lane changes are reconstructed from "
                          f"the frames where Lane_ID changes", DataWarning, stacklevel=2)
        scenes = [sc.with_recorded(recorded_tracks(traj, sc, *recorded, centres=centres))
                  for sc in scenes]
    platoons = len({platoon_of(sc) for sc in scenes})
    return scenes, draws, (f"NGSIM {data.name}" + (f" ({traj.location})" if traj.location else "")
                           + f", {platoons} distinct platoons")


