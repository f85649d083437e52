"""The surrounding traffic as the simulator sees it: one interface, its implementations.

Every step the simulator hands a :class:`TrafficModel` the state of every vehicle and takes
back the acceleration and steering of the human drivers (NPCs); the CAVs' entries are
ignored. Two models are here:

* :class:`IdealisedTraffic` (``traffic.model = "eidm"``): the paper's NPC, the Enhanced IDM
  on the current state, no delay, lane keeping;
* :class:`platoonlc.traffic.human.HumanTraffic` (``traffic.model = "human"``): drivers with a
  reaction time, estimation errors, a bounded jerk, parameters of their own, and lane
  changes by MOBIL;
* :class:`platoonlc.traffic.sumo.SumoTraffic` (``traffic.model = "sumo"``): SUMO's drivers,
  through libsumo.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from platoonlc.models import geometry
from platoonlc.traffic.eidm import EIDMParams, eidm_acceleration


@dataclass(frozen=True)
class TrafficScene:
    """What a traffic model knows of a run's vehicles, fixed for the run.

    Attributes:
        length, width: body dimensions [m] per vehicle.
        wheelbase: l_f + l_r [m] per vehicle.
        is_cav: True for the CAVs [-].
        home: the centre of each vehicle's lane at the start [m] (e_y).
        lanes: the centres of the scene's lanes [m] (the OL's 0 and the TL's offset).
        lane_width: [m].
        v_des: the scene's desired speed, every driver's v0 unless drawn [m/s].
    """

    length: np.ndarray
    width: np.ndarray
    wheelbase: np.ndarray
    is_cav: np.ndarray
    home: np.ndarray
    lanes: tuple[float, ...]
    lane_width: float
    v_des: float


class TrafficModel:
    """The interface the simulator calls each step.

    ``decide(t, z, u, kappa)`` gets the time [s], the state of every vehicle ``z`` (4, n):
    s [m], e_y [m], e_psi [rad], v [m/s], the inputs of the last step ``u`` (2, n):
    acceleration [m/s^2] and steering [rad], and the road curvature at each vehicle
    [1/m]; it returns (acceleration, steering), arrays over all vehicles, of which the
    simulator applies the NPCs' entries. ``report(ids)`` is what the run records of the
    traffic (``summary.json`` ``traffic``).
    """

    def decide(self, t: float, z: np.ndarray, u: np.ndarray,
               kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def report(self, ids: np.ndarray) -> dict:
        return {}

    def settle(self, t: float, z: np.ndarray) -> None:
        """Called with the state ``z`` of every vehicle at time ``t`` [s] once a step has
        been integrated, before collisions are checked: a model that moves some NPCs
        itself (a replay of recorded tracks) writes their columns. By default nothing."""

    def replayed(self) -> np.ndarray | None:
        """Per vehicle, True while it is moved along a recorded track (None: nobody)."""
        return None

    def suspend(self, rows: np.ndarray) -> None:
        """The NPCs ``rows`` are moved by something else (a replay) until :meth:`release`:
        they make no decisions of their own (no lane changes). By default nothing."""

    def release(self, rows: np.ndarray, z: np.ndarray) -> None:
        """The NPCs ``rows`` drive by this model from the state ``z`` on, keeping the lane
        of :attr:`TrafficScene.lanes` nearest to them."""

    def close(self) -> None:
        """The run is over: free what the model holds outside Python (an external
        simulator). By default nothing."""


def lane_change_report(changes: list[dict], ids: np.ndarray, is_cav: np.ndarray) -> dict:
    """What a run records of its NPCs' lane changes: each change (``changes``: time [s],
    the driver's row, the lane centres it left and entered [m], the rows of its new leader
    and follower, -1 for none) with ids for rows, and which of them cut in ahead of a CAV
    (the new follower a CAV) or between two CAVs (the new leader one too)."""
    def vid(r):
        return int(ids[r]) if r >= 0 else None
    out = []
    for ch in changes:
        f, ld = ch["follower"], ch["leader"]
        out.append({"t": ch["t"], "id": vid(ch["row"]),
                    "to_tl": bool(abs(ch["to"]) > abs(ch["from"])), "leader": vid(ld),
                    "follower": vid(f), "ahead_of_cav": bool(f >= 0 and is_cav[f]),
                    "between_cavs": bool(f >= 0 and is_cav[f] and ld >= 0 and is_cav[ld])})
    return {"npc_lane_changes": len(out),
            "cut_ins_ahead_of_cav": sum(c["ahead_of_cav"] for c in out),
            "cut_ins_between_cavs": sum(c["between_cavs"] for c in out),
            "lane_changes": out}


def lane_keeping_steer(z: np.ndarray, kappa: np.ndarray, wheelbase: np.ndarray,
                       y_ref: np.ndarray, lateral_gain: float | np.ndarray,
                       heading_gain: float | np.ndarray,
                       psi_ref: np.ndarray | float = 0.0,
                       path_curvature: np.ndarray | float = 0.0) -> np.ndarray:
    """An NPC's steering [rad]: the road's (and the path's) curvature fed forward, and
    feedback on the lateral [m] and heading [rad] errors to the reference ``y_ref``,
    ``psi_ref`` (``path_curvature`` [1/m]: the lateral path's own, a lane change's)."""
    return (np.arctan(wheelbase * kappa / (1 - kappa * z[1]) + wheelbase * path_curvature)
            - lateral_gain * (z[1] - y_ref) - heading_gain * (z[2] - psi_ref))


class IdealisedTraffic(TrafficModel):
    """The paper's NPCs: EIDM on the current state of the vehicle ahead in the own lane,
    clipped at ``npc_max_brake`` [m/s^2], with an optional white acceleration noise of
    standard deviation ``accel_noise`` [m/s^2] (from ``rng``); steering keeps the lane."""

    def __init__(self, scene: TrafficScene, eidm: EIDMParams, npc_max_brake: float,
                 lateral_gain: float, heading_gain: float, accel_noise: float,
                 rng: np.random.Generator):
        self.sc = scene
        self.eidm = dataclasses.replace(eidm, v0=scene.v_des)
        self.max_brake = npc_max_brake
        self.gains = (lateral_gain, heading_gain)
        self.noise = accel_noise
        self.rng = rng
        self.home = scene.home.astype(float).copy()  # the lane each driver keeps [m]

    def decide(self, t, z, u, kappa):
        sc = self.sc
        half = 0.5 * sc.lane_width
        lead, gap = geometry.leaders(z[0], z[1], sc.width, sc.length, self.home - half,
                                     self.home + half)
        has = lead >= 0
        v_lead = np.where(has, z[3][lead], z[3])
        a_lead = np.where(has, u[0][lead], 0.0)
        a = eidm_acceleration(z[3], v_lead, np.where(has, gap, np.inf), a_lead, self.eidm)
        if self.noise > 0:
            a = a + self.rng.normal(0.0, self.noise, z.shape[1])
        a = np.maximum(a, -self.max_brake)
        return a, lane_keeping_steer(z, kappa, sc.wheelbase, self.home, *self.gains)

    def release(self, rows, z):
        self.home[rows] = nearest_lane(z[1][rows], self.sc.lanes)


def nearest_lane(e_y: np.ndarray, lanes: tuple[float, ...]) -> np.ndarray:
    """The centre of the lane of ``lanes`` nearest to each ``e_y`` [m]."""
    centres = np.asarray(lanes, float)
    return centres[np.argmin(np.abs(np.asarray(e_y, float)[:, None] - centres), axis=1)]
