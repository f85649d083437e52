"""The recorded tracks of an NGSIM scene's NPCs, for replaying them (``--npc replay``).

A scene drawn from NGSIM data (:mod:`platoonlc.scenarios.extract`) holds the state of every
vehicle at one frame. :func:`recorded_tracks` adds what each of its NPCs did next in the
data: its position along the road s [m], its lateral position e_y [m] and its speed v [m/s]
every :data:`SAMPLE_FRAMES` frames, from the scene's frame until its track ends (it left
the camera view or the data) or the run's duration is covered.

The lateral position is the data's Local_X, mapped into the run's road: 0 at the centre of
the original lane (OL) and the target lane's centre at the road's ``tl_offset``, scaled by
the ratio of the road's lane width to the data's (the lane centres of the data are the
median Local_X of each lane over the file; Local_X grows towards the higher lane ids, to
the right of the traffic). A vehicle that changes into a lane beyond the two of the scene
goes on there, out of the way of the run's vehicles. Local_X is smoothed by a centred
moving average over :data:`SMOOTH_FRAMES` frames (the video tracking jitters laterally by
decimetres); s and v are the data's.

Where the file has no usable Local_X (absent, or the same value everywhere, as in the
shared I-80 camera-6 file, whose Local_X is 0), a lane change is reconstructed from the
frame at which the vehicle's Lane_ID changes: its centre crosses the lane line then, on a
quintic path of :data:`LC_RECONSTRUCTED_S` centred on that frame (a human lane change takes
3-5 s, Toledo and Zohar 2007).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from platoonlc.errors import ConfigError, DataError, SceneError
from platoonlc.scenarios.ngsim import FRAME_S, Trajectories
from platoonlc.traffic.human import quintic

if TYPE_CHECKING:
    from platoonlc.scenarios.scene import Scene

#: Frames per stored sample (2: every 0.2 s; a replay interpolates linearly between them).
SAMPLE_FRAMES = 2
#: Frames of the centred moving average over Local_X (1.1 s).
SMOOTH_FRAMES = 11
#: Decimals kept in a scene file [m, m/s] (those of the scene's own s and v).
DECIMALS = 3
#: The duration of a lane change reconstructed from Lane_ID alone [s].
LC_RECONSTRUCTED_S = 4.0


@dataclass(frozen=True)
class RecordedTracks:
    """What the NPCs of a scene did in the data after the scene's frame.

    Attributes:
        dt: time between samples [s].
        ids: the NPCs' vehicle ids, a row each.
        s, e_y, v: (len(ids), n_samples) arrays of the position along the road [m], the
            lateral position in the run's road [m] and the speed [m/s] at t = k dt from
            the scene's start; NaN after a vehicle's track has ended.
    """

    dt: float
    ids: tuple[int, ...]
    s: np.ndarray
    e_y: np.ndarray
    v: np.ndarray

    def __post_init__(self) -> None:
        if not self.dt > 0:
            raise SceneError(f"recorded.dt must be > 0, got {self.dt!r}")
        shape = (len(self.ids), self.s.shape[1] if self.s.ndim == 2 else -1)
        for name in ("s", "e_y", "v"):
            a = getattr(self, name)
            if a.ndim != 2 or a.shape != shape or shape[1] < 1:
                raise SceneError(f"recorded.{name}: one row of samples per vehicle of "
                                 f"recorded.ids, all of one length")
        ok = np.isfinite(self.s)
        if not np.array_equal(ok, np.isfinite(self.e_y)) or not np.array_equal(
                ok, np.isfinite(self.v)) or not ok[:, 0].all():
            raise SceneError("recorded: every track starts at the scene's start and has "
                             "s, e_y and v up to where it ends")
        if np.any(np.diff(ok.astype(np.int8), axis=1) > 0):
            raise SceneError("recorded: a track resumes after it ended")
        if np.any(self.v[ok] < 0):
            raise SceneError("recorded.v: negative speed")

    @property
    def duration(self) -> float:
        """The time the longest track covers [s]."""
        return self.dt * (self.s.shape[1] - 1)

    def ends(self) -> np.ndarray:
        """Per track, the time of its last sample [s]."""
        return self.dt * (np.isfinite(self.s).sum(axis=1) - 1)

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(s, e_y, v, on) of every track at time ``t`` [s]; ``on`` is False where the
        track has ended by ``t`` (its values are then NaN). Between samples s is the cubic
        Hermite curve through the positions with the recorded speeds as its slopes, e_y
        the one with central differences as slopes (smooth, so that a replayed lane
        change has a continuous heading), and v is linear."""
        k = t / self.dt
        i = int(np.floor(k + 1e-9))
        w = min(max(k - i, 0.0), 1.0)
        n = self.s.shape[1]
        if i >= n - 1 or w == 0.0:
            i = min(i, n - 1)
            return (self.s[:, i].copy(), self.e_y[:, i].copy(), self.v[:, i].copy(),
                    np.isfinite(self.s[:, i]))
        j = i + 1
        h00, h10 = 2 * w**3 - 3 * w**2 + 1, w**3 - 2 * w**2 + w
        h01, h11 = -2 * w**3 + 3 * w**2, w**3 - w**2
        s = (h00 * self.s[:, i] + h10 * self.dt * self.v[:, i] + h01 * self.s[:, j]
             + h11 * self.dt * self.v[:, j])
        y = self.e_y
        y_prev = y[:, i - 1] if i > 0 else y[:, i]
        y_next = y[:, j + 1] if j + 1 < n else y[:, j]
        # a missing neighbour (a track's ends) makes that slope one-sided
        y_prev = np.where(np.isfinite(y_prev), y_prev, y[:, i])
        y_next = np.where(np.isfinite(y_next), y_next, y[:, j])
        m_i = 0.5 * (y[:, j] - y_prev) if i > 0 else y[:, j] - y[:, i]
        m_j = 0.5 * (y_next - y[:, i])
        e_y = h00 * y[:, i] + h10 * m_i + h01 * y[:, j] + h11 * m_j
        v = self.v[:, i] * (1.0 - w) + self.v[:, j] * w
        return s, e_y, v, np.isfinite(s)

    def to_dict(self) -> dict:
        def rows(a):
            return [[None if not np.isfinite(x) else round(float(x), DECIMALS) for x in r]
                    for r in a]
        return {"dt": self.dt, "ids": list(self.ids), "s": rows(self.s),
                "e_y": rows(self.e_y), "v": rows(self.v)}

    @classmethod
    def from_dict(cls, d: dict) -> RecordedTracks:
        try:
            def arr(key):
                return np.array([[np.nan if x is None else float(x) for x in r]
                                 for r in d[key]], float).reshape(len(d["ids"]), -1)
            return cls(dt=float(d["dt"]), ids=tuple(int(i) for i in d["ids"]),
                       s=arr("s"), e_y=arr("e_y"), v=arr("v"))
        except KeyError as exc:
            raise SceneError(f"recorded: missing field {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise SceneError(f"recorded: bad value ({exc})") from None


def lane_centres(traj: Trajectories) -> dict[int, float]:
    """The median Local_X of each lane over the file [m] (empty without a usable Local_X:
    absent, or one value everywhere)."""
    t = traj.table
    x = t["x"].to_numpy()
    ok = np.isfinite(x)
    if not ok.any() or np.ptp(x[ok]) == 0:
        return {}
    lanes = t["lane"].to_numpy()[ok]
    return {int(lane): float(np.median(x[ok][lanes == lane])) for lane in np.unique(lanes)}


def recorded_tracks(traj: Trajectories, scene, duration: float, lane_width: float,
                    centres: dict[int, float] | None = None) -> RecordedTracks:
    """The tracks of ``scene``'s NPCs in ``traj`` over ``duration`` [s] from its frame.

    ``lane_width`` [m] is the run's road's; ``centres`` (:func:`lane_centres`) may be
    passed to compute them once for many scenes.

    Raises:
        DataError: the scene is not from this data (no frame or lanes, or an NPC is not
            in the data at the scene's frame).
    """
    if scene.frame is None or not scene.lanes:
        raise DataError(f"scene {scene.id} is not from NGSIM data: it has no recorded tracks")
    ol, tl = int(scene.lanes["original"]), int(scene.lanes["target"])
    centres = lane_centres(traj) if centres is None else centres
    t = traj.table
    npcs = [v for v in scene.vehicles if v.role == "npc"]
    n_frames = int(round(duration / FRAME_S)) + 1
    n_samples = (n_frames - 1) // SAMPLE_FRAMES + 1
    s = np.full((len(npcs), n_samples), np.nan)
    e_y, v = s.copy(), s.copy()
    data_width = abs(centres[tl] - centres[ol]) if ol in centres and tl in centres else None
    frame_col = t["frame"].to_numpy()
    # half a smoothing window beyond the end, so that the last samples are smoothed
    # over the data as the others are
    beyond = SMOOTH_FRAMES // 2
    window = (frame_col >= scene.frame) & (frame_col < scene.frame + n_frames + beyond)
    sub = t[window]
    by_vehicle = {int(k): g for k, g in sub.groupby("vehicle", sort=False)}
    for r, spec in enumerate(npcs):
        g = by_vehicle.get(int(spec.id))
        if g is None or int(g["frame"].min()) != scene.frame:
            raise DataError(f"scene {scene.id}: vehicle {spec.id} is not in the data at "
                            f"frame {scene.frame}")
        g = g.sort_values("frame")
        frames = g["frame"].to_numpy() - scene.frame
        # the track as far as it has no missing frame
        run = int(np.argmax(np.diff(frames) != 1)) + 1 if np.any(np.diff(frames) != 1) \
            else frames.size
        lanes = g["lane"].to_numpy()[:run]
        lateral = _lateral(g["x"].to_numpy()[:run], lanes, ol, centres, data_width,
                           lane_width)
        run = min(run, n_frames)
        frames = frames[:run]
        k = frames[::SAMPLE_FRAMES] // SAMPLE_FRAMES
        s[r, k] = g["s"].to_numpy()[:run][::SAMPLE_FRAMES]
        e_y[r, k] = lateral[:run][::SAMPLE_FRAMES]
        v[r, k] = g["v"].to_numpy()[:run][::SAMPLE_FRAMES]
    # The scene's own start (its vehicles' s, v rounded in the scene file, e_y at the lane
    # centre) is the first sample, so that a replay starts where the run does.
    home = {"OL": 0.0, "TL": scene.target_side * lane_width}
    for r, spec in enumerate(npcs):
        s[r, 0], v[r, 0], e_y[r, 0] = spec.s, spec.v, home[spec.lane]
    return RecordedTracks(dt=FRAME_S * SAMPLE_FRAMES, ids=tuple(int(p.id) for p in npcs),
                          s=np.round(s, DECIMALS), e_y=np.round(e_y, DECIMALS),
                          v=np.round(v, DECIMALS))


def _lateral(x: np.ndarray, lanes: np.ndarray, ol: int, centres: dict[int, float],
             data_width: float | None, lane_width: float) -> np.ndarray:
    """e_y in the run's road [m] of one vehicle's frames (module docstring)."""
    # lane ids grow to the right; e_y grows to the left
    by_lane = -(lanes.astype(float) - ol) * lane_width
    if data_width is None or not data_width > 0 or not np.all(np.isfinite(x)):
        return _reconstructed(by_lane)
    pad = SMOOTH_FRAMES // 2
    padded = np.concatenate((np.full(pad, x[0]), x, np.full(pad, x[-1])))
    smooth = np.convolve(padded, np.ones(SMOOTH_FRAMES) / SMOOTH_FRAMES, mode="valid")
    e_y = -(smooth - centres[ol]) * lane_width / data_width
    # The first frames start at the lane centre the scene puts the vehicle at (blended in
    # over the smoothing window), so that the replay does not jump at its start.
    start = by_lane[0] - e_y[0]
    ramp = np.clip(1.0 - np.arange(x.size) / SMOOTH_FRAMES, 0.0, 1.0)
    return e_y + start * ramp


def _reconstructed(by_lane: np.ndarray) -> np.ndarray:
    """e_y per frame from the lane centres alone: each change of lane a quintic path of
    :data:`LC_RECONSTRUCTED_S` whose middle is the frame the lane changes (module
    docstring)."""
    t = np.arange(by_lane.size) * FRAME_S
    out = np.full(by_lane.size, by_lane[0])
    for k in np.flatnonzero(np.diff(by_lane)) + 1:
        tau = np.clip((t - (t[k] - 0.5 * LC_RECONSTRUCTED_S)) / LC_RECONSTRUCTED_S, 0.0, 1.0)
        out += (by_lane[k] - by_lane[k - 1]) * quintic(tau)[0]
    # A change under way at the start begins at the scene's lane centre (blended in).
    ramp = np.clip(1.0 - np.arange(by_lane.size) / SMOOTH_FRAMES, 0.0, 1.0)
    return out + (by_lane[0] - out[0]) * ramp


def require_tracks(scene: Scene, npc: str) -> RecordedTracks | None:
    """``scene``'s recorded tracks (None if it has none), or a ConfigError if it has none
    and ``traffic.npc`` = ``npc`` needs them (every mode but ``model`` replays them)."""
    if npc != "model" and scene.recorded is None:
        raise ConfigError(f"--npc {npc} replays the recorded tracks of an NGSIM scene; scene "
                          f"{scene.id} has none (write scenes with their tracks: `platoonlc "
                          f"scenes --source ngsim --recorded`)")
    return scene.recorded
