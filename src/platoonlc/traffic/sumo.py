"""SUMO's drivers around the platoon (``traffic.model = "sumo"``), through libsumo.

The scene becomes a SUMO network and a route file: an edge of the scene's two lanes and
lane width (an arc where the road has a curvature), long enough for every vehicle to stay
on it for the run, built from plain XML by ``netconvert``; every vehicle a SUMO vehicle of
its own type (its length and width, and the EIDM parameters its driver was drawn with,
:func:`~platoonlc.traffic.human.draw_drivers`, so that SUMO's drivers differ as the
native ones do), inserted where the scene puts it with ``insertionChecks="none"`` (SUMO
refuses most of a dense scene otherwise). SUMO gives every lane of an edge one length,
here the OL's arc, and measures speeds along it; off the OL's radius the project reads a
speed as the motion it is, (1 - kappa e_y) times SUMO's, and hands SUMO a speed divided by
it. SUMO moves the NPCs with the car-following model ``traffic.sumo_car_following``
(SUMO's EIDM, IDM or Krauss) and the lane-change model ``traffic.sumo_lane_change``:
LC2013, whose changes take ``traffic.sumo_lc_duration`` seconds of continuous lateral
motion, or SL2015 with sublanes of ``traffic.sumo_lateral_resolution``, whose changes move
at a driver's lateral speed.

Each step (:meth:`SumoTraffic.decide`) the CAVs' motion goes to SUMO, SUMO advances one
step, and every NPC is read back through a subscription; the simulator integrates the CAVs
as always and :meth:`SumoTraffic.settle` writes the NPCs' new states. The project still
checks collisions and computes every metric; SUMO's own collision count is in the report
beside it. How a CAV reaches SUMO, and what SUMO's drivers see of it:

* LC2013: placed each step (``moveToXY`` at the front bumper, ``setSpeed`` with speed mode
  0, SUMO's own lane changes off). It is in the lane SUMO maps its front bumper to; a CAV
  halfway between lanes is not seen from the other lane (LC2013 has no sublanes).
* SL2015: driven (:meth:`SumoTraffic._drive_cavs`): a speed that takes it to where the CAV
  will be, and ``changeSublane`` for its lateral motion, so that SUMO keeps it in every
  lane its body covers and a driver brakes for it once their bodies overlap sideways,
  before its centre crosses the line (a vehicle placed by ``moveToXY`` is seen in one lane
  only, eclipse-sumo/sumo#11877).

libsumo runs one simulation per process: a run opens it and :meth:`SumoTraffic.close`
ends it (the benchmark's workers run one scene after another).
"""

from __future__ import annotations

import contextlib
import io
import math
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from platoonlc.errors import ConfigError
from platoonlc.models import geometry
from platoonlc.traffic.human import Drivers
from platoonlc.traffic.model import TrafficModel, TrafficScene, lane_change_report

#: The edge's id in the generated network.
EDGE = "road"
#: Road before the rearmost vehicle and beyond the distance the fastest could drive [m].
ROAD_MARGIN = 200.0
#: The largest distance between the points of a curved edge's shape [m] (a chord of 2 m
#: is 1 mm off an arc of 500 m).
SHAPE_SPACING = 2.0
#: The network's speed limit over the scene's desired speed [-] (the drivers' own v0 cap
#: them).
SPEED_LIMIT_FACTOR = 1.5
#: Under SL2015, a CAV's largest lateral speed [m/s] and acceleration [m/s^2] in SUMO:
#: far above a car's, so that SUMO follows the CAV's own sideways motion within a step
#: and never limits it.
CAV_LAT_SPEED = 20.0
CAV_LAT_ACCEL = 400.0
#: A CAV's maxSpeed in SUMO over the road's speed limit [-]: SUMO never caps the speed the
#: project hands it.
CAV_SPEED_FACTOR = 2.0
#: Added to a vehicle's maxSpeed above the speed it starts at [m/s] (the route file's
#: four decimals).
SPEED_ROUNDING = 1e-3
#: Under SL2015, the share of a CAV's arc-length error between SUMO and the project that
#: its SUMO speed takes out in one step [-]: all of it would pass SUMO's centimetre
#: rounding on a curved edge's polygon into its speed as a jitter of tenths of a m/s.
CAV_POS_GAIN = 0.25


def _sumo():
    """The libsumo module and SUMO's home, or a ConfigError naming the extra."""
    try:
        # libsumo prints a warning on standard output when pyarrow's version is not the
        # one its own Parquet output was built against; that output is not used here, and
        # standard output is the user's.
        with contextlib.redirect_stdout(io.StringIO()):
            import libsumo
        import sumo
    except ImportError as e:
        raise ConfigError("traffic.model = 'sumo' needs SUMO: pip install "
                          "'platoonlc[sumo]' (eclipse-sumo and libsumo from PyPI)") from e
    return libsumo, Path(sumo.SUMO_HOME)


def _vtype(vid: str, length: float, width: float, cf: str, d: dict, max_brake: float,
           max_speed: float, speed_factor: float, is_cav: bool, lc_model: str) -> str:
    """A vType element: the body, its maxSpeed [m/s] and speed factor [-]
    (:meth:`SumoTraffic._speeds`), and for an NPC its driver's parameters. Under SL2015 a
    CAV may move sideways as fast as its planner does (:data:`CAV_LAT_SPEED`,
    :data:`CAV_LAT_ACCEL`)."""
    attrs = {"id": vid, "length": f"{length:.4f}", "width": f"{width:.4f}",
             "maxSpeed": f"{max_speed:.4f}", "speedFactor": f"{speed_factor:.6f}",
             "carFollowModel": cf,
             "accel": f"{d['a']:.4f}", "decel": f"{d['b']:.4f}",
             "emergencyDecel": f"{max_brake:.4f}", "apparentDecel": f"{d['b']:.4f}",
             "minGap": f"{d['s0']:.4f}", "tau": f"{max(d['T'], 0.05):.4f}",
             "laneChangeModel": lc_model}
    if cf in ("IDM", "EIDM"):
        attrs["delta"] = f"{d['delta']:.4f}"
        attrs["sigma"] = "0"
    if is_cav:
        attrs["sigma"] = "0"
        if lc_model == "SL2015":
            attrs["maxSpeedLat"] = f"{CAV_LAT_SPEED:.1f}"
            attrs["lcAccelLat"] = f"{CAV_LAT_ACCEL:.1f}"
    return "<vType " + " ".join(f'{k}="{v}"' for k, v in attrs.items()) + "/>"


@dataclass(frozen=True)
class SumoRoad:
    """The road as a SUMO edge: the OL's centre line starts at SUMO's (0, 0) heading +x,
    the project's s = 0 lies ``x0`` along it, and it turns at the constant ``kappa``.

    Attributes:
        lanes: the lanes' centres [m] (e_y, left positive); lane_width [m].
        kappa: curvature [1/m]; x0: SUMO's arc length of s = 0 [m]; length: the edge's
            arc length [m]; speed: its speed limit [m/s].
    """

    lanes: tuple[float, ...]
    lane_width: float
    kappa: float
    x0: float
    length: float
    speed: float

    def __post_init__(self) -> None:
        if abs(self.kappa) * self.length >= math.pi:
            raise ConfigError(f"SUMO: a road of curvature {self.kappa} 1/m turns by more than "
                              f"half a circle over its {self.length:.0f} m")

    def index(self, e_y: float) -> int:
        """SUMO's index of the lane centred nearest ``e_y`` (lane 0 is the rightmost)."""
        right_to_left = sorted(self.lanes)
        return int(np.argmin(np.abs(np.asarray(right_to_left) - e_y)))

    def centre(self, index: int) -> float:
        """The e_y [m] of the centre of SUMO's lane ``index``."""
        return float(sorted(self.lanes)[index])

    def xy(self, s: float, e_y: float) -> tuple[tuple[float, float], float]:
        """(SUMO x, y [m]) of the point at the project's arc length ``s`` [m] and offset
        ``e_y`` [m], and the road's heading there [rad]."""
        s = s + self.x0
        k = self.kappa
        if k == 0.0:
            return (s, e_y), 0.0
        radius = 1.0 / k
        theta = s * k
        return ((radius - e_y) * math.sin(theta), radius - (radius - e_y) * math.cos(theta)), \
            theta

    def frenet(self, x: float, y: float) -> tuple[float, float, float]:
        """The inverse of :meth:`xy`: (s [m], e_y [m], the road's heading [rad])."""
        k = self.kappa
        if k == 0.0:
            return x - self.x0, y, 0.0
        radius = 1.0 / k
        dx, dy = x, y - radius  # from the centre of the arc
        r = math.copysign(math.hypot(dx, dy), radius)
        theta = math.atan2(dx / r, -dy / r)
        return theta * radius - self.x0, radius - r, theta

    def bumper(self, s: float, e_y: float, e_psi: float,
               half: float) -> tuple[float, float, float]:
        """SUMO's pose of a vehicle whose centre is at (``s``, ``e_y``) [m], heading
        ``e_psi`` [rad] off the road, ``half`` [m] its half length: its front bumper's
        (x, y) [m] and SUMO's angle [deg, clockwise from north]."""
        (x, y), theta = self.xy(s, e_y)
        h = theta + e_psi
        return x + half * math.cos(h), y + half * math.sin(h), 90.0 - math.degrees(h)

    def pose(self, x: float, y: float, angle: float,
             half: float) -> tuple[float, float, float]:
        """The inverse of :meth:`bumper`: (s [m], e_y [m], e_psi [rad]) of the centre."""
        h = math.radians(90.0 - angle)
        s, e_y, theta = self.frenet(x - half * math.cos(h), y - half * math.sin(h))
        return s, e_y, math.remainder(h - theta, math.tau)

    def write_network(self, path: Path, netconvert: Path) -> Path:
        """The network ``path`` (``.net.xml``) by netconvert from plain XML written beside
        it: one edge ``road``, its line the left border of the leftmost lane (SUMO spreads
        the lanes to its right), a point every :data:`SHAPE_SPACING` at most, its length the
        OL's arc."""
        left = max(self.lanes) + 0.5 * self.lane_width
        n = max(int(math.ceil(self.length / SHAPE_SPACING)), 1)
        pts = [self.xy(self.length * i / n - self.x0, left)[0] for i in range(n + 1)]
        stem = path.name.removesuffix(".net.xml")
        nod, edg = path.with_name(f"{stem}.nod.xml"), path.with_name(f"{stem}.edg.xml")
        (xa, ya), (xb, yb) = pts[0], pts[-1]
        nod.write_text(f'<nodes><node id="a" x="{xa:.3f}" y="{ya:.3f}"/>'
                       f'<node id="b" x="{xb:.3f}" y="{yb:.3f}"/></nodes>\n')
        shape = " ".join(f"{x:.3f},{y:.3f}" for x, y in pts)
        edg.write_text(f'<edges><edge id="{EDGE}" from="a" to="b" numLanes="{len(self.lanes)}" '
                       f'speed="{self.speed:.3f}" width="{self.lane_width:.4f}" '
                       f'length="{self.length:.3f}" shape="{shape}"/></edges>\n')
        out = subprocess.run([str(netconvert), "--node-files", str(nod), "--edge-files",
                              str(edg), "-o", str(path), "--no-turnarounds", "true",
                              "--no-warnings", "true", "--offset.disable-normalization", "true"],
                             capture_output=True, text=True, timeout=60)
        if out.returncode != 0:
            raise ConfigError(f"netconvert failed: {out.stderr.strip().splitlines()[-1:]}")
        return path


class SumoTraffic(TrafficModel):
    """The NPCs of a run driven by SUMO (module docstring).

    Args:
        scene: the run's vehicles.
        s, v: every vehicle's initial arc length [m] and speed [m/s].
        drivers: each NPC's EIDM parameters (its vType).
        dt: the step [s]; duration: the run's length [s] (for the road's length).
        seed: SUMO's random seed.
        car_following: SUMO's car-following model (``traffic.sumo_car_following``,
            checked there).
        lc_duration: the length of a lane change's lateral motion [s].
        npc_max_brake: every NPC's emergency deceleration [m/s^2].
        curvature: the road's [1/m] (constant: the edge is an arc of the OL's radius).
    """

    def __init__(self, scene: TrafficScene, s: np.ndarray, v: np.ndarray, drivers: Drivers,
                 dt: float, duration: float, seed: int, car_following: str,
                 lc_duration: float, npc_max_brake: float, curvature: float = 0.0,
                 lane_change: str = "LC2013", lateral_resolution: float = 0.8):
        self.ls, home = _sumo()
        self.sublanes = lane_change == "SL2015"
        self.lc_model, self.lateral_resolution = lane_change, lateral_resolution
        self.sc, self.dt = scene, dt
        n = scene.is_cav.size
        self.ids = [f"v{r}" for r in range(n)]
        self.cav_rows = np.flatnonzero(scene.is_cav)
        self.npc_rows = np.flatnonzero(~scene.is_cav)
        x0 = ROAD_MARGIN - float(np.min(s - 0.5 * scene.length))
        length = (x0 + float(np.max(s)) + duration * SPEED_LIMIT_FACTOR
                  * max(float(np.max(v)), scene.v_des) + ROAD_MARGIN)
        self.road = SumoRoad(tuple(scene.lanes), scene.lane_width, float(curvature), x0, length,
                             SPEED_LIMIT_FACTOR * scene.v_des)
        self.dir = Path(tempfile.mkdtemp(prefix="platoonlc-sumo-"))
        try:
            self._build(home, s, v, drivers, car_following, npc_max_brake)
            self._start(seed, lc_duration)
        except BaseException:
            shutil.rmtree(self.dir, ignore_errors=True)
            raise
        self.lane = np.array([self.road.index(h) for h in scene.home])
        self.changes: list[dict] = []
        self.sumo_collisions: set[tuple[str, str]] = set()
        self._next: tuple | None = None
        self.closed = False

    # -- set-up -----------------------------------------------------------------------

    def _build(self, home: Path, s, v, drivers: Drivers, cf: str, max_brake: float) -> None:
        sc = self.sc
        self.road.write_network(self.dir / "road.net.xml", home / "bin" / "netconvert")
        types, vehicles = [], []
        #: each NPC's speed factor: set again once it is inserted, since SUMO raises the
        #: factor of a vehicle that starts faster
        self._speed_factor = {}
        for r in range(sc.is_cav.size):
            d = {k: float(getattr(drivers, k)[r]) for k in ("a", "b", "s0", "T")}
            d["delta"] = drivers.delta
            # departSpeed: in SUMO's units along the lane (the OL's arc; docstring).
            speed = max(v[r], 0.0) / (1 - self.road.kappa * sc.home[r])
            top, factor = self._speeds(float(drivers.v0[r]), speed + SPEED_ROUNDING,
                                       bool(sc.is_cav[r]))
            if not sc.is_cav[r]:
                self._speed_factor[self.ids[r]] = factor
            types.append(_vtype(f"t{r}", sc.length[r], sc.width[r], cf, d, max_brake, top,
                                factor, bool(sc.is_cav[r]), self.lc_model))
            # departPos: the front bumper's distance along its own lane's arc.
            front = ((self.road.x0 + s[r]) * (1 - self.road.kappa * sc.home[r])
                     + 0.5 * sc.length[r])
            lane = self.road.index(sc.home[r])
            vehicles.append(f'<vehicle id="{self.ids[r]}" type="t{r}" route="r" depart="0" '
                            f'departPos="{front:.4f}" departLane="{lane}" '
                            f'departSpeed="{speed:.4f}" insertionChecks="none"/>')
        (self.dir / "scene.rou.xml").write_text(
            "<routes>\n" + "\n".join(types) + f'\n<route id="r" edges="{EDGE}"/>\n'
            + "\n".join(vehicles) + "\n</routes>\n")

    def _speeds(self, v0: float, v_start: float, is_cav: bool) -> tuple[float, float]:
        """(maxSpeed [m/s], speed factor [-]) of a vehicle: a driver's desired speed ``v0``
        is its speed factor on the road's speed limit (SUMO drives at min(maxSpeed, factor
        x limit)), and its maxSpeed, the car's own, is at least the speed ``v_start`` it
        starts at (SUMO refuses a vehicle that starts above it: a synthetic scene's driver
        may start faster than it wants to go). A CAV's never caps it
        (:data:`CAV_SPEED_FACTOR`)."""
        limit = self.road.speed
        if is_cav:
            top = CAV_SPEED_FACTOR * max(limit, v_start)
            return top, top / limit
        return max(v0, v_start, 0.1), max(v0, 0.1) / limit

    def _start(self, seed: int, lc_duration: float) -> None:
        ls = self.ls
        try:
            ls.close()  # a simulation this process left open
        except Exception:  # noqa: BLE001 (libsumo raises its own error when none is open)
            pass
        # SL2015 moves vehicles sideways by their lateral speed, not over a fixed duration.
        lateral = (["--lateral-resolution", f"{self.lateral_resolution}"] if self.sublanes
                   else ["--lanechange.duration", f"{lc_duration}"])
        ls.start(["sumo", "-n", str(self.dir / "road.net.xml"), "-r",
                  str(self.dir / "scene.rou.xml"), "--step-length", f"{self.dt}",
                  "--begin", "0", "--seed", str(seed), "--no-step-log", "true",
                  "--no-warnings", "true", "--collision.action", "warn",
                  # a collision is a contact, as the project counts it (SUMO's default
                  # also counts a gap below its car-following model's share of minGap)
                  "--collision.mingap-factor", "0",
                  "--collision.check-junctions", "false", *lateral,
                  "--default.action-step-length", f"{self.dt}"])
        self.version = ls.getVersion()[1]
        ls.simulationStep()  # inserts every vehicle where the scene has it (t = 0)
        missing = set(self.ids) - set(ls.vehicle.getIDList())
        if missing:
            raise ConfigError(f"SUMO did not insert {len(missing)} of the scene's vehicles")
        tc = ls.constants
        for vid, factor in self._speed_factor.items():
            ls.vehicle.setSpeedFactor(vid, factor)
        for r in self.npc_rows:
            ls.vehicle.subscribe(self.ids[r], (tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ANGLE,
                                               tc.VAR_LANE_INDEX))
        for r in self.cav_rows:
            ls.vehicle.setSpeedMode(self.ids[r], 0)
            ls.vehicle.setLaneChangeMode(self.ids[r], 0)
            if self.sublanes:  # SUMO moves the CAV: its pose is read back each step
                ls.vehicle.subscribe(self.ids[r], (tc.VAR_POSITION, tc.VAR_ANGLE))

    # -- the step ---------------------------------------------------------------------

    def decide(self, t, z, u, kappa):
        ls, sc = self.ls, self.sc
        half = 0.5 * sc.length
        if self.sublanes:
            self._drive_cavs(z, half)
        else:
            self._place_cavs(z, half)
        ls.simulationStep()
        self.sumo_collisions.update(tuple(sorted((c.collider, c.victim)))
                                    for c in ls.simulation.getCollisions())
        res = ls.vehicle.getAllSubscriptionResults()
        tc = ls.constants
        s1, y1, psi1, v1 = z[0].copy(), z[1].copy(), z[2].copy(), z[3].copy()
        lane1 = self.lane.copy()
        for r in self.npc_rows:
            got = res.get(self.ids[r])
            if got is None:  # left the road: on at its speed (the road is long enough)
                s1[r] = z[0][r] + self.dt * z[3][r]
                continue
            x, y = got[tc.VAR_POSITION]
            s1[r], y1[r], psi1[r] = self.road.pose(x, y, got[tc.VAR_ANGLE], half[r])
            # SUMO gives every lane of an edge the edge's length (here the OL's arc) and
            # measures speeds along it: off the OL's radius the motion is (1 - kappa e_y)
            # times the speed it reports.
            v1[r] = got[tc.VAR_SPEED] * (1 - self.road.kappa * y1[r])
            lane1[r] = got[tc.VAR_LANE_INDEX]
        self._lane_changes(t, z, lane1)
        self.lane = lane1
        # What the kinematic model would need for this step (the logs' a and delta).
        a = (v1 - z[3]) / self.dt
        steer = np.arctan(sc.wheelbase * (psi1 - z[2]) / (np.maximum(z[3], 1.0) * self.dt))
        self._next = (s1, y1, psi1, v1)
        return a, steer

    def _place_cavs(self, z, half) -> None:
        """Under LC2013: each CAV is placed where it is (``moveToXY`` at its front bumper)
        with its speed, in SUMO's units along the lane (the OL's arc; module docstring)."""
        ls, road = self.ls, self.road
        for r in self.cav_rows:
            x, y, angle = road.bumper(z[0][r], z[1][r], z[2][r], half[r])
            ls.vehicle.moveToXY(self.ids[r], EDGE, -1, x, y, angle, keepRoute=1)
            ls.vehicle.setSpeed(self.ids[r], max(float(z[3][r]), 0.0)
                                / (1 - road.kappa * float(z[1][r])))

    def _drive_cavs(self, z, half) -> None:
        """Under SL2015: each CAV is driven in SUMO, not placed, so that SUMO's drivers see
        it in every lane its body covers (a vehicle placed by moveToXY is seen in one lane
        only, eclipse-sumo/sumo#11877). Its SUMO speed is the one that takes it from SUMO's
        pose to where the CAV will be at the end of the step (its arc length, moving at
        its rate ds/dt; SUMO moves a vehicle by its speed times dt along the lane, in units
        of the OL's arc), and ``changeSublane`` moves it sideways by what separates SUMO's
        offset from the CAV's at the end of the step (one step's lateral motion at most,
        :data:`CAV_LAT_SPEED`)."""
        ls, road, dt = self.ls, self.road, self.dt
        res = ls.vehicle.getAllSubscriptionResults()
        tc = ls.constants
        for r in self.cav_rows:
            got = res.get(self.ids[r])
            if got is None:  # not on the road (the road is long enough: never in a run)
                continue
            x, y = got[tc.VAR_POSITION]
            s_sumo, y_sumo, _ = road.pose(x, y, got[tc.VAR_ANGLE], half[r])
            s, y, psi, v = (float(z[k][r]) for k in range(4))
            ds = v * math.cos(psi) / (1.0 - road.kappa * y)
            dy = v * math.sin(psi)
            ls.vehicle.setSpeed(self.ids[r], max(ds + CAV_POS_GAIN * (s - s_sumo) / dt, 0.0))
            ls.vehicle.changeSublane(self.ids[r], y + dt * dy - y_sumo)

    def settle(self, t, z):
        if self._next is None:
            return
        s1, y1, psi1, v1 = self._next
        self._next = None
        r = self.npc_rows
        z[0][r], z[1][r], z[2][r], z[3][r] = s1[r], y1[r], psi1[r], v1[r]

    def _lane_changes(self, t, z, lane1) -> None:
        """Record the NPCs whose lane index changed, with the new leader and follower in
        the lane they entered (from the state before the step)."""
        changed = self.npc_rows[lane1[self.npc_rows] != self.lane[self.npc_rows]]
        if not changed.size:
            return
        sc = self.sc
        half = 0.5 * sc.lane_width
        for r in changed:
            centre = self.road.centre(lane1[r])
            lo, hi = np.full(z.shape[1], centre - half), np.full(z.shape[1], centre + half)
            lead, _ = geometry.leaders(z[0], z[1], sc.width, sc.length, lo, hi)
            fol, _ = geometry.leaders(-z[0], z[1], sc.width, sc.length, lo, hi)
            self.changes.append({"t": round(float(t), 6), "row": int(r),
                                 "from": self.road.centre(self.lane[r]), "to": centre,
                                 "leader": int(lead[r]), "follower": int(fol[r])})

    def report(self, ids):
        pairs = sorted({tuple(sorted(int(ids[int(v[1:])]) for v in p))
                        for p in self.sumo_collisions})
        return {**lane_change_report(self.changes, ids, self.sc.is_cav),
                "sumo": {"version": self.version, "collisions": len(pairs),
                         "collision_pairs": [list(p) for p in pairs]}}

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.ls.close()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


def export_sumo(log, road, title: str, out: Path) -> tuple[int, Path]:
    """A run as a SUMO scenario that replays it: ``out`` (``.sumocfg``) with, beside it,
    the road as ``<stem>.net.xml``, each vehicle's type (its body; the CAVs red) as
    ``<stem>.types.add.xml`` and every vehicle's trajectory as SUMO floating-car data,
    ``<stem>.fcd.xml``, which the configuration replays (SUMO's fcd-replay device) and
    writes again as SUMO's own ``<stem>.replayed.fcd.xml``: ``sumo -c out`` (or
    ``sumo-gui -c out``) plays the run, and sumolib reads either file.

    Args:
        log: the run's trajectories (``trajectories.csv``: t, vehicle_id, role, s, e_y,
            e_psi, v, length, width).
        road: the run's :class:`~platoonlc.models.road.Road`.
        title: the run's name (a comment in the configuration).
        out: the configuration's path.

    Returns (vehicles, the configuration's path).
    """
    _, home = _sumo()
    stem = out.name.removesuffix(".sumocfg")
    folder = out.parent
    lanes = (0.0, float(road.tl_offset))
    x0 = ROAD_MARGIN - float((log.s - 0.5 * log.length).min())
    road_s = SumoRoad(lanes, float(road.lane_width), float(road.curvature), x0,
                      x0 + float(log.s.max()) + ROAD_MARGIN,
                      SPEED_LIMIT_FACTOR * max(float(log.v.max()), 1.0))
    net = road_s.write_network(folder / f"{stem}.net.xml", home / "bin" / "netconvert")
    for extra in (".nod.xml", ".edg.xml"):
        (folder / f"{stem}{extra}").unlink(missing_ok=True)
    bodies = log.groupby("vehicle_id")[["length", "width", "role"]].first()
    types = [f'<vType id="t{vid}" length="{b.length:.4f}" width="{b.width:.4f}" '
             f'color="{"1,0,0" if b.role == "cav" else "1,1,0"}"/>'
             for vid, b in bodies.iterrows()]
    (folder / f"{stem}.types.add.xml").write_text(
        "<additional>\n" + "\n".join(types) + "\n</additional>\n", encoding="utf-8")
    lines = ["<fcd-export>"]
    half = 0.5 * log.length.to_numpy()
    for t, step in log.assign(half=half).groupby("t", sort=True):
        lines.append(f'  <timestep time="{t:.3f}">')
        for r in step.itertuples(index=False):
            x, y, angle = road_s.bumper(r.s, r.e_y, r.e_psi, r.half)
            lines.append(f'    <vehicle id="{r.vehicle_id}" x="{x:.3f}" y="{y:.3f}" '
                         f'angle="{angle % 360.0:.3f}" '
                         f'speed="{r.v:.3f}" type="t{r.vehicle_id}"/>')
        lines.append("  </timestep>")
    lines.append("</fcd-export>")
    (folder / f"{stem}.fcd.xml").write_text("\n".join(lines) + "\n", encoding="utf-8")
    times = np.sort(log.t.unique())
    dt = float(np.median(np.diff(times))) if times.size > 1 else 0.05
    safe_title = title.replace("--", "- -")
    out.write_text(f"""<?xml version="1.0" encoding="UTF-8"?>
<!-- {safe_title}: replayed from platoonlc's trajectories (sumo -c {out.name}) -->
<configuration>
    <input>
        <net-file value="{net.name}"/>
        <additional-files value="{stem}.types.add.xml"/>
    </input>
    <time>
        <begin value="{times[0]:.3f}"/>
        <end value="{times[-1] + dt:.3f}"/>
        <step-length value="{dt:.3f}"/>
    </time>
    <processing>
        <lateral-resolution value="0.1"/>
        <insertion-checks value="none"/>
        <collision.action value="warn"/>
    </processing>
    <device.fcd-replay.files value="{stem}.fcd.xml"/>
    <output>
        <fcd-output value="{stem}.replayed.fcd.xml"/>
    </output>
    <report>
        <no-step-log value="true"/>
    </report>
</configuration>
""", encoding="utf-8")
    return len(bodies), out
