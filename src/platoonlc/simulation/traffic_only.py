"""A scene's traffic alone: every vehicle, the CAVs' too, a human driver
(:mod:`platoonlc.traffic.human`), no planner. ``calibrate`` measures the drivers' lane-change
rate on the synthetic scenes with it, against the rate of the NGSIM data."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from platoonlc.config import Config
from platoonlc.models import geometry
from platoonlc.models.vehicle import euler_step
from platoonlc.scenarios.scene import Scene
from platoonlc.traffic.human import HumanTraffic, draw_drivers, drivers_rng
from platoonlc.traffic.model import TrafficScene


@dataclass(frozen=True)
class TrafficRun:
    """What :func:`simulate_traffic` measured.

    Attributes:
        lane_changes: lane changes begun [-].
        vehicle_hours: vehicles times the simulated time [veh h].
        collisions: pairs of vehicles whose footprints overlapped [-].
        max_decel: the hardest braking of any driver [m/s^2] (positive).
    """

    lane_changes: int
    vehicle_hours: float
    collisions: int
    max_decel: float


def simulate_traffic(scene: Scene, cfg: Config, duration: float | None = None) -> TrafficRun:
    """Drive ``scene`` for ``duration`` [s] (default ``simulation.duration``) with human
    drivers only (``[traffic]`` with ``model`` taken as ``"human"``)."""
    cfg = dataclasses.replace(cfg, road=scene.road(cfg.road))
    road, sim = cfg.road, cfg.simulation
    dt = sim.dt
    veh = list(scene.vehicles)
    n = len(veh)
    length = np.array([v.length for v in veh])
    width = np.array([v.width for v in veh])
    l_f, l_r = (np.array(col) for col in zip(*(v.axles for v in veh), strict=True))
    wheelbase = l_f + l_r
    home = np.array([road.tl_offset if v.lane == "TL" else 0.0 for v in veh])
    nobody = np.zeros(n, bool)
    ts = TrafficScene(length=length, width=width, wheelbase=wheelbase, is_cav=nobody,
                      home=home, lanes=(0.0, road.tl_offset), lane_width=road.lane_width,
                      v_des=scene.v_des)
    params = dataclasses.replace(cfg.traffic, model="human")
    drivers = draw_drivers(cfg.eidm, scene.v_des, params, nobody,
                           drivers_rng(sim.seed, scene.id))
    traffic = HumanTraffic(ts, drivers, params, sim.npc_max_brake, sim.npc_lateral_gain,
                           sim.npc_heading_gain, dt, drivers_rng(sim.seed, scene.id, 2))
    z = np.zeros((4, n))
    z[0] = [v.s for v in veh]
    z[1] = home
    z[3] = [v.v for v in veh]
    u = np.zeros((2, n))
    steps = int(round((sim.duration if duration is None else duration) / dt))
    hit: set[tuple[int, int]] = set()
    max_decel = 0.0
    for step in range(steps):
        kap = road.kappa(z[0])
        a, steer = traffic.decide(step * dt, z, u, kap)
        u = np.vstack([np.maximum(a, -z[3] / dt), steer])
        max_decel = max(max_decel, -float(u[0].min(initial=0.0)))
        z = euler_step(z, u, kap, dt, l_f, l_r)
        z[3] = np.maximum(z[3], 0.0)
        hit.update(geometry.collisions(z[0], z[1], z[2], length, width))
    return TrafficRun(lane_changes=len(traffic.changes), vehicle_hours=n * steps * dt / 3600,
                      collisions=len(hit), max_decel=max_decel)
