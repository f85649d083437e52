"""All parameters of a run, in one place, validated once.

A :class:`Config` is a tree of frozen dataclasses. A TOML file overrides any field::

    [planner]
    horizon = 30
    [eidm]
    c = 0.99

An unknown section or field, or a value of the wrong type, raises :class:`ConfigError`
naming the field and the value.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import tomllib
import typing
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from platoonlc.errors import ConfigError, ConfigWarning
from platoonlc.fileio import read_utf8
from platoonlc.models.plant import PlantParams
from platoonlc.models.road import Road
from platoonlc.models.vehicle import VehicleParams
from platoonlc.scenarios.scene import MAX_CAVS, MIN_CAVS
from platoonlc.traffic.eidm import EIDMParams
from platoonlc.traffic.human import TrafficParams

#: Planner backends (see :mod:`platoonlc.planning.backends`).
SOLVERS = ("fast", "ipopt")
#: QP solvers of the fast backend (platoonlc.planning.hpipm)
QP_SOLVERS = ("auto", "native", "casadi")
#: The state set Z of e_y in LK and GR mode (``planner.lane_set``).
LANE_SETS = ("lane", "road")
#: Formation slots (``coordination.slot_formula``): the DESIGN-NOTES reading of eq. (Pi),
#: (n - i + 1) spacings ahead of the facilitator, or the formula as printed, (n - i) d_safe.
SLOT_FORMULAS = ("corrected", "printed")
#: Longest simulated time a run may ask for [s] (a run is about 0.1 s of CPU per second).
MAX_DURATION_S = 3600.0
#: Float fields for which +-inf means "no bound" (every other float must be finite).
INFINITE_OK = {"planner.heading_max", "vehicle.lat_accel_max", "vehicle.lat_jerk_max",
               "vehicle.steer_accel_max"}
#: What the safe-stopping rows assume (``planner.safe_distance``).
SAFE_DISTANCES = ("comfort", "rss")
#: Speed reference in GR mode (``coordination.gr_speed_ref``).
GR_SPEED_REFS = ("reference", "v_des")


#: The longest prediction horizon accepted [steps]: 20 s at the default step, five times
#: the default car's; beyond it one solve takes seconds and a run hours.
MAX_HORIZON = 400
#: planner.qp_tol_comp's range: from the QPs' other tolerances (1e-6) to the loosest one
#: measured in closed loop (docs/solver.md, session 27)
QP_TOL_COMP_RANGE = (1e-6, 1e-2)


@dataclass(frozen=True)
class PlannerParams:
    """MPC path planner of eq. (6) (paper, Table 2, "Planner Parameters").

    Attributes:
        horizon: prediction horizon N [steps].
        dt: sampling time of the planner [s], always ``simulation.dt`` in a
            :class:`Config` (a configuration file sets ``[simulation] dt``, which the
            planner takes along).
        c_s: linear cost of the ACC slack [1/m] (paper: 20). 1000 here: an exact penalty,
            above the multipliers the gap-regulation and speed terms put on the ACC rows,
            so a CAV uses slack only where d_safe cannot be kept at all. With 20 a follower
            in GR drove into the OL car ahead of its slot (36 of 200 synthetic runs had a
            collision).
        c_s_quad: quadratic cost of the ACC slack [1/m^2]. Not in the paper: with the
            paper's c_s alone the speed-tracking cost outweighs the slack whenever v_des is
            well above the leader's speed, and the CAV drives through its leader.
        c_s_terminal: linear cost of the slack of the terminal safe-stopping row [1/m]
            (not in the paper). Relaxing that row lets every stage of the plan move forward,
            so its multiplier can reach the sum of the stage multipliers: with c_s there, a
            follower in GR far behind its slot took 5 m of terminal slack and drove on at
            a_max into a slow car ahead. 40 000 = N x c_s. (Implemented by scaling that
            slack variable, so the QP's cost gradient stays c_s.)
        safe_stop_now: keep the brake-now row (not in the paper): after this step the CAV
            can still stop, braking at terminal_brake, behind every leader of its lane that
            starts braking at terminal_brake now (the first ACC row bounds
            s_1 + v_1^2 / (2 b_term)). The paper's rows use only the leaders' predicted
            motion, so a leader that changes its plan to hard braking (a CAV whose
            facilitator aborted, an NPC reacting to a cut-in) left its follower too close:
            the chain collisions of the synthetic benchmark. False gives the paper's rows.
        terminal_brake: deceleration b_term of the terminal safe-stopping condition on the
            last ACC row [m/s^2] (not in the paper; see docs/deviations).
        brake_jerk: jerk j with which the CAV builds its braking up in the two
            safe-stopping rows [m/s^3] (models.vehicle.stopping_distance). 0: braking at
            once, in every preset (docs/deviations.md#braking-ramp measures 2 with the realistic
            preset).
        safe_distance: what the two safe-stopping rows assume: ``comfort`` (the CAV and
            every leader brake at terminal_brake, at once) or ``rss`` (the rule of
            Shalev-Shwartz, Shammah and Shashua 2017: the CAV responds after
            response_time, accelerating meanwhile at its planned acceleration, then brakes
            at rss_brake, its guaranteed emergency braking; every leader may brake at its
            worst case from now, an NPC at simulation.npc_max_brake, a CAV at aeb.decel).
        smooth_stop: brake no harder, at each stage, than the car can ease off from at its
            jerk bound j before it stops, |a_k| <= v_k j / |a_min| (a jerk-limited car that
            brakes at a_min to a standstill stops with a jolt; docs/deviations.md#smooth-stop).
        response_time: rho of the ``rss`` rows [s]: a control step plus the drive/brake
            actuator's lag (plant.tau_accel), after which the CAV's braking acts.
        rss_margin_s: the planner's ``rss`` rows take a response this much longer than
            response_time [s], while the emergency layer keeps response_time: a tightened
            constraint, so that what a plan could not foresee (a leader braking harder than
            it shared, or than it was predicted to) uses up the margin before it breaks
            the emergency layer's rule (docs/deviations.md#rss-margin).
        rss_brake: a_brake,min of the ``rss`` rows [m/s^2]: the braking the CAV guarantees
            after rho (its emergency layer, aeb.decel, brakes at least this hard).
        c_y: tracking weight of e_y [1/m] (enters squared, ||Q z||^2).
        c_psi: tracking weight of e_psi [1/rad].
        c_v: tracking weight of v [s/m].
        q_d: tracking weight of d in GR mode [1/m].
        r_a: input weight on a [s^2/m].
        r_delta: input weight on delta [1/rad].
        r_da: input-rate weight on a_k - a_{k-1} [s^2/m].
        r_ddelta: input-rate weight on delta_k - delta_{k-1} [1/rad].
        solver: planner backend: ``fast`` (real-time SQP iterations with HPIPM) or
            ``ipopt`` (the reference, solved to convergence); see
            :mod:`platoonlc.planning.backends`.
        qp_solver: the QP solver of the ``fast`` backend: ``native`` (HPIPM's C API with a
            BLASFEO built for AVX2/FMA, :mod:`platoonlc.planning.hpipm`), ``casadi``
            (CasADi's ``hpipm`` plugin), or ``auto``: native where it is built and the CPU
            runs it, else the plugin. Both solve the same QP; plans agree within the
            solver tolerance.
        codegen: the native QP path's data Functions generated as C and compiled
            (:mod:`platoonlc.planning.codegen`; cached per machine, a few seconds the first
            time); False: interpreted. The same numbers either way (runs of every preset
            checked to the byte, docs/solver.md), so it is on in every preset.
        qp_warm_start: the native QP path starts each CAV's QP from the multipliers and
            slacks of its last converged QP (its committed solves; trials start cold): 16 %
            fewer interior-point iterations on the built-in scene, 30-40 % on cruising
            synthetic scenes; a warm start that does not converge is solved again cold.
            Plans agree with the cold start's within the QP tolerance (docs/solver.md). On
            in the default preset.
        qp_tol_comp: the complementarity tolerance of the ``fast`` backend's QPs in LK and
            GR solves [-] (HPIPM's ``tol_comp``: every product of an inequality's
            multiplier and slack below it). Their stationarity, equality and inequality
            tolerances stay 1e-6, so a plan is as feasible as with 1e-6 throughout and
            only its optimality is looser (by at most the duality gap, the sum of those
            products). At 1e-3 the QPs of a passive run take about a third fewer
            interior-point iterations than at 1e-6. LC QPs keep 1e-6: whether one
            converges within its 30 iterations is LC_feasible's answer, and a looser
            tolerance would move it (docs/solver.md, session 27).
        max_iter: iteration limit of IPOPT [-].
        tol: convergence tolerance of IPOPT [-].
        rti_max_iter: most SQP steps of one ``fast`` solve [-]; a warm-started solve
            usually takes one (a real-time iteration).
        rti_tol: ``fast``: largest violation of the nonlinear constraints (dynamics,
            terminal ACC row) accepted after an SQP step [m, m/s or rad]; above it the
            solve takes another step.
        heading_max: bound on |e_psi| in LK and GR mode [rad] (not in the paper). Without it
            a CAV that must slow down faster than a_min allows (a facilitator opening its
            gap, a CAV squeezed behind its leader) "brakes" by weaving, since heading costs
            forward progress (cos e_psi); the weave grows until the lane bound makes the
            problem infeasible. 0.1 rad costs at most 0.5 % of forward speed. (Since the
            gap term counts the distance driven, not s, the bound rarely binds: see
            docs/deviations.md#gap-on-distance-driven.)
        rti_rescue: ``fast``: hand a solve that misses ``rti_tol`` after ``rti_max_iter``
            steps to IPOPT (started from the last iterate) instead of failing it.
        rti_rescue_qp: ``fast``: an LK or GR solve whose QP failed goes to the IPOPT rescue
            too (with rti_rescue): linearised at a lane change's warm start, an LK plan
            right after an abort can be infeasible in the QP and feasible in the NLP, and
            the CAV then drove its old, accelerating plan (synthetic-0022 of the
            hard-braking row). On in the default preset, off in the others.
        rti_rescue_margin: ``fast``: the rescue solves its problem with the e_y bounds of
            stages 1..N widened by this much [m] (0: as they are; 0.01 in the default
            preset, 0 in the others; docs/deviations.md#rescue-margin). Right after an
            aborted lane change the lateral funnel touches the turn-back rollout, the one
            feasible plan where it leaves the lane, and interior-point methods fail on
            such a set.
        rti_rescue_sqp: ``fast``: before IPOPT, the rescue runs this backend's SQP on its
            problem (the rescue margin's) to convergence, at most this many steps (0: IPOPT
            alone; 15 in the default preset). Where that converges within rti_tol of the
            problem's own bounds its plan is taken: on the 123 rescues of three synthetic
            scenes it finds IPOPT's plan (every variable within 0.036, median 9e-5) in 87
            of the 92 that IPOPT solves and none that IPOPT does not; its 123 attempts
            take 1.3 s of CPU, IPOPT 6.9 s on the 87 (docs/solver.md).
        rti_rescue_ipopt_iter: ``fast``: IPOPT's iteration limit in the rescue [-] (0:
            max_iter; 60 in the default preset). Of the rescues of three synthetic scenes
            that IPOPT solves, none takes more than 52 iterations; those it does not solve
            ran to max_iter at about 3 ms an iteration.
        safe_stop_terminal: the last ACC row counts the CAV's own braking distance at
            terminal_brake (and each leader's), so the plan ends in a state from which it can
            still stop (not in the paper; False gives the paper's row on s_N).
        gap_on_distance_driven: the GR gap term d = s_ref - sigma counts the distance
            driven along the lane (sigma) instead of the progress s (not in the paper;
            False gives d = s_ref - s, eqs. dk+1). With s, any heading bought lost progress,
            and GR plans wove left and right on alternate steps.
        track_lane_speed: track the speed along the lane, v cos e_psi (not in the paper;
            False tracks v, as eq. 6 does).
        lane_set: the state set Z of e_y in LK and GR mode: ``lane`` (the CAV's own lane,
            widened by the funnel of docs/deviations.md#lane-funnel) or ``road`` (the carriageway,
            the paper's "road boundaries").
        lc_terminal_steer: the LC terminal set also fixes delta_{N-1} to the steering that
            holds the TL centre line, atan(L kappa / (1 - kappa e_y,TL)) (0 on a straight
            road), which makes the terminal set an equilibrium (not in the paper).
    """

    horizon: int = 40
    dt: float = 0.05
    c_s: float = 1000.0
    c_s_quad: float = 100.0
    c_s_terminal: float = 40000.0
    safe_stop_now: bool = True
    terminal_brake: float = 3.0
    brake_jerk: float = 0.0
    safe_distance: str = "comfort"
    smooth_stop: bool = False
    response_time: float = 0.3
    rss_margin_s: float = 0.0
    rss_brake: float = 8.0
    c_y: float = 3.0
    c_psi: float = 3.0
    c_v: float = 2.0
    q_d: float = 3.0
    r_a: float = 1.0
    r_delta: float = 5.0
    r_da: float = 5.0
    r_ddelta: float = 50.0
    solver: str = "fast"
    qp_solver: str = "auto"
    codegen: bool = True
    qp_warm_start: bool = False
    qp_tol_comp: float = 1e-3
    max_iter: int = 100
    tol: float = 1e-6
    rti_max_iter: int = 10
    rti_tol: float = 0.05
    rti_rescue: bool = True
    rti_rescue_qp: bool = False
    rti_rescue_margin: float = 0.0
    rti_rescue_sqp: int = 0
    rti_rescue_ipopt_iter: int = 0
    heading_max: float = 0.1
    safe_stop_terminal: bool = True
    gap_on_distance_driven: bool = True
    track_lane_speed: bool = True
    lane_set: str = "lane"
    lc_terminal_steer: bool = True

    @property
    def rss(self) -> bool:
        """Whether the safe-stopping rows follow the RSS rule (``safe_distance``)."""
        return self.safe_distance == "rss"

    def __post_init__(self) -> None:
        if not 2 <= self.horizon <= MAX_HORIZON:
            raise ConfigError(f"planner.horizon must be in 2..{MAX_HORIZON}, "
                              f"got {self.horizon!r}")
        for f in ("dt", "terminal_brake", "heading_max", "rti_tol", "c_s_terminal"):
            if not getattr(self, f) > 0:
                raise ConfigError(f"planner.{f} must be > 0, got {getattr(self, f)!r}")
        if not self.brake_jerk >= 0:
            raise ConfigError(f"planner.brake_jerk must be >= 0, got {self.brake_jerk!r}")
        if self.safe_distance not in SAFE_DISTANCES:
            raise ConfigError(f"planner.safe_distance must be one of "
                              f"{', '.join(SAFE_DISTANCES)}, got {self.safe_distance!r}")
        for f, hi, unit in (("rti_rescue_margin", 0.5, " m"), ("rti_rescue_sqp", 100, " steps"),
                            ("rti_rescue_ipopt_iter", 10000, " iterations"),
                            ("rss_margin_s", 5, " s"), ("response_time", 5, " s")):
            if not 0 <= getattr(self, f) <= hi:
                raise ConfigError(f"planner.{f} must be in [0, {hi}]{unit}, "
                                  f"got {getattr(self, f)!r}")
        if not self.rss_brake > 0:
            raise ConfigError(f"planner.rss_brake must be > 0, got {self.rss_brake!r}")
        if self.lane_set not in LANE_SETS:
            raise ConfigError(f"planner.lane_set must be one of {', '.join(LANE_SETS)}, "
                              f"got {self.lane_set!r}")
        if self.solver not in SOLVERS:
            raise ConfigError(f"planner.solver must be one of {', '.join(SOLVERS)}, "
                              f"got {self.solver!r}")
        if self.qp_solver not in QP_SOLVERS:
            raise ConfigError(f"planner.qp_solver must be one of {', '.join(QP_SOLVERS)}, "
                              f"got {self.qp_solver!r}")
        if self.max_iter < 1:
            raise ConfigError(f"planner.max_iter must be >= 1, got {self.max_iter!r}")
        if not self.tol > 0:
            raise ConfigError(f"planner.tol must be > 0, got {self.tol!r}")
        lo, hi = QP_TOL_COMP_RANGE
        if not lo <= self.qp_tol_comp <= hi:
            raise ConfigError(f"planner.qp_tol_comp must be in [{lo:g}, {hi:g}], "
                              f"got {self.qp_tol_comp!r}")
        if self.rti_max_iter < 1:
            raise ConfigError(f"planner.rti_max_iter must be >= 1, got {self.rti_max_iter!r}")
        for f in ("c_s", "c_s_quad", "c_y", "c_psi", "c_v", "q_d", "r_a", "r_delta",
                  "r_da", "r_ddelta"):
            if getattr(self, f) < 0:
                raise ConfigError(f"planner.{f} must be >= 0, got {getattr(self, f)!r}")


@dataclass(frozen=True)
class PerceptionParams:
    """What a CAV makes of the others (``[perception]``): the safe distance it keeps and
    how it predicts the NPCs (:mod:`platoonlc.coordination.perception`, read by the
    coordinator when it builds each planner request).

    Attributes:
        d_gap: the fixed part of d_safe [m]; d_safe = d_gap + (L_self + L_other) / 2,
            which is 2 m + (l_f + l_r) between two CAVs as in Table 2.
        sigma2: variance of the NPC acceleration noise of eq. (3) [m^2/s^4].
        npc_lc_v_lat: lateral speed above which an NPC is taken to be changing lanes and
            predicted on sideways to the next lane's centre [m/s]; 0: every NPC keeps its
            lane, as eq. (3) (docs/deviations.md#npc-lc-prediction). A human lane change of
            3.8 m in 3-5 s moves sideways at up to 1.4-2.4 m/s; lane keepers at about 0.
        chance_risk: the risk level epsilon of the chance-constrained safety rows [-]: an
            NPC's predicted position enters the rows to a CAV ahead of it and behind it as
            its mean moved by z_(1-epsilon) times its standard deviation under eq. (3)
            (``sigma2``), so that each row holds with probability 1 - epsilon under the
            prediction's own noise; 0: the mean alone, as eq. (6)
            (docs/deviations.md#chance-constraints).
    """

    d_gap: float = 2.0
    sigma2: float = 0.2
    npc_lc_v_lat: float = 0.3
    chance_risk: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.chance_risk < 0.5:
            raise ConfigError(f"perception.chance_risk must be in [0, 0.5), got "
                              f"{self.chance_risk!r}")
        for f in ("d_gap", "sigma2", "npc_lc_v_lat"):
            if getattr(self, f) < 0:
                raise ConfigError(f"perception.{f} must be >= 0, got {getattr(self, f)!r}")


@dataclass(frozen=True)
class CoordinationParams:
    """Finite-state machines and lane-change bookkeeping (Table 1 and DESIGN-NOTES).

    Attributes:
        n_cavs: platoon size n [-].
        complete_tol_y: LC_complete: |e_y - TL centre| below this [m].
        complete_tol_psi: LC_complete: |e_psi| below this [rad].
        complete_tol_v_lat: LC_complete: |v sin e_psi| below this [m/s].
        slot_tol: r_satisfied: |d^i - d^i_des| below this [m].
        facilitator_margin: extra free space the facilitator opens beyond n d_safe [m]
            (d^1_des = n d_safe + margin; the paper's Table 1 calls d^1_des a *minimum*).
        slot_formula: ``corrected`` (follower i's slot is n - i + 1 spacings of d_safe +
            margin / n ahead of the facilitator, the DESIGN-NOTES reading) or ``printed``
            (eq. Pi as printed: (n - i) d_safe, which puts CAV n where the facilitator is).
        hold_slot_after_merge: a follower that has changed lanes holds its slot (GR) until
            LC_complete^P (the paper: LC -> LK at once).
        merge_front_to_back: a follower may start its lane change only when every follower
            ahead of it in the formation is in the TL or starts with it (the paper: any
            follower at its slot).
        gr_speed_ref: speed reference in GR mode: ``reference`` (the reference vehicle's
            speed) or ``v_des`` (the paper: the road's desired speed).
        hold_after_abort: after an aborted lane change, hold the lateral position while a
            car is alongside in the lane to return to (the paper returns at once).
        lc_ol_front: in LC mode keep the car ahead in the OL as a slacked constraint while
            the CAV is still in the OL (DESIGN-NOTES; the paper: the TL constraint only).
        simultaneous_followers: in the facilitator strategy, every follower still in the OL
            changes lanes at once whenever that is feasible, wherever it is (the baseline's
            move, for the superset property; the paper: only at the slots).
        keep_tl_after_crossing: a lane change that becomes infeasible once the CAV's centre
            is in the TL ends there, and the CAV keeps the TL (the paper: back to the OL,
            across the lane line again).
        front_over_plan: in LK and GR the vehicles ahead that bound a CAV are those in its
            lane and in the lateral band its previous plan sweeps, not only those its body
            overlaps now (a CAV turning back after an aborted lane change swings into the
            lane it left; the paper: the lane's).
        rear_safe_decel: a lane change may start only if no NPC behind the CAV in the TL
            would have to brake harder than this to stay d_safe behind the trial plan's
            last state, the safety criterion of MOBIL (Kesting, Treiber and Helbing 2007,
            b_safe = 4 m/s^2) [m/s^2]; 0 turns the check off (the paper: none).
        rear_accept_time: a lane change may start only if, wherever its trial plan's body
            is in the TL, every NPC behind it there keeps a bumper gap of at least
            eidm.s0 plus this many seconds of its predicted speed, the gap a human driver
            accepts behind itself (traffic.accept_time) [s]; 0 turns the check off (every
            preset; docs/deviations.md#rear-accept).
        lc_start_stop_safe: a lane change starts only if its trial plan keeps the brake-now
            row without slack: the CAV can still stop behind the car ahead in the lane it
            leaves (meant for a jerk-limited car, which cannot undo a lane change that
            first speeds up towards a slow leader; off in every preset, see
            docs/deviations.md#lc-start-stop-safe). False: slack allowed.
        lc_duration_s: length of the lane-change path tracked in LC mode [s]: from where
            and when the lane change starts, a minimum-jerk (quintic) path to the TL centre
            in this time, e_y and its heading being the LC mode's references at each stage;
            the terminal set (6g) still puts the plan in the TL at stage N. A 3.8 m lane
            change in T s peaks at 5.77 D / T^2 of lateral acceleration and takes 0.51 T
            from 10 to 90 % of the move. 0: the TL centre at every stage (the paper), which
            makes the lane change as fast as the limits allow.
        restart_after_s: after an aborted lane change a CAV makes no LC_feasible trial for
            this long, so that the plans of the others, which reacted over V2V to its lane
            change, have reacted to its abort too [s]; 0: at once (the paper).
        drop_plan_on_abort: an aborted lane change's plan is not the fallback: until a solve
            succeeds again, a CAV whose lane change was aborted holds its lane and brakes
            (the fallback without a plan) instead of driving on along the plan into the TL
            (on in the default preset; docs/deviations.md#drop-plan-on-abort).
        lc_keeps_slot: in the facilitator strategy a follower keeps regulating its slot
            (the GR mode's gap term, q_d) during its own lane change, so that it merges
            where its slot is, and one that merged behind the facilitator keeps its lane
            instead of holding a slot ahead of it (on in the default preset;
            docs/deviations.md#sequence-in-time). False: the LC mode tracks a speed only, as in
            the paper.
        sequence_from_crossing: in the facilitator strategy the sequence goes on as soon as
            the facilitator's centre has crossed into the TL, where keep_tl_after_crossing
            commits its lane change: the followers form up (LK -> GR, LC_complete^1 read as
            "committed") and the facilitator regulates its gap (the GR mode's gap term and
            speed reference) while it finishes its lateral move (on in the default preset;
            docs/deviations.md#sequence-in-time). False: only once its lane change is
            complete, as in the paper.
    """

    n_cavs: int = 3
    complete_tol_y: float = 0.2
    complete_tol_psi: float = 0.03
    complete_tol_v_lat: float = 0.3
    slot_tol: float = 1.5
    facilitator_margin: float = 3.0
    slot_formula: str = "corrected"
    hold_slot_after_merge: bool = True
    merge_front_to_back: bool = True
    gr_speed_ref: str = "reference"
    hold_after_abort: bool = True
    lc_ol_front: bool = True
    simultaneous_followers: bool = True
    keep_tl_after_crossing: bool = True
    front_over_plan: bool = True
    rear_safe_decel: float = 4.0
    rear_accept_time: float = 0.0
    restart_after_s: float = 0.25
    lc_start_stop_safe: bool = False
    lc_duration_s: float = 0.0
    drop_plan_on_abort: bool = False
    lc_keeps_slot: bool = False
    sequence_from_crossing: bool = False

    def __post_init__(self) -> None:
        if not MIN_CAVS <= self.n_cavs <= MAX_CAVS:
            raise ConfigError(f"coordination.n_cavs must be in {MIN_CAVS}..{MAX_CAVS}, "
                              f"got {self.n_cavs!r}")
        for f in ("complete_tol_y", "complete_tol_psi", "complete_tol_v_lat", "slot_tol"):
            if not getattr(self, f) > 0:
                raise ConfigError(f"coordination.{f} must be > 0, got {getattr(self, f)!r}")
        for f, allowed in (("slot_formula", SLOT_FORMULAS), ("gr_speed_ref", GR_SPEED_REFS)):
            if getattr(self, f) not in allowed:
                raise ConfigError(f"coordination.{f} must be one of {', '.join(allowed)}, "
                                  f"got {getattr(self, f)!r}")
        if self.facilitator_margin < 0:
            raise ConfigError(
                f"coordination.facilitator_margin must be >= 0, got {self.facilitator_margin!r}"
            )
        if not 0 <= self.restart_after_s <= MAX_DURATION_S:
            raise ConfigError(f"coordination.restart_after_s must be in [0, "
                              f"{MAX_DURATION_S:g}] s, got {self.restart_after_s!r}")
        if not 0 <= self.lc_duration_s <= MAX_DURATION_S:
            raise ConfigError(f"coordination.lc_duration_s must be in [0, "
                              f"{MAX_DURATION_S:g}] s, got {self.lc_duration_s!r}")
        if not 0 <= self.rear_accept_time <= 5.0:
            raise ConfigError(f"coordination.rear_accept_time must be in [0, 5] s, "
                              f"got {self.rear_accept_time!r}")
        if not self.rear_safe_decel >= 0:
            raise ConfigError(
                f"coordination.rear_safe_decel must be >= 0, got {self.rear_safe_decel!r}"
            )


@dataclass(frozen=True)
class SimulationParams:
    """Closed-loop simulation.

    Attributes:
        duration: simulated time [s] (paper: 25 s).
        dt: integration step [s] (paper: 20 Hz), the planner's sampling time too.
        npc_max_brake: physical braking limit of an NPC [m/s^2] (> 0); EIDM output is
            clipped at -npc_max_brake.
        npc_lateral_gain: NPC lane-keeping steering gain on e_y error [rad/m].
        npc_heading_gain: NPC lane-keeping steering gain on e_psi [rad/rad].
        seed: seed of the random generator (NPC noise, if any; scene draws).
        npc_accel_noise: standard deviation of a white acceleration noise added to every
            NPC's EIDM output [m/s^2]; 0 keeps NPCs deterministic.
        stop_when_complete_s: end the run this long after the platoon completed [s]
            (negative: always run the full duration).
        reversal_threshold: smallest swing of a CAV's acceleration that counts as a
            reversal in the comfort figures [m/s^2] (:mod:`platoonlc.simulation.comfort`).
        steer_reversal_threshold: the same for the steering angle [rad].
        chatter_window: a reversal this soon after the previous one counts as input
            chatter [s] (traffic makes a CAV reverse in seconds, chatter at every step).
        stop_at_collision: end the run at its first collision (bodies cannot drive
            through each other); False runs on and counts every colliding pair.
    """

    duration: float = 25.0
    dt: float = 0.05
    npc_max_brake: float = 9.0
    npc_lateral_gain: float = 0.05
    npc_heading_gain: float = 0.5
    seed: int = 0
    npc_accel_noise: float = 0.0
    stop_when_complete_s: float = -1.0
    reversal_threshold: float = 0.2
    steer_reversal_threshold: float = 0.005
    chatter_window: float = 0.25
    stop_at_collision: bool = True

    def __post_init__(self) -> None:
        for f in ("reversal_threshold", "steer_reversal_threshold", "chatter_window"):
            if not getattr(self, f) > 0:
                raise ConfigError(f"simulation.{f} must be > 0, got {getattr(self, f)!r}")
        if not 0 < self.duration <= MAX_DURATION_S:
            raise ConfigError(f"simulation.duration must be in (0, {MAX_DURATION_S:g}] s, "
                              f"got {self.duration!r}")
        if self.seed < 0:
            raise ConfigError(f"simulation.seed must be >= 0, got {self.seed!r}")
        if not self.dt > 0:
            raise ConfigError(f"simulation.dt must be > 0, got {self.dt!r}")
        if round(self.duration / self.dt) < 1:
            raise ConfigError(f"simulation.duration ({self.duration!r} s) must be at least "
                              f"one step of simulation.dt ({self.dt!r} s)")
        if not self.npc_max_brake > 0:
            raise ConfigError(
                f"simulation.npc_max_brake must be > 0, got {self.npc_max_brake!r}"
            )
        if self.npc_accel_noise < 0:
            raise ConfigError(
                f"simulation.npc_accel_noise must be >= 0, got {self.npc_accel_noise!r}"
            )


@dataclass(frozen=True)
class FaultParams:
    """Faults injected into a run (all off by default; docs/faults.md).

    Attributes:
        v2v_latency_steps: a plan broadcast at step k reaches the other CAVs at step
            k + 1 + this (0: the next step, the ideal channel) [steps of dt].
        v2v_loss: probability that a broadcast plan is lost [-]; a receiver then keeps the
            last plan it received, shifted by its age (as for any plan).
        sense_pos_sigma: standard deviation of the Gaussian error on every NPC position the
            CAVs perceive, drawn anew each step [m].
        sense_speed_sigma: the same on every perceived NPC speed [m/s] (speeds stay >= 0).
        hard_brake_events: number of hard-braking events in a run [-]: at a random time an
            NPC ahead of or beside the platoon brakes at ``hard_brake_decel`` for
            ``hard_brake_duration`` (or until it stops), whatever the EIDM says.
        hard_brake_decel: deceleration of such an event [m/s^2] (at most
            simulation.npc_max_brake).
        hard_brake_duration: length of such an event [s].
    """

    v2v_latency_steps: int = 0
    v2v_loss: float = 0.0
    sense_pos_sigma: float = 0.0
    sense_speed_sigma: float = 0.0
    hard_brake_events: int = 0
    hard_brake_decel: float = 9.0
    hard_brake_duration: float = 2.0

    def __post_init__(self) -> None:
        if self.v2v_latency_steps < 0:
            raise ConfigError(f"faults.v2v_latency_steps must be >= 0, "
                              f"got {self.v2v_latency_steps!r}")
        if not 0.0 <= self.v2v_loss < 1.0:
            raise ConfigError(f"faults.v2v_loss must be in [0, 1), got {self.v2v_loss!r}")
        for name in ("sense_pos_sigma", "sense_speed_sigma"):
            if getattr(self, name) < 0:
                raise ConfigError(f"faults.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.hard_brake_events < 0:
            raise ConfigError(f"faults.hard_brake_events must be >= 0, "
                              f"got {self.hard_brake_events!r}")
        if not self.hard_brake_decel > 0:
            raise ConfigError(f"faults.hard_brake_decel must be > 0, "
                              f"got {self.hard_brake_decel!r}")
        if not self.hard_brake_duration > 0:
            raise ConfigError(f"faults.hard_brake_duration must be > 0, "
                              f"got {self.hard_brake_duration!r}")

    @property
    def active(self) -> bool:
        """Whether any fault is on."""
        return bool(self.v2v_latency_steps or self.v2v_loss or self.sense_pos_sigma
                    or self.sense_speed_sigma or self.hard_brake_events)

    def describe(self) -> str:
        """The faults that are on, in words ("none" when none is), for reports."""
        parts = []
        if self.v2v_latency_steps:
            parts.append(f"V2V latency {self.v2v_latency_steps} steps")
        if self.v2v_loss:
            parts.append(f"V2V loss {self.v2v_loss:g}")
        if self.sense_pos_sigma or self.sense_speed_sigma:
            parts.append(f"perception noise {self.sense_pos_sigma:g} m, "
                         f"{self.sense_speed_sigma:g} m/s")
        if self.hard_brake_events:
            parts.append(f"{self.hard_brake_events} hard braking at "
                         f"{self.hard_brake_decel:g} m/s² for {self.hard_brake_duration:g} s")
        return "; ".join(parts) or "none"


@dataclass(frozen=True)
class EmergencyBrakeParams:
    """Automatic emergency braking (AEB) of the CAVs: a safety layer under the planner,
    off by default (the paper has none; docs/faults.md).

    While on, a CAV whose time-to-collision with the vehicle ahead of it (any vehicle whose
    footprint overlaps the CAV's own lateral extent) falls below ``ttc_s``, or whose leader
    brakes so hard that stopping behind it needs more than ``-vehicle.a_min``, brakes at
    ``decel`` whatever its planner commands (reached at ``jerk``), until it is no longer
    closing in on that vehicle (:mod:`platoonlc.simulation.safety`). The planner then
    resumes from the nearest input it may command itself.

    Attributes:
        enabled: whether the layer acts [-].
        ttc_s: time-to-collision that triggers it [s] (> 0).
        decel: its braking [m/s^2] (> 0, at least the planner's -vehicle.a_min): the
            car's physical limit, not the comfort bound the planner keeps.
        jerk: how fast its braking builds up [m/s^3] (> 0): the brake actuator, not the
            planner's rate bound (40: from the planner's -3 to -9 m/s^2 in 0.15 s, an
            assumption of this package, not a measured figure).
    """

    enabled: bool = False
    ttc_s: float = 1.5
    decel: float = 9.0
    jerk: float = 40.0

    def __post_init__(self) -> None:
        if not self.ttc_s > 0:
            raise ConfigError(f"aeb.ttc_s must be > 0, got {self.ttc_s!r}")
        if not self.decel > 0:
            raise ConfigError(f"aeb.decel must be > 0, got {self.decel!r}")
        if not self.jerk > 0:
            raise ConfigError(f"aeb.jerk must be > 0, got {self.jerk!r}")


@dataclass(frozen=True)
class Config:
    """Every parameter of a run."""

    vehicle: VehicleParams = field(default_factory=VehicleParams)
    road: Road = field(default_factory=Road)
    eidm: EIDMParams = field(default_factory=EIDMParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    coordination: CoordinationParams = field(default_factory=CoordinationParams)
    simulation: SimulationParams = field(default_factory=SimulationParams)
    faults: FaultParams = field(default_factory=FaultParams)
    aeb: EmergencyBrakeParams = field(default_factory=EmergencyBrakeParams)
    plant: PlantParams = field(default_factory=PlantParams)
    traffic: TrafficParams = field(default_factory=TrafficParams)

    def __post_init__(self) -> None:
        if abs(self.planner.dt - self.simulation.dt) > 1e-12:
            raise ConfigError(
                f"planner.dt ({self.planner.dt}) must equal simulation.dt ({self.simulation.dt})"
            )
        if self.faults.hard_brake_decel > self.simulation.npc_max_brake:
            raise ConfigError(f"faults.hard_brake_decel ({self.faults.hard_brake_decel}) must "
                              f"not exceed simulation.npc_max_brake "
                              f"({self.simulation.npc_max_brake})")
        if self.planner.rss and self.aeb.decel < self.planner.rss_brake:
            raise ConfigError(f"aeb.decel ({self.aeb.decel}) must be at least the braking "
                              f"the rss rows count on, planner.rss_brake "
                              f"({self.planner.rss_brake})")
        if self.aeb.decel < -self.vehicle.a_min:
            raise ConfigError(f"aeb.decel ({self.aeb.decel}) must be at least the planner's "
                              f"braking -vehicle.a_min ({-self.vehicle.a_min})")

    def worst_case_brake(self, is_cav):
        """How hard a vehicle may brake at worst [m/s^2] (RSS's a_brake,max of a leader):
        a CAV at its emergency braking ``aeb.decel``, a human driver at
        ``simulation.npc_max_brake``; ``is_cav`` a bool or an array of them."""
        return np.where(is_cav, self.aeb.decel, self.simulation.npc_max_brake)

    def replace(self, **sections) -> Config:
        """A copy with whole sections replaced (``cfg.replace(planner=...)``); a new
        ``simulation`` section takes the planner's step along (one step for both)."""
        sim = sections.get("simulation")
        if sim is not None and "planner" not in sections:
            sections["planner"] = dataclasses.replace(self.planner, dt=sim.dt)
        return dataclasses.replace(self, **sections)

    def to_dict(self) -> dict:
        """Plain nested dict of every field (for summary.json)."""
        return dataclasses.asdict(self)


def _coerce(section: str, name: str, value, typ):
    """Check a TOML value against a dataclass field type; ints are accepted as floats."""
    where = f"{section}.{name}"
    if typ is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"config field {where} must be a number, got {value!r}")
        if math.isnan(value) or (math.isinf(value) and where not in INFINITE_OK):
            raise ConfigError(f"config field {where} must be a finite number, got {value!r}")
        return float(value)
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config field {where} must be an integer, got {value!r}")
        return value
    if typ is str:
        if not isinstance(value, str):
            raise ConfigError(f"config field {where} must be a string, got {value!r}")
        return value
    if typ is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config field {where} must be true or false, got {value!r}")
        return value
    raise ConfigError(f"config field {where} has an unsupported type")  # pragma: no cover


#: Fields filed elsewhere in session 15 (CHANGELOG): (old section, name) -> new section.
#: The old names are read, with a warning, until the next release.
MOVED_FIELDS = {("planner", "d_gap"): "perception", ("planner", "sigma2"): "perception",
                ("planner", "npc_lc_v_lat"): "perception",
                ("planner", "chance_risk"): "perception", ("planner", "dt"): "simulation"}


def _file_moved(data: dict) -> dict:
    """``data`` with the fields of :data:`MOVED_FIELDS` under their new sections (a
    ConfigWarning for each; a ConfigError where the old and the new name disagree)."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for (old, name), new in MOVED_FIELDS.items():
        section = out.get(old)
        if not isinstance(section, dict) or name not in section:
            continue
        value = section.pop(name)
        target = out.setdefault(new, {})
        if not isinstance(target, dict):
            continue  # reported as a section that is not a table
        if name in target and target[name] != value:
            raise ConfigError(f"config field {old}.{name} = {value!r} is {new}.{name} now, "
                              f"which the file sets to {target[name]!r}")
        target[name] = value
        warnings.warn(f"config field {old}.{name} is {new}.{name} now (the old name is read "
                      f"until the next release)", ConfigWarning, stacklevel=3)
    return out


def apply_overrides(cfg: Config, data: dict) -> Config:
    """Return ``cfg`` with the fields of the nested dict ``data`` overridden."""
    if not isinstance(data, dict):
        raise ConfigError("config must be a table of sections")
    data = _file_moved(data)
    sections = {}
    for section, values in data.items():
        if section not in {f.name for f in dataclasses.fields(Config)}:
            raise ConfigError(f"unknown config section {section!r}")
        if not isinstance(values, dict):
            raise ConfigError(f"config section {section!r} must be a table, got {values!r}")
        current = getattr(cfg, section)
        hints = typing.get_type_hints(type(current))
        known = {f.name for f in dataclasses.fields(current)}
        changes = {}
        for name, value in values.items():
            if name not in known:
                raise ConfigError(f"unknown config field {section}.{name} = {value!r}")
            changes[name] = _coerce(section, name, value, hints[name])
        sections[section] = dataclasses.replace(current, **changes)
    if "simulation" in sections:  # the planner takes the step along (planner.dt)
        sections["planner"] = dataclasses.replace(sections.get("planner", cfg.planner),
                                                  dt=sections["simulation"].dt)
    return cfg.replace(**sections)


#: Shipped presets (``--preset NAME``), each a TOML file of :mod:`platoonlc.presets` over
#: :class:`Config`, except ``per-step``, which is :class:`Config` as it is (the base every
#: preset overlays: Table 2 with its rate bounds read per step, and the project's additions
#: to the paper). ``default`` is the car a vehicle engineer would accept (docs/presets.md).
PRESETS = ("default", "per-step", "paper", "realistic")
#: The preset that is :class:`Config` itself.
BASE_PRESET = "per-step"


def preset_config(name: str = "default") -> Config:
    """The configuration of the preset ``name`` (see :data:`PRESETS`); without a name, the
    default car."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose from {', '.join(PRESETS)}")
    if name == BASE_PRESET:
        return Config()
    text = importlib.resources.files("platoonlc.presets").joinpath(f"{name}.toml").read_text(
        encoding="utf-8")
    return apply_overrides(Config(), tomllib.loads(text))


def config_toml(cfg: Config) -> str:
    """Every field of ``cfg`` as TOML, one table per section (``platoonlc config``), as a
    file that loads back to ``cfg`` (``planner.dt`` is not a file's: simulation.dt)."""
    data = cfg.to_dict()
    del data["planner"]["dt"]
    return tomli_w.dumps(data)


def load_config(path: str | Path | None, base: Config | None = None) -> Config:
    """Read a TOML file over ``base`` (default: the defaults, :class:`Config`)."""
    cfg = base or Config()
    if path is None:
        return cfg
    p = Path(path)
    text = read_utf8(p, ConfigError, "config file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {p} is not valid TOML: {exc}") from None
    return apply_overrides(cfg, data)
