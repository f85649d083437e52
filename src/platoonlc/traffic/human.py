"""Human drivers: a reaction time, estimation errors, a bounded jerk, drivers of their own,
and lane changes by MOBIL (``traffic.model = "human"``).

Longitudinal. Each driver runs the Enhanced IDM (:mod:`platoonlc.traffic.eidm`) on what it
perceives, in the way the Human Driver Model of Treiber, Kesting and Helbing (2006,
"Delays, inaccuracies and anticipation in microscopic traffic models", Physica A 360,
71-88) extends IDM-class models:

* a reaction time T' per driver: it sees the vehicle ahead as it was T' ago (linearly
  interpolated between the stored steps) and extrapolates it over T' at that speed
  (HDM's temporal anticipation); its own speed and position it knows now;
* estimation errors, Wiener processes of correlation time tau~: the gap is seen as
  s exp(V_s w_s), the approach rate with an error sigma_r s w_r (HDM's eqs. (12)-(13));
* multi-anticipation: it watches the ``anticipation`` nearest vehicles ahead in its band,
  each as above, and drives by the most critical of them: the smallest of the EIDM
  accelerations towards the j-th vehicle ahead at the net gap to it (the sum of the j gaps
  of the chain), with the standstill gap and the headway of j vehicles, j s0 and j T, so
  that in a steady queue every one of them asks for the same acceleration. (HDM sums the
  IDM interactions of the vehicles ahead, re-weighted; the minimum keeps the reaction to
  the nearest vehicle exactly EIDM's and only ever adds caution; docs/traffic.md.)
* the acceleration it wants is reached at a bounded jerk, faster in an emergency (wanting
  to brake harder than ``emergency_decel``), and clipped at the car's physical braking.

Drivers differ: every EIDM parameter is drawn per driver (lognormal around ``[eidm]``, of
the coefficients of variation of ``[traffic]``), and so are the reaction time, the MOBIL
politeness and the duration of a lane change.

Lateral. A driver changes lanes by MOBIL (Kesting, Treiber and Helbing 2007, "General
lane-changing model MOBIL for car-following models", Transp. Res. Rec. 1999, 86-94): the
change must be safe, the new follower braking no harder than b_safe,
``a~_n >= -b_safe``, and worth it, ``a~_c - a_c + p (a~_n - a_n + a~_o - a_o) > da_th``,
with c the driver, n the new and o the old follower, a~ after the change. The change
itself is a minimum-jerk (quintic) lateral move of a duration drawn per driver, steered
along with feed-forward; while it lasts the driver follows the nearer of the vehicles ahead
in both lanes, and the drivers of the target lane see it there from its start (its
indicator and its first lateral motion).
"""

from __future__ import annotations

import dataclasses
import math
import zlib
from dataclasses import dataclass

import numba
import numpy as np

from platoonlc.errors import ConfigError
from platoonlc.models import geometry
from platoonlc.traffic.eidm import EIDMParams, eidm_into
from platoonlc.traffic.model import (
    TrafficModel,
    TrafficScene,
    lane_change_report,
    lane_keeping_steer,
    nearest_lane,
)

#: Lane-change speeds below this are taken as this for the path's heading [m/s].
LC_PATH_V_MIN = 1.0
#: A driver starts a lane change only this close to its lane's centre [m].
SETTLED_Y = 0.3
#: The error processes' seed stream, beside the drivers' (one per scene, not per strategy).
_DRIVERS, _ERRORS = 1, 2
#: How the NPCs move (TrafficParams.npc).
NPC_MODES = ("model", "replay", "replay-reactive")
#: The traffic models (TrafficParams.model).
TRAFFIC_MODELS = ("eidm", "human", "sumo")
#: SUMO's car-following models offered (TrafficParams.sumo_car_following).
SUMO_CAR_FOLLOWING = ("EIDM", "IDM", "Krauss")
#: SUMO's lane-change models offered (TrafficParams.sumo_lane_change).
SUMO_LANE_CHANGE = ("LC2013", "SL2015")


@dataclass(frozen=True)
class TrafficParams:
    """The surrounding traffic (``[traffic]``).

    Attributes:
        model: ``"eidm"``, the paper's NPC (EIDM on the current state, lane keeping),
            ``"human"`` (:mod:`platoonlc.traffic.human`) or ``"sumo"`` (SUMO's drivers,
            :mod:`platoonlc.traffic.sumo`; the ``sumo`` extra).
        reaction_min, reaction_max: each driver's reaction time T', drawn uniformly from
            this range [s] (HDM: 0.3-1.2 s, reached through multi-anticipation).
        anticipation: how many vehicles ahead a driver watches (HDM's n_a) [-]; 1 is a
            driver of the nearest leader alone.
        distance_error: V_s, the relative standard deviation of a gap estimate [-] (HDM:
            0.1).
        speed_error: sigma_r, the standard deviation of the approach-rate estimate per
            metre of gap [1/s] (HDM: 0.01).
        error_time: correlation time of both estimation errors [s] (HDM: 20).
        jerk: the rate at which a driver changes its acceleration in normal driving
            [m/s^3]. An assumption: 99 % of the I-80 decelerations are below 1.7 m/s^2,
            built up over a second or more.
        emergency_decel: a driver wanting to brake harder than this [m/s^2] ...
        emergency_jerk: ... builds the brakes up at this rate [m/s^3] (about 0.3 s to
            9 m/s^2, a brake-pedal apply).
        cv_T, cv_s0, cv_a, cv_b, cv_v0: coefficients of variation of each driver's EIDM
            T, s0, a, b and v0 around ``[eidm]`` (v0: the scene's desired speed) [-];
            lognormal, so that each stays positive.
        lane_changes: whether drivers change lanes (MOBIL).
        politeness_min, politeness_max: MOBIL's politeness p, drawn uniformly per driver
            [-] (Kesting et al. 2007: 0-0.5).
        b_safe: MOBIL's safety criterion [m/s^2] (4).
        threshold: MOBIL's switching threshold da_th [m/s^2] (Kesting et al.: 0.1-0.2);
            with it the lane-change rate of the synthetic scenes is that of the I-80 data
            within the tolerance (``platoonlc calibrate``, docs/traffic.md).
        accept_time: the smallest gap a driver accepts ahead of and behind itself in the
            other lane, beyond the jam distance s0 of the driver behind, in seconds of
            that driver's speed [s]. (EIDM's constant-acceleration heuristic judges a 1-m
            gap behind a faster car safe, and MOBIL would take it; an assumption, below
            the 1-1.5 s critical gaps measured on freeways, which congested merges
            undercut.)
        lc_min, lc_max: the duration of a lane change, drawn uniformly per driver [s]
            (human highway lane changes take 3-5 s, Toledo and Zohar 2007).
        lc_min_speed: a driver starts a lane change only at this speed or faster [m/s]:
            the I-80 file has none below 4.7 m/s (5 % below 5.5 m/s), and a 3-5-s move of a
            lane width at a walking pace needs more steering than a car has.
        lc_cooldown: a driver changes lanes at most once in this long [s]; the first
            possible change of each driver falls uniformly in [0, lc_cooldown].
        decision_period: a driver weighs a lane change once in this long [s] (at a
            phase of its own), not at every step.
        lc_gain_y, lc_gain_psi: the lateral [rad/m] and heading [rad/rad] feedback of
            the lane-change steering, beside its feed-forward.
        npc: how the NPCs move (``--npc``): ``"model"`` (by ``model``), or, for NGSIM
            scenes with their recorded tracks, ``"replay"`` (along the tracks as
            recorded, not reacting; a vehicle whose track ends, as it leaves the camera
            view, goes on by ``model``) or ``"replay-reactive"`` (as recorded until a CAV,
            or a vehicle that drives by the model, comes within ``react_headway`` ahead of
            it, then by ``model``) (:mod:`platoonlc.traffic.replay`).
        react_headway: the bumper gap [s of the NPC's speed] to such a vehicle ahead of it
            below which a replayed NPC starts to drive by the model ...
        react_gap: ... or this gap [m], whichever is larger.
        sumo_car_following: SUMO's car-following model for ``model = "sumo"``: ``EIDM``,
            ``IDM`` or ``Krauss`` (each NPC with the EIDM parameters it was drawn with).
        sumo_lc_duration: the lateral motion of a SUMO lane change (LC2013,
            ``--lanechange.duration``) [s].
        sumo_lane_change: SUMO's lane-change model: ``LC2013`` (a vehicle is in one lane
            at a time) or ``SL2015`` (sublanes: a vehicle straddling a lane line is seen
            from both lanes, and a CAV moves sideways through ``changeSublane``).
        sumo_lateral_resolution: the sublanes' width for ``SL2015`` [m]
            (``--lateral-resolution``).
    """

    model: str = "eidm"
    reaction_min: float = 0.3
    reaction_max: float = 1.2
    anticipation: int = 5
    distance_error: float = 0.1
    speed_error: float = 0.01
    error_time: float = 20.0
    jerk: float = 3.0
    emergency_decel: float = 2.0
    emergency_jerk: float = 30.0
    cv_T: float = 0.25
    cv_s0: float = 0.2
    cv_a: float = 0.2
    cv_b: float = 0.2
    cv_v0: float = 0.1
    lane_changes: bool = True
    politeness_min: float = 0.0
    politeness_max: float = 0.5
    b_safe: float = 4.0
    threshold: float = 0.2
    accept_time: float = 0.5
    lc_min: float = 3.0
    lc_max: float = 5.0
    lc_min_speed: float = 4.5
    lc_cooldown: float = 8.0
    decision_period: float = 0.5
    lc_gain_y: float = 0.1
    lc_gain_psi: float = 1.0
    npc: str = "model"
    react_headway: float = 3.0
    react_gap: float = 10.0
    sumo_car_following: str = "EIDM"
    sumo_lc_duration: float = 4.0
    sumo_lane_change: str = "LC2013"
    sumo_lateral_resolution: float = 0.8

    def __post_init__(self) -> None:
        if self.model not in TRAFFIC_MODELS:
            raise ConfigError(f"traffic.model must be one of {', '.join(TRAFFIC_MODELS)}, got "
                              f"{self.model!r}")
        if self.sumo_car_following not in SUMO_CAR_FOLLOWING:
            raise ConfigError(f"traffic.sumo_car_following must be one of "
                              f"{', '.join(SUMO_CAR_FOLLOWING)}, got {self.sumo_car_following!r}")
        if self.sumo_lane_change not in SUMO_LANE_CHANGE:
            raise ConfigError(f"traffic.sumo_lane_change must be one of "
                              f"{', '.join(SUMO_LANE_CHANGE)}, got {self.sumo_lane_change!r}")
        if self.model == "sumo" and self.npc != "model":
            raise ConfigError(f"traffic.npc = {self.npc!r} replays recorded tracks; with "
                              f"traffic.model = 'sumo' SUMO drives every NPC (npc = 'model')")
        if self.npc not in NPC_MODES:
            raise ConfigError(f"traffic.npc must be one of {', '.join(NPC_MODES)}, got "
                              f"{self.npc!r}")
        for lo, hi in (("reaction_min", "reaction_max"), ("politeness_min", "politeness_max"),
                       ("lc_min", "lc_max")):
            if not 0 <= getattr(self, lo) <= getattr(self, hi):
                raise ConfigError(f"traffic.{lo} must be >= 0 and <= traffic.{hi}, got "
                                  f"{getattr(self, lo)!r} and {getattr(self, hi)!r}")
        if self.anticipation < 1:
            raise ConfigError(f"traffic.anticipation must be >= 1, got {self.anticipation!r}")
        for name in ("error_time", "jerk", "emergency_decel", "emergency_jerk", "b_safe",
                     "lc_min", "decision_period", "sumo_lc_duration",
                     "sumo_lateral_resolution"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"traffic.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("distance_error", "speed_error", "cv_T", "cv_s0", "cv_a", "cv_b",
                     "cv_v0", "threshold", "accept_time", "lc_min_speed", "lc_cooldown",
                     "lc_gain_y", "lc_gain_psi", "react_headway", "react_gap"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"traffic.{name} must be >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Drivers:
    """The drivers of a run, one entry per vehicle (a CAV's entries are the nominal driver
    the humans assume it to be). Every field an array [units of :class:`EIDMParams`];
    ``reaction`` [s], ``politeness`` [-], ``lc_duration`` [s], ``first_change`` [s]."""

    a: np.ndarray
    b: np.ndarray
    s0: np.ndarray
    T: np.ndarray
    v0: np.ndarray
    delta: float
    c: float
    reaction: np.ndarray
    politeness: np.ndarray
    lc_duration: np.ndarray
    first_change: np.ndarray

    def pick(self, idx: np.ndarray) -> Drivers:
        """The drivers of the vehicles ``idx`` (EIDM reads their fields by name)."""
        f = {k: getattr(self, k)[idx] for k in ("a", "b", "s0", "T", "v0", "reaction",
                                                "politeness", "lc_duration", "first_change")}
        return Drivers(delta=self.delta, c=self.c, **f)


def _lognormal(rng: np.random.Generator, mean: float, cv: float, n: int) -> np.ndarray:
    """n draws with this mean and coefficient of variation (cv = 0: the mean itself)."""
    if cv == 0:
        return np.full(n, float(mean))
    sigma2 = np.log1p(cv * cv)
    return mean * np.exp(rng.normal(-0.5 * sigma2, np.sqrt(sigma2), n))


def draw_drivers(eidm: EIDMParams, v_des: float, params: TrafficParams, is_cav: np.ndarray,
                 rng: np.random.Generator) -> Drivers:
    """One driver per vehicle from ``rng``; the CAVs get the nominal ``[eidm]`` driver
    (how the humans model them) and no reaction time."""
    n = is_cav.size
    nominal = {"a": eidm.a, "b": eidm.b, "s0": eidm.s0, "T": eidm.T, "v0": v_des}
    f = {k: np.where(is_cav, m, _lognormal(rng, m, getattr(params, f"cv_{k}"), n))
         for k, m in nominal.items()}
    reaction = np.where(is_cav, 0.0, rng.uniform(params.reaction_min, params.reaction_max, n))
    politeness = rng.uniform(params.politeness_min, params.politeness_max, n)
    lc = rng.uniform(params.lc_min, params.lc_max, n)
    first = rng.uniform(0.0, params.lc_cooldown, n)
    return Drivers(delta=eidm.delta, c=eidm.c, reaction=reaction, politeness=politeness,
                   lc_duration=lc, first_change=first, **f)


def drivers_rng(seed: int, scene_id: str, stream: int = _DRIVERS) -> np.random.Generator:
    """The generator of a scene's drivers (``stream`` 1) or of their estimation errors (2):
    per (seed, scene), so that every strategy meets the same drivers."""
    return np.random.default_rng(np.random.SeedSequence(
        [seed, zlib.crc32(scene_id.encode()), stream]))


def quintic(tau):
    """The minimum-jerk lateral profile: (fraction of the move, its rate per unit tau,
    its second derivative per unit tau^2) at tau in [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    return (10 * tau**3 - 15 * tau**4 + 6 * tau**5, 30 * tau**2 - 60 * tau**3 + 30 * tau**4,
            60 * tau - 180 * tau**2 + 120 * tau**3)


# What the drivers perceive of the vehicles ahead, compiled (numba, cached on disk): as
# numpy expressions over every (driver, vehicle ahead) pair it cost about 230 us a step,
# most of it the calls; here element by element with numpy's operations in numpy's order,
# the same numbers to the bit (tests/traffic/test_human.py checks a run against the numpy
# form).


@numba.njit(cache=True)
def _perceive(ahead, s, v, length, reaction, back_i, back_f, ring, head, stored, w,
              distance_error, speed_error, v_own, v_lead, gap, a_lead):
    """Per (j-th vehicle ahead, driver i) pair, at j * n + i: the driver's speed and what
    it perceives of that vehicle (``ahead[j, i]``, -1: none), HumanTraffic's perception:
    seen one reaction time ago (linear between the stored steps, the oldest before that),
    extrapolated over it at that speed, at the net gap (less the lengths of the vehicles
    between), with the estimation errors ``w``; an inf gap, the own speed and no
    acceleration where there is none. ``ring``: the history (HumanTraffic.set_reactions),
    ``head`` now's slot, ``stored`` how many steps it holds."""
    k, n = ahead.shape
    slots = ring.shape[1]
    for i in range(n):
        i0 = min(back_i[i], stored - 1)
        i1 = min(back_i[i] + 1, stored - 1)
        r0, r1 = (head - i0) % slots, (head - i1) % slots
        f = back_f[i]
        between = 0.0  # the lengths of the vehicles passed, summed in order
        for t in range(k):
            q = t * n + i
            j = ahead[t, i]
            v_own[q] = v[i]
            if j < 0:
                gap[q], v_lead[q], a_lead[q] = np.inf, v[i], 0.0
                continue
            s_j = (1 - f) * ring[0, r0, j] + f * ring[0, r1, j]
            v_j = (1 - f) * ring[1, r0, j] + f * ring[1, r1, j]
            a_j = (1 - f) * ring[2, r0, j] + f * ring[2, r1, j]
            g = s_j + reaction[i] * v_j - s[i] - 0.5 * (length[i] + length[j])
            g = g - between
            g_est = g * math.exp(distance_error * w[0, i])
            gap[q] = g_est
            v_lead[q] = v_j - speed_error * (g_est if not g_est < 0.0 else 0.0) * w[1, i]
            a_lead[q] = a_j
            between += length[j]


class HumanTraffic(TrafficModel):
    """Human drivers (module docstring). ``rng`` draws the estimation errors."""

    def __init__(self, scene: TrafficScene, drivers: Drivers, params: TrafficParams,
                 npc_max_brake: float, lateral_gain: float, heading_gain: float, dt: float,
                 rng: np.random.Generator):
        self.sc, self.dr, self.p = scene, drivers, params
        self.max_brake = npc_max_brake
        self.gains = (lateral_gain, heading_gain)
        self.dt = dt
        self.rng = rng
        n = scene.is_cav.size
        self.npc = ~scene.is_cav
        self.set_reactions(drivers.reaction)
        self.w = np.zeros((2, n))  # the gap's and the approach rate's error processes
        self.home = scene.home.astype(float).copy()  # the lane each driver keeps
        self.lc_from = np.full(n, np.nan)  # a lane change under way: from e_y [m] ...
        self.lc_to = np.full(n, np.nan)  # ... to the centre of [m] ...
        self.lc_t0 = np.full(n, np.nan)  # ... since [s]
        self.last_change = drivers.first_change - params.lc_cooldown
        # Each driver weighs a change every `period` steps, at its own phase.
        self.period = max(int(round(params.decision_period / dt)), 1)
        self.phase = np.arange(n) % self.period
        self.changes: list[dict] = []

    # -- perception -------------------------------------------------------------------

    def set_reactions(self, reaction: np.ndarray) -> None:
        """The drivers' reaction times [s] (``Drivers.reaction``), and a fresh history of
        the last ``max(reaction) / dt + 2`` steps' s, v and a of every vehicle."""
        self.dr = dataclasses.replace(self.dr, reaction=np.asarray(reaction, float))
        # The reaction time in steps back, split into whole steps and a fraction.
        back = self.dr.reaction / self.dt
        self.back_i = np.floor(back).astype(np.int64)
        self.back_f = back - self.back_i
        #: the history, a ring: [field (s, v, a), slot, vehicle]; ``_head`` is now's slot
        self._ring = np.zeros((3, int(self.back_i.max(initial=0)) + 2, self.sc.is_cav.size))
        self._head, self._stored = -1, 0
        #: the drivers' EIDM fields per (j-th vehicle ahead, driver) pair
        self._pairs: tuple[np.ndarray, ...] | None = None

    def _remember(self, z, u) -> None:
        """Store this step's s, v and a of every vehicle in the history."""
        self._head = (self._head + 1) % self._ring.shape[1]
        self._stored = min(self._stored + 1, self._ring.shape[1])
        self._ring[0, self._head], self._ring[1, self._head] = z[0], z[3]
        self._ring[2, self._head] = u[0]

    def _pair_fields(self, k: int) -> tuple[np.ndarray, ...]:
        """The EIDM fields of driver i towards its j-th vehicle ahead, at j * n + i (j from
        0): its own, with the standstill gap and the headway of j + 1 vehicles."""
        if self._pairs is None or self._pairs[0].size != k * self.dr.a.size:
            dr, n = self.dr, self.dr.a.size
            row = np.tile(np.arange(n), k)
            j = np.repeat(np.arange(1, k + 1), n)
            self._pairs = tuple(np.ascontiguousarray(x, float) for x in (
                dr.a[row], dr.b[row], j * dr.s0[row], j * dr.T[row], dr.v0[row]))
        return self._pairs
    def _advance_errors(self) -> None:
        """One step of the Wiener processes of correlation time ``error_time``
        (stationary unit variance)."""
        r = np.exp(-self.dt / self.p.error_time)
        self.w = r * self.w + np.sqrt(1 - r * r) * self.rng.standard_normal(self.w.shape)

    # -- geometry ---------------------------------------------------------------------

    def _apparent(self, z):
        """(e_y, width) of every vehicle as the others see it in their lanes: a driver
        changing lanes also where it is going (its footprint at the target centre)."""
        e_y, w = z[1].copy(), self.sc.width.astype(float).copy()
        ch = np.isfinite(self.lc_to)
        if ch.any():
            lo = np.minimum(z[1][ch], self.lc_to[ch]) - 0.5 * w[ch]
            hi = np.maximum(z[1][ch], self.lc_to[ch]) + 0.5 * w[ch]
            e_y[ch], w[ch] = 0.5 * (lo + hi), hi - lo
        return e_y, w

    def _bands(self):
        """Each driver's band: its lane, both lanes while it changes."""
        half = 0.5 * self.sc.lane_width
        lo, hi = self.home - half, self.home + half
        ch = np.isfinite(self.lc_to)
        lo[ch] = np.minimum(lo[ch], self.lc_to[ch] - half)
        hi[ch] = np.maximum(hi[ch], self.lc_to[ch] + half)
        return lo, hi

    # -- the step ---------------------------------------------------------------------

    def decide(self, t, z, u, kappa):
        p = self.p
        self._remember(z, u)
        self._advance_errors()
        self._finish_lane_changes(t)
        e_app, w_app = self._apparent(z)
        want = self._wanted(z, e_app, w_app)
        emergency = want < -p.emergency_decel
        jerk = np.where(emergency, p.emergency_jerk, p.jerk) * self.dt
        a = np.clip(want, u[0] - jerk, u[0] + jerk)
        a = np.maximum(a, -self.max_brake)
        if p.lane_changes:
            self._start_lane_changes(t, z, u, e_app, w_app)
        return a, self._steer(t, z, kappa)

    def _wanted(self, z, e_app, w_app):
        """The acceleration each driver wants [m/s^2]: EIDM on what it perceives of the
        ``anticipation`` nearest vehicles ahead in its band, the most critical of them
        (module docstring). Every (driver, j-th vehicle ahead) pair in one evaluation."""
        sc = self.sc
        band_lo, band_hi = self._bands()
        ahead, _ = geometry.leaders_ahead(z[0], e_app, w_app, sc.length, band_lo, band_hi,
                                          self.p.anticipation)
        k, n = ahead.shape
        v, v_l, gap, a_l = np.empty(k * n), np.empty(k * n), np.empty(k * n), np.empty(k * n)
        _perceive(ahead, np.ascontiguousarray(z[0]), np.ascontiguousarray(z[3]),
                  np.asarray(sc.length, float), self.dr.reaction, self.back_i, self.back_f,
                  self._ring, self._head, self._stored, self.w, self.p.distance_error,
                  self.p.speed_error, v, v_l, gap, a_l)
        a, b, s0, T, v0 = self._pair_fields(k)  # noqa: N806 (the model's names)
        acc = eidm_into(v, v_l, gap, a_l, a, b, s0, T, v0, self.dr.delta, self.dr.c,
                        np.empty(k * n))
        return np.min(acc.reshape(k, n), axis=0)

    def _steer(self, t, z, kappa):
        y_ref = self.home.copy()
        psi_ref = np.zeros_like(y_ref)
        curv = np.zeros_like(y_ref)
        gy, gpsi = np.full_like(y_ref, self.gains[0]), np.full_like(y_ref, self.gains[1])
        ch = np.isfinite(self.lc_to)
        if ch.any():
            T = self.dr.lc_duration[ch]
            frac, rate, acc = quintic((t - self.lc_t0[ch]) / T)
            span = self.lc_to[ch] - self.lc_from[ch]
            v = np.maximum(z[3][ch], LC_PATH_V_MIN)
            y_ref[ch] = self.lc_from[ch] + span * frac
            psi_ref[ch] = np.arctan2(span * rate / T, v)
            curv[ch] = span * acc / T**2 / v**2
            gy[ch], gpsi[ch] = self.p.lc_gain_y, self.p.lc_gain_psi
        return lane_keeping_steer(z, kappa, self.sc.wheelbase, y_ref, gy, gpsi, psi_ref, curv)

    def _finish_lane_changes(self, t):
        done = np.isfinite(self.lc_to) & (t - self.lc_t0 >= self.dr.lc_duration)
        self.home[done] = self.lc_to[done]
        self.lc_from[done] = self.lc_to[done] = self.lc_t0[done] = np.nan

    def _start_lane_changes(self, t, z, u, e_app, w_app):
        """MOBIL for every driver that may change now, towards the other lane."""
        sc, p = self.sc, self.p
        step = int(round(t / self.dt))
        free = (self.npc & ~np.isfinite(self.lc_to) & ((step + self.phase) % self.period == 0)
                & (t - self.last_change >= p.lc_cooldown)
                & (np.abs(z[1] - self.home) < SETTLED_Y) & (z[3] >= p.lc_min_speed))
        if not free.any():
            return
        go, gain, lead_n, fol_n = mobil_decisions(z, u, e_app, w_app, self.home, sc,
                                                  self.dr, p, free)
        # One change a step, the most worthwhile: the others decide again next step, when
        # they see it under way (two drivers would otherwise take the same gap at once).
        if go.any():
            i = int(np.argmax(np.where(go, gain, -np.inf)))
            target = other_lane(self.home[i], sc.lanes)
            self.lc_from[i], self.lc_to[i], self.lc_t0[i] = z[1][i], target, t
            self.last_change[i] = t
            self.changes.append({"t": round(float(t), 6), "row": int(i),
                                 "from": float(self.home[i]), "to": float(target),
                                 "leader": int(lead_n[i]), "follower": int(fol_n[i])})

    def suspend(self, rows):
        self.npc[rows] = False

    def release(self, rows, z):
        self.npc[rows] = True
        self.home[rows] = nearest_lane(z[1][rows], self.sc.lanes)
        self.lc_from[rows] = self.lc_to[rows] = self.lc_t0[rows] = np.nan

    def report(self, ids):
        """The drivers' lane changes (:func:`~platoonlc.traffic.model.lane_change_report`)."""
        return lane_change_report(self.changes, ids, self.sc.is_cav)


def other_lane(centre, lanes: tuple[float, ...]):
    """The centre of the lane next to the one at ``centre`` [m] (a scene has two); a
    float for a float, an array for an array of centres."""
    c = np.asarray(centre, float)
    out = np.where(np.abs(c - lanes[0]) < np.abs(c - lanes[1]), lanes[1], lanes[0])
    return float(out) if out.ndim == 0 else out


def no_changes(n: int):
    """MOBIL's answer for ``n`` drivers none of which changes: (change False, incentive
    -inf, new leader -1, new follower -1) per driver."""
    return np.zeros(n, bool), np.full(n, -np.inf), np.full(n, -1, np.int64), \
        np.full(n, -1, np.int64)


def mobil_neighbours(s, e_app, w_app, home, sc: TrafficScene, me: np.ndarray):
    """MOBIL's neighbours of the drivers ``me``: (leader, gap) and (follower, gap) in the
    own lane, then in the other one, each per driver of ``me`` (-1 and inf: none).
    Followers are the leaders on the reversed road."""
    half = 0.5 * sc.lane_width
    home = np.asarray(home, float)
    target = other_lane(home, sc.lanes)
    own = (home - half, home + half)
    new = (target - half, target + half)
    lead_c, gap_c = geometry.leaders(s, e_app, w_app, sc.length, *own, rows=me)
    fol_c, gap_fc = geometry.leaders(-s, e_app, w_app, sc.length, *own, rows=me)
    lead_n, gap_n = geometry.leaders(s, e_app, w_app, sc.length, *new, rows=me)
    fol_n, gap_fn = geometry.leaders(-s, e_app, w_app, sc.length, *new, rows=me)
    return lead_c, gap_c, fol_c, gap_fc, lead_n, gap_n, fol_n, gap_fn


def mobil_decisions(z, u, e_app, w_app, home, sc: TrafficScene, dr: Drivers,
                    p: TrafficParams, free: np.ndarray):
    """MOBIL towards the other lane for the drivers ``free``: (change, incentive [m/s^2],
    new leader, new follower) per vehicle (-1: none; for a driver not free: no change, an
    incentive of -inf, no leader nor follower). The accelerations are EIDM's on the
    current state with each driver's own parameters (a CAV's: the nominal driver's); only
    the free drivers' are computed."""
    me = np.flatnonzero(free)
    go, gain, lead_out, fol_out = no_changes(z.shape[1])
    if me.size == 0:
        return go, gain, lead_out, fol_out
    s, v, a = z[0], z[3], u[0]
    length = sc.length
    lead_c, gap_c, fol_c, gap_fc, lead_n, gap_n, fol_n, gap_fn = mobil_neighbours(
        s, e_app, w_app, home, sc, me)
    # The driver now and after; the new follower now (behind the driver's new leader) and
    # after (behind the driver); the old follower now (behind the driver) and after
    # (behind the driver's old leader): one EIDM evaluation of all six, in that order.
    pairs = np.empty((9, 6 * me.size))
    _mobil_pairs(me, lead_c, gap_c, fol_c, gap_fc, lead_n, gap_n, fol_n, gap_fn, s, v, a,
                 np.asarray(length, float), dr.a, dr.b, dr.s0, dr.T, dr.v0, pairs)
    pv, pv_lead, pgap, pa_lead, pa, pb, ps0, pT, pv0 = pairs  # noqa: N806 (the model's T)
    acc = eidm_into(pv, pv_lead, pgap, pa_lead, pa, pb, ps0, pT, pv0, dr.delta, dr.c,
                    np.empty(6 * me.size))
    _mobil_choice(me, acc, lead_n, gap_n, fol_n, gap_fn, fol_c, v, dr.s0, dr.politeness,
                  float(p.accept_time), float(p.b_safe), float(p.threshold), go, gain,
                  lead_out, fol_out)
    return go, gain, lead_out, fol_out


# MOBIL's arithmetic around its EIDM evaluation, compiled (numba, cached on disk): as numpy
# expressions over the free drivers it cost about 250 us a decision step, nearly all of
# it the calls. Element by element with numpy's operations in numpy's order, the same
# numbers to the bit (tests/traffic/numpy_forms.py keeps the numpy form, and
# tests/traffic/test_human.py compares the two).


@numba.njit(cache=True)
def _bumper_gap(s, length, rear, front):
    """The bumper gap [m] of vehicle ``rear`` behind ``front`` (-1: none, inf)."""
    if front < 0:
        return np.inf
    return s[front] - s[rear] - 0.5 * (length[front] + length[rear])


@numba.njit(cache=True)
def _mobil_pairs(me, lead_c, gap_c, fol_c, gap_fc, lead_n, gap_n, fol_n, gap_fn, s, v, a,
                 length, da, db, ds0, dT, dv0, out):  # noqa: N803 (the model's name)
    """EIDM's inputs (rows of ``out``: v, v_lead, gap, a_lead and the fields a, b, s0, T,
    v0) of MOBIL's six accelerations per free driver ``me[q]``, at g * m + q for group g:
    the driver behind its leader now (0) and in the other lane (1); the new follower
    (itself where there is none) behind that leader (2) and behind the driver (3); the old
    follower (likewise) behind the driver (4) and behind the driver's old leader (5). A
    leader of -1 is a free road (gap inf); a gap "behind" is the bumper gap of the two."""
    m = me.size
    for g in range(6):
        for q in range(m):
            i = me[q]
            fn = fol_n[q] if fol_n[q] >= 0 else i
            fo = fol_c[q] if fol_c[q] >= 0 else i
            if g == 0:
                who, lead, gap = i, lead_c[q], gap_c[q]
            elif g == 1:
                who, lead, gap = i, lead_n[q], gap_n[q]
            elif g == 2:
                who, lead = fn, lead_n[q]
                gap = _bumper_gap(s, length, fn, lead)
            elif g == 3:
                who, lead, gap = fn, i, gap_fn[q]
            elif g == 4:
                who, lead, gap = fo, i, gap_fc[q]
            else:
                who, lead = fo, lead_c[q]
                gap = _bumper_gap(s, length, fo, lead)
            k = g * m + q
            has = lead >= 0
            out[0, k] = v[who]
            out[1, k] = v[lead] if has else v[who]
            out[2, k] = gap if has else np.inf
            out[3, k] = a[lead] if has else 0.0
            out[4, k], out[5, k], out[6, k] = da[who], db[who], ds0[who]
            out[7, k], out[8, k] = dT[who], dv0[who]


@numba.njit(cache=True)
def _mobil_choice(me, acc, lead_n, gap_n, fol_n, gap_fn, fol_c, v, ds0, politeness,
                  accept_time, b_safe, threshold, go, gain, lead_out, fol_out):
    """MOBIL's decision per free driver ``me[q]`` from the six accelerations ``acc`` of
    :func:`_mobil_pairs` (an absent follower's enter as 0): safe (the new follower brakes
    no harder than ``b_safe``, nor the driver, both gaps ones a driver accepts at
    ``accept_time``) and an incentive above ``threshold``."""
    m = me.size
    for q in range(m):
        i = me[q]
        has_n, has_o = fol_n[q] >= 0, fol_c[q] >= 0
        fn = fol_n[q] if has_n else i
        a_c, a_c_new = acc[q], acc[m + q]
        a_n, a_n_new = (acc[2 * m + q], acc[3 * m + q]) if has_n else (0.0, 0.0)
        a_o, a_o_new = (acc[4 * m + q], acc[5 * m + q]) if has_o else (0.0, 0.0)
        lag_ok = gap_fn[q] >= ds0[fn] + accept_time * v[fn]
        lead_ok = gap_n[q] >= ds0[i] + accept_time * v[i]
        safe = ((not has_n or (lag_ok and a_n_new >= -b_safe))
                and (lead_n[q] < 0 or lead_ok) and a_c_new >= -b_safe)
        gain[i] = a_c_new - a_c + politeness[i] * (a_n_new - a_n + a_o_new - a_o)
        go[i] = safe and gain[i] > threshold
        lead_out[i], fol_out[i] = lead_n[q], fol_n[q]
