"""A scene: every vehicle's initial state, roles and lanes, as a JSON object.

Format (SI units, ``s`` is the vehicle centre along the OL centre line)::

    {"id": "builtin-dense", "source": "builtin", "frame": null,
     "lanes": {"original": 2, "target": 1}, "v_des": 17.0, "target_side": 1,
     "vehicles": [{"id": 12, "role": "cav", "cav_index": 1, "lane": "OL",
                   "s": 100.0, "v": 14.0, "length": 4.47, "width": 2.0}, ...]}

A vehicle may also give ``l_f`` and ``l_r``, the distances from its centre to the front and
rear axle [m]; without them both are half its length (the paper's car: l_f = l_r = 2.235 m,
4.47 m long). :meth:`VehicleSpec.axles` is the one place that reads them: the simulator
moves every vehicle, and each CAV's planner plans it, with these axle distances.

``target_side`` says where the Target Lane is: +1 left of the OL (e_y > 0, the default),
-1 right. A scene's run uses the configured road with this side (:meth:`Scene.road`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from platoonlc.errors import SceneError
from platoonlc.fileio import read_utf8
from platoonlc.models.road import Road
from platoonlc.models.vehicle import VehicleParams
from platoonlc.scenarios.recorded import RecordedTracks

#: (length, width) [m] of the paper's car (Table 2: l_f = l_r = 2.235 m, w = 2 m): the body
#: every scene source gives its CAVs ("3 CAVs with identical lengths", Section 5).
CAV_BODY = (VehicleParams().length, VehicleParams().width)
#: Platoon sizes a scene may hold (a facilitator and its followers; the scene sources and
#: ``coordination.n_cavs`` keep the same bounds).
MIN_CAVS, MAX_CAVS = 2, 6
#: The largest body accepted [m]: a US tractor-trailer is about 22 m long and at most 2.6 m
#: wide (23 CFR 658); anything beyond is a damaged or foreign file.
MAX_LENGTH, MAX_WIDTH = 30.0, 3.0
#: The speeds accepted [m/s]: a desired speed below walking pace makes no traffic, and
#: 70 m/s (252 km/h) is beyond any road's.
MIN_V_DES, MAX_SPEED = 1.0, 70.0


@dataclass(frozen=True)
class VehicleSpec:
    """One vehicle of a scene.

    Attributes:
        id: vehicle id (the data set's id for NGSIM scenes).
        role: ``cav`` or ``npc``.
        cav_index: 1..n for CAVs (1 = front-most, the facilitator), None for NPCs.
        lane: ``OL`` or ``TL``.
        s: centre position along the road [m].
        v: initial speed [m/s].
        length: body length [m].
        width: body width [m].
        l_f, l_r: centre to front / rear axle [m]; None: half the length each.
    """

    id: int
    role: str
    cav_index: int | None
    lane: str
    s: float
    v: float
    length: float
    width: float
    l_f: float | None = None
    l_r: float | None = None

    @property
    def axles(self) -> tuple[float, float]:
        """(l_f, l_r) [m]: as given, else half the body length each."""
        half = 0.5 * self.length
        return (half if self.l_f is None else self.l_f, half if self.l_r is None else self.l_r)

    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("l_f", "l_r"):
            if d[k] is None:
                del d[k]
        return d


@dataclass(frozen=True)
class Scene:
    """The initial condition of one run.

    Attributes:
        id: scene id.
        source: where it came from (``builtin``, ``synthetic``, ``ngsim:<file>``).
        v_des: desired speed of every vehicle [m/s] (the scene's maximum speed).
        vehicles: all vehicles.
        frame: data-set frame the scene was taken from (None if not from data).
        lanes: data-set lane ids {"original": .., "target": ..} (None if not from data).
        draws: draws the scene rule took to find this scene (None if not drawn).
        target_side: +1 if the Target Lane is left of the OL, -1 if right.
        recorded: what the NPCs did next in the data
            (:class:`~platoonlc.scenarios.recorded.RecordedTracks`), for ``--npc replay``;
            None unless asked for.
    """

    id: str
    source: str
    v_des: float
    vehicles: tuple[VehicleSpec, ...]
    frame: int | None = None
    lanes: dict | None = field(default=None, hash=False)
    draws: int | None = None
    target_side: int = 1
    recorded: RecordedTracks | None = field(default=None, hash=False, compare=False,
                                            repr=False)

    def __post_init__(self) -> None:
        validate_scene(self)
        if self.recorded is not None:
            npcs = {v.id for v in self.vehicles if v.role == "npc"}
            if set(self.recorded.ids) != npcs or len(self.recorded.ids) != len(npcs):
                raise SceneError(f"scene {self.id}: recorded.ids must be its NPCs' ids")

    def road(self, base: Road) -> Road:
        """The road of this scene's run: ``base`` with the scene's target side."""
        return base if base.target_side == self.target_side else replace(
            base, target_side=self.target_side)

    @property
    def cavs(self) -> list[VehicleSpec]:
        """CAVs ordered by cav_index (front-most first)."""
        return sorted((v for v in self.vehicles if v.role == "cav"),
                      key=lambda v: v.cav_index or 0)

    def to_dict(self) -> dict:
        return {"id": self.id, "source": self.source, "frame": self.frame,
                "lanes": self.lanes, "v_des": self.v_des, "draws": self.draws,
                "target_side": self.target_side,
                "vehicles": [v.to_dict() for v in self.vehicles],
                **({"recorded": self.recorded.to_dict()} if self.recorded is not None
                   else {})}

    def with_recorded(self, recorded: RecordedTracks | None) -> Scene:
        """This scene with these recorded tracks."""
        return replace(self, recorded=recorded)

    @classmethod
    def from_dict(cls, d: dict, where: str = "scene") -> Scene:
        try:
            vehicles = tuple(
                VehicleSpec(id=_integer(v["id"], "vehicle id"), role=str(v["role"]),
                            cav_index=None if v.get("cav_index") is None
                            else _integer(v["cav_index"], f"vehicles[{i}].cav_index"),
                            lane=str(v["lane"]), s=_number(v["s"], f"vehicles[{i}].s"),
                            v=_number(v["v"], f"vehicles[{i}].v"),
                            length=_number(v["length"], f"vehicles[{i}].length"),
                            width=_number(v["width"], f"vehicles[{i}].width"),
                            l_f=None if v.get("l_f") is None
                            else _number(v["l_f"], f"vehicles[{i}].l_f"),
                            l_r=None if v.get("l_r") is None
                            else _number(v["l_r"], f"vehicles[{i}].l_r"))
                for i, v in enumerate(_list(d["vehicles"], "vehicles")))
            fields: dict[str, Any] = dict(
                v_des=_number(d["v_des"], "v_des"),
                frame=None if d.get("frame") is None else _integer(d["frame"], "frame"),
                draws=None if d.get("draws") is None else _integer(d["draws"], "draws"),
                target_side=_integer(d.get("target_side", 1), "target_side"),
                recorded=None if d.get("recorded") is None
                else RecordedTracks.from_dict(d["recorded"]))
            sid = str(d["id"])
        except KeyError as exc:
            raise SceneError(f"{where}: missing field {exc.args[0]!r}") from None
        except SceneError as exc:
            raise SceneError(f"{where}: {exc}") from None
        except (TypeError, ValueError) as exc:
            raise SceneError(f"{where}: bad value ({exc})") from None
        return cls(id=sid, source=str(d.get("source", "unknown")), vehicles=vehicles,
                   lanes=d.get("lanes"), **fields)


def as_vehicle(spec: VehicleSpec, length: float, width: float) -> VehicleSpec:
    """``spec`` with the body (and axles: half the length each) of another vehicle, centred
    where ``spec`` is: how the scene sources make a CAV the paper's car."""
    return replace(spec, length=length, width=width, l_f=None, l_r=None)


def _integer(value, what: str) -> int:
    """``value`` as an int if it is one (7 or 7.0, not 7.9, "7" or true)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or (
            isinstance(value, float) and not value.is_integer()):
        raise SceneError(f"{what} must be an integer, got {value!r}")
    return int(value)


def _number(value, what: str) -> float:
    """``value`` as a float if it is a JSON number (not a string or true)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(f"{what} must be a number, got {value!r}")
    return float(value)


def _list(value, what: str) -> list:
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise SceneError(f"{what} must be a list of objects")
    return value


def validate_scene(scene: Scene) -> None:
    """Raise :class:`SceneError` unless the scene is usable."""
    if not (math.isfinite(scene.v_des) and MIN_V_DES <= scene.v_des <= MAX_SPEED):
        raise SceneError(f"scene {scene.id}: v_des must be in {MIN_V_DES:g}..{MAX_SPEED:g} "
                         f"m/s, got {scene.v_des!r}")
    for name, value in (("frame", scene.frame), ("draws", scene.draws)):
        if value is not None and value < 0:
            raise SceneError(f"scene {scene.id}: {name} must be >= 0, got {value!r}")
    if scene.target_side not in (-1, 1):
        raise SceneError(f"scene {scene.id}: target_side must be 1 (left) or -1 (right), "
                         f"got {scene.target_side!r}")
    ids = [v.id for v in scene.vehicles]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise SceneError(f"scene {scene.id}: vehicle ids repeat: {dup}")
    cav_idx = []
    for v in scene.vehicles:
        if v.role not in ("cav", "npc"):
            raise SceneError(f"scene {scene.id}: vehicle {v.id} has role {v.role!r}")
        if v.lane not in ("OL", "TL"):
            raise SceneError(f"scene {scene.id}: vehicle {v.id} has lane {v.lane!r}")
        if not (0 < v.length <= MAX_LENGTH and 0 < v.width <= MAX_WIDTH):
            raise SceneError(f"scene {scene.id}: vehicle {v.id} is {v.length:g} m long and "
                             f"{v.width:g} m wide (a body is 0..{MAX_LENGTH:g} m long and "
                             f"0..{MAX_WIDTH:g} m wide)")
        l_f, l_r = v.axles
        if not (l_f > 0 and l_r > 0 and l_f + l_r <= v.length):
            raise SceneError(f"scene {scene.id}: vehicle {v.id} needs axle distances l_f, l_r "
                             f"> 0 with l_f + l_r <= its length, got {l_f!r}, {l_r!r}")
        if not (math.isfinite(v.s) and math.isfinite(v.v) and 0 <= v.v <= MAX_SPEED):
            raise SceneError(f"scene {scene.id}: vehicle {v.id} has bad s or v (s finite, "
                             f"v in 0..{MAX_SPEED:g} m/s; got {v.s!r}, {v.v!r})")
        if v.role == "cav":
            if v.lane != "OL":
                raise SceneError(f"scene {scene.id}: CAV {v.id} must start in the OL")
            cav_idx.append(v.cav_index or 0)
    if not cav_idx:
        raise SceneError(f"scene {scene.id}: no CAVs")
    if not MIN_CAVS <= len(cav_idx) <= MAX_CAVS:
        raise SceneError(f"scene {scene.id}: {len(cav_idx)} CAVs; a platoon has "
                         f"{MIN_CAVS}..{MAX_CAVS}")
    if sorted(cav_idx) != list(range(1, len(cav_idx) + 1)):
        raise SceneError(f"scene {scene.id}: cav_index must be 1..n, got {sorted(cav_idx)}")
    for lane in ("OL", "TL"):
        vs = sorted((v for v in scene.vehicles if v.lane == lane), key=lambda v: v.s)
        for a, b in zip(vs, vs[1:], strict=False):
            if b.s - a.s < 0.5 * (a.length + b.length):
                raise SceneError(
                    f"scene {scene.id}: vehicles {a.id} and {b.id} overlap in the {lane}")
    cavs = sorted((v for v in scene.vehicles if v.role == "cav"),
                  key=lambda v: v.cav_index or 0)
    if any(a.s <= b.s for a, b in zip(cavs, cavs[1:], strict=False)):
        raise SceneError(f"scene {scene.id}: cav_index must increase from front to back")


def _line_id(line: str) -> str | None:
    """The ``id`` of the scene on one line of a .jsonl file (None if it has none)."""
    try:
        data = json.loads(line)
    except (json.JSONDecodeError, RecursionError):
        return None
    return str(data.get("id")) if isinstance(data, dict) else None


def load_scenes(path: Path) -> list[Scene]:
    """Every scene of a JSON-lines file (as ``platoonlc scenes`` writes), in file order."""
    p = Path(path)
    _, lines = _read_lines(p)
    if not lines:
        raise SceneError(f"scene file {p} holds no scene")
    scenes = [_parse(raw, f"{p}:{i}") for i, raw in enumerate(lines)]
    ids = [sc.id for sc in scenes]
    if len(set(ids)) < len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise SceneError(f"scene file {p}: scene ids repeat ({', '.join(dup[:3])})")
    return scenes


def _read_lines(p: Path) -> tuple[str, list[str]]:
    """The text of the scene file ``p`` and its non-blank lines."""
    text = read_utf8(p, SceneError, "scene file")
    return text, [ln for ln in text.splitlines() if ln.strip()]


def _parse(raw: str, where: str) -> Scene:
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise SceneError(f"{where}: not valid JSON ({exc.msg} at column {exc.colno})") from None
    except RecursionError:
        raise SceneError(f"{where}: JSON nested too deeply to be a scene") from None
    if not isinstance(data, dict):
        raise SceneError(f"{where}: a scene must be a JSON object")
    return Scene.from_dict(data, where)


def load_scene(spec: str) -> Scene:
    """Load ``FILE.jsonl:INDEX`` (0-based line), ``FILE.jsonl:SCENE_ID`` (the scene of that
    id, as ``benchmark`` names its runs), ``FILE.json`` (or a one-scene ``.jsonl``), or a
    CommonRoad scenario ``FILE.xml`` (:mod:`platoonlc.scenarios.commonroad`) into a
    :class:`Scene`."""
    if spec.lower().endswith(".xml"):
        from platoonlc.scenarios.commonroad import load_commonroad_scene

        if not Path(spec).is_file():
            raise SceneError(f"{spec}: no such file")
        return load_commonroad_scene(Path(spec))
    head, sep, last = spec.rpartition(":")
    if sep and not Path(spec).exists() and Path(head).is_file():
        path, key = head, last
    else:
        path, key = spec, ""
    p = Path(path)
    text, lines = _read_lines(p)
    if key.isascii() and key.isdigit():
        i = int(key)
        if i >= len(lines):
            raise SceneError(f"{p} has {len(lines)} scenes, no index {i}")
        raw, where = lines[i], f"{p}:{i}"
    elif key:
        found = [ln for ln in lines if _line_id(ln) == key]
        if not found:
            raise SceneError(f"{p} has no scene with id {key!r}")
        raw, where = found[0], f"{p}:{key}"
    elif len(lines) > 1 and (p.suffix == ".jsonl" or _line_id(lines[0]) is not None):
        raise SceneError(f"{p} holds {len(lines)} scenes: name one, {p}:INDEX (0-based) "
                         f"or {p}:SCENE_ID")
    else:
        raw, where = text, str(p)
    return _parse(raw, where)
