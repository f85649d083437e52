"""The coordination itself: FSM inputs, virtual vehicles, V2V, the passive consensus, and
the paper's central claim in closed loop."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import Config, preset_config
from platoonlc.coordination import requests as requests_module
from platoonlc.coordination.coordinator import Coordinator
from platoonlc.coordination.perception import Snapshot, d_safe, predict_all
from platoonlc.coordination.v2v import V2VBus
from platoonlc.planning.mpc import Mode
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import Simulation, simulate

CFG = Config()
N, DT = CFG.planner.horizon, CFG.planner.dt
TL = CFG.road.tl_offset
L_CAR, L_NPC = 4.47, 4.5


def snapshot(cavs, npcs) -> Snapshot:
    """CAVs (rows 0..n-1, front-most first) then NPCs; each (s, e_y, v)."""
    rows = list(cavs) + list(npcs)
    n = len(rows)
    arr = np.array(rows, float)
    return Snapshot(s=arr[:, 0], e_y=arr[:, 1], e_psi=np.zeros(n), v=arr[:, 2],
                    a=np.zeros(n), delta=np.zeros(n),
                    length=np.array([L_CAR] * len(cavs) + [L_NPC] * len(npcs)),
                    width=np.array([2.0] * len(cavs) + [1.9] * len(npcs)),
                    is_cav=np.array([True] * len(cavs) + [False] * len(npcs)),
                    cav_index=np.array(list(range(1, len(cavs) + 1)) + [0] * len(npcs)))


def prediction(coord, snap, step=0):
    return predict_all(snap, coord.bus, step, N, DT, CFG.road, CFG.perception.sigma2)


PLATOON = [(100.0, 0.0, 10.0), (93.0, 0.0, 10.0), (86.0, 0.0, 10.0)]


def test_gap_target_of_the_facilitator_is_the_nearer_leader_in_either_lane():
    coord = Coordinator("facilitator", CFG, [0, 1, 2], 15.0)
    f = coord.agents[0]
    # Facilitator in the TL; NPC 3 ahead in the OL at 125 m, NPC 4 ahead in the TL at 140 m.
    snap = snapshot([(100.0, TL, 10.0), (93.0, 0.0, 10.0), (86.0, 0.0, 10.0)],
                    [(125.0, 0.0, 9.0), (140.0, TL, 9.0), (70.0, TL, 9.0)])
    ref, d_des = coord.requests.gap_target(f, snap, prediction(coord, snap))
    assert ref == 3
    m = CFG.coordination.facilitator_margin / 3
    expected = coord.front_offset + float(d_safe(CFG.perception.d_gap, L_CAR, L_NPC)) + m
    assert d_des == pytest.approx(expected)
    assert d_des == pytest.approx(3 * (CFG.perception.d_gap + L_CAR) + 3 * m, abs=0.05)
    # Every other CAV regulates its gap to the facilitator, at its own slot.
    for b in coord.agents[1:]:
        assert coord.requests.gap_target(b, snap, prediction(coord, snap)) == (0, coord.slot_offset[
            b.index])
    # No NPC ahead in either lane: no reference.
    alone = snapshot([(100.0, TL, 10.0), (93.0, 0.0, 10.0), (86.0, 0.0, 10.0)],
                     [(70.0, TL, 9.0)])
    assert coord.requests.gap_target(f, alone, prediction(coord, alone)) == (-1, 0.0)


def test_r_satisfied_within_the_slot_tolerance():
    coord = Coordinator("facilitator", CFG, [0, 1, 2], 15.0)
    tol = CFG.coordination.slot_tol
    c3 = coord.agents[2]
    slot = 100.0 - coord.slot_offset[3]  # CAV 3's slot: ahead of the facilitator
    for ds, ok in ((0.0, True), (0.9 * tol, True), (-0.9 * tol, True), (1.1 * tol, False),
                   (-1.1 * tol, False)):
        snap = snapshot([(100.0, TL, 10.0), (120.0, 0.0, 10.0), (slot + ds, 0.0, 10.0)], [])
        assert coord.r_satisfied(c3, snap) is ok, ds


def test_virtual_vehicles_of_a_group_enter_each_others_tl_constraints():
    coord = Coordinator("passive", CFG, [0, 1, 2], 15.0)
    snap = snapshot(PLATOON, [(60.0, TL, 10.0)])
    pred = prediction(coord, snap)
    c2 = coord.agents[1]
    # Alone, CAV 2 sees only the NPC in the TL; changing with CAVs 1 and 3, their virtual
    # vehicles (projections onto the TL) bound its lane change too.
    assert list(coord.requests.tl_occupants(c2, snap, pred, set())) == [3]
    assert sorted(coord.requests.tl_occupants(c2, snap, pred, {1, 2, 3})) == [0, 2, 3]
    req = coord.requests.request(c2, Mode.LC, snap, pred, {1, 2, 3})
    ds = float(d_safe(CFG.perception.d_gap, L_CAR, L_CAR))
    assert req.tl_ub[0] == pytest.approx(100.0 - ds)  # CAV 1 ahead
    assert req.tl_lb[0] == pytest.approx(86.0 + ds)  # CAV 3 behind


def test_the_lc_pre_check_reads_the_corridor_of_the_lc_request(monkeypatch):
    coord = Coordinator("passive", CFG, [0, 1, 2], 15.0)
    veh = CFG.vehicle
    t = DT * np.arange(1, N + 1)
    # TL traffic at 60 m (open for every CAV), and from 70 m to 125 m (closed for some).
    for npcs in ([(60.0, TL, 10.0)], [(70.0, TL, 10.0), (125.0, TL, 9.0), (97.0, TL, 10.0)]):
        snap = snapshot(PLATOON, npcs)
        pred = prediction(coord, snap)
        coord.requests.begin(0)  # a new snapshot: its occupancy cache starts empty
        for a in coord.agents:
            for group in (set(), {1, 2, 3}):
                req = coord.requests.request(a, Mode.LC, snap, pred, group)
                lb, ub, (s0, v0) = req.tl_lb[1:], req.tl_ub[1:], req.z0[[0, 3]]
                expect = bool(np.all(lb <= ub)
                              and np.all(s0 + v0 * t + 0.5 * veh.a_max * t**2 >= lb)
                              and np.all(s0 + np.maximum(v0 * t + 0.5 * veh.a_min * t**2, 0)
                                         <= ub))
                assert coord.requests.corridor_open(a, snap, pred, group) is expect
    # A closed corridor is answered without building the trial's request.
    built = []
    request = coord.requests.request
    monkeypatch.setattr(coord.requests, "request",
                        lambda *args, **kw: built.append(args[1]) or request(*args, **kw))
    snap = snapshot(PLATOON, [(97.0, TL, 10.0)])  # beside CAV 1 and 2: closed for them
    coord.requests.begin(0)
    out, solved = coord.group_trial(coord.agents, snap, prediction(coord, snap), True)
    assert out == {1: None, 2: None, 3: None} and solved == set() and built == []
    assert [a.stats.prechecks_rejected for a in coord.agents][:2] == [1, 1]


def test_v2v_prediction_is_the_shifted_plan_anchored_at_the_measured_position():
    bus = V2VBus()
    n = 10
    s_now, v_now = 50.0, 8.0
    # Without a plan: constant speed, lane kept.
    s, e_y, v = bus.prediction(1, 0, n, DT, s_now, 0.3, v_now)
    np.testing.assert_allclose(s, s_now + v_now * DT * np.arange(n + 1))
    assert np.all(e_y == 0.3) and np.all(v == v_now)
    # A plan made two steps ago: shifted by two stages, anchored at s_now, extended at the
    # speed of its last state past its end.
    k = np.arange(n + 1)
    plan = np.column_stack([40.0 + 10.0 * DT * k, np.linspace(0.0, TL, n + 1), np.zeros(n + 1),
                            10.0 + 0.1 * k])
    bus.publish(2, 5, plan)
    s, e_y, v = bus.prediction(2, 7, n, DT, s_now, 1.0, v_now)
    np.testing.assert_allclose(e_y[:n - 1], plan[2:, 1])
    np.testing.assert_allclose(v[:n - 1], plan[2:, 3])
    assert s[0] == pytest.approx(s_now)
    np.testing.assert_allclose(np.diff(s[:n - 1]), np.diff(plan[2:, 0]))
    assert np.all(e_y[n - 1:] == plan[-1, 1])
    np.testing.assert_allclose(np.diff(s[n - 2:]), DT * plan[-1, 3])


def test_passive_consensus_is_all_or_nothing_while_the_facilitator_goes_alone():
    # The TL is open beside and ahead of CAV 1, but a TL car sits beside CAV 3.
    snap = snapshot(PLATOON, [(86.0, TL, 10.0), (160.0, TL, 10.0), (140.0, 0.0, 10.0)])
    passive = Coordinator("passive", CFG, [0, 1, 2], 10.0)
    passive.step(snap, 0, 0.0)
    assert [a.mode for a in passive.agents] == [Mode.LK] * 3
    facilitator = Coordinator("facilitator", CFG, [0, 1, 2], 10.0)
    facilitator.step(snap, 0, 0.0)
    assert [a.mode for a in facilitator.agents] == [Mode.LC, Mode.LK, Mode.LK]
    # With the TL open beside all three, the baseline goes, all at once.
    open_tl = snapshot(PLATOON, [(40.0, TL, 10.0), (160.0, TL, 10.0), (140.0, 0.0, 10.0)])
    passive = Coordinator("passive", CFG, [0, 1, 2], 10.0)
    passive.step(open_tl, 0, 0.0)
    assert [a.mode for a in passive.agents] == [Mode.LC] * 3


def test_central_claim_facilitator_completes_where_the_baseline_cannot():
    # The paper's claim on one scene (the built-in dense scene): TL gaps fit one CAV, not
    # three, so the baseline never changes lanes, while the facilitator opens the gap.
    fac = simulate(builtin_scene(), "facilitator", CFG).summary
    base = simulate(builtin_scene(), "passive", CFG).summary
    assert fac.completed and not base.completed
    assert fac.collisions == 0 and base.collisions == 0
    assert base.mode_time_s["1"]["LC"] == 0.0  # the baseline never even tried
    assert fac.mode_time_s["1"]["GR"] > 0 and fac.cav_completion_s[0] < fac.cav_completion_s[1]


@pytest.mark.parametrize("keep", [True, False])
def test_a_lane_change_cut_off_past_the_lane_line_ends_in_the_tl(keep):
    # CAV 2 is changing lanes, its centre already 0.8 m from the TL centre, when a TL car
    # right beside it closes its corridor: the LC solve fails. By default it keeps the TL
    # (the lane change ends there); the paper's rule sends it back across to the OL.
    import dataclasses

    cfg = CFG.replace(coordination=dataclasses.replace(CFG.coordination,
                                                       keep_tl_after_crossing=keep))
    coord = Coordinator("facilitator", cfg, [0, 1, 2], 10.0)
    f, c2 = coord.agents[0], coord.agents[1]
    f.mode, f.in_tl = Mode.GR, True
    c2.mode = Mode.LC
    snap = snapshot([(120.0, TL, 10.0), (100.0, TL - 0.8, 10.0), (86.0, 0.0, 10.0)],
                    [(105.0, TL, 10.0)])
    coord.step(snap, 0, 0.0)
    if keep:
        assert c2.in_tl and c2.mode is Mode.GR and c2.stats.aborts == 0
    else:
        assert not c2.in_tl and c2.mode is Mode.LK and c2.stats.aborts == 1


def test_the_front_set_covers_the_band_the_previous_plan_sweeps():
    """A CAV turning back to the OL after an aborted lane change (its last plan still swings
    towards the TL) is bounded by the car ahead in the TL; with
    coordination.front_over_plan = false (the paper's lane only) it is not."""
    import dataclasses

    from platoonlc.planning.mpc import PlanResult

    def front_of(cfg, sweeping=True):
        coord = Coordinator("passive", cfg, [0, 1, 2], 15.0)
        c2 = coord.agents[1]
        # CAV 2 at e_y = 0.5 (body [-0.5, 1.5]); CAV 1 far ahead in the OL at 150 m, a car
        # in the TL at 105 m.
        snap = snapshot([(150.0, 0.0, 10.0), (93.0, 0.5, 10.0), (86.0, 0.0, 10.0)],
                        [(105.0, TL, 10.0)])
        k = np.arange(N + 1)
        sweep = 0.5 + (2.0 if sweeping else 0.0) * np.sin(np.pi * k / N)  # to 2.5 m, back
        c2.last_plan = PlanResult(
            success=True, states=np.column_stack([93.0 + 10.0 * DT * k, sweep,
                                                  np.zeros(N + 1), np.full(N + 1, 10.0)]),
            inputs=np.zeros((N, 2)), slack=np.zeros(N), cost=0.0, solve_ms=0.0,
            status="ok", iterations=1, w=None)
        c2.plan_age = 0
        return coord.requests.request(c2, Mode.LK, snap, prediction(coord, snap)).front_ub[1]

    own_lane_only = CFG.replace(coordination=dataclasses.replace(CFG.coordination,
                                                                 front_over_plan=False))
    behind_cav1 = 150.0 + 10.0 * DT - float(d_safe(CFG.perception.d_gap, L_CAR, L_CAR))
    behind_npc = 105.0 + 10.0 * DT - float(d_safe(CFG.perception.d_gap, L_CAR, L_NPC))
    assert front_of(own_lane_only) == pytest.approx(behind_cav1)
    assert front_of(CFG) == pytest.approx(behind_npc)
    assert front_of(CFG, sweeping=False) == pytest.approx(behind_cav1)  # a plan in lane


def test_rear_required_decel_known_answer():
    from platoonlc.coordination.perception import Predictions, rear_required_decel

    # Me at row 0, an NPC 20 m behind (row 1) and one 5 m ahead (row 2, ignored).
    snap = snapshot([(100.0, TL, 10.0)], [(80.0, TL, 18.0), (105.0, TL, 30.0)])
    pred = Predictions(s=np.array([[100.0, 120.0], [80.0, 116.0], [105.0, 165.0]]),
                       e_y=np.full((3, 2), TL), v=np.array([[10.0] * 2, [18.0] * 2, [30.0] * 2]))
    ds = float(d_safe(CFG.perception.d_gap, L_CAR, L_NPC))
    rows = np.array([1, 2])
    need = rear_required_decel(0, rows, snap, pred, CFG.perception.d_gap, 130.0, 10.0)
    assert need == pytest.approx(8.0**2 / (2 * (130.0 - 116.0 - ds)))
    # Not closing in: nothing to brake for; already within d_safe and closing: infinite.
    assert rear_required_decel(0, rows, snap, pred, CFG.perception.d_gap, 130.0, 20.0) == 0.0
    assert rear_required_decel(0, rows, snap, pred, CFG.perception.d_gap, 117.0, 10.0) == np.inf


def test_rear_gap_accepted_known_answer():
    """The gap left behind a plan, where its body is in the TL, against s0 + h v_j."""
    from platoonlc.coordination.perception import Predictions, rear_gap_accepted

    # Me at row 0 at 10 m/s; an NPC behind at 10 m/s (row 1), its bumper 6 m behind mine
    # at every stage; one ahead (row 2, ignored).
    length = float(L_CAR + L_NPC) / 2
    snap = snapshot([(100.0, TL, 10.0)], [(94.0 - length, TL, 10.0), (130.0, TL, 10.0)])
    k = np.arange(3)
    pred = Predictions(s=np.array([100.0 + k, 94.0 - length + k, 130.0 + k], float),
                       e_y=np.full((3, 3), TL), v=np.full((3, 3), 10.0))
    states = np.column_stack([100.0 + k, np.full(3, TL)])
    rows, s0 = np.array([1, 2]), 2.0
    in_tl = np.array([False, True, True])
    assert rear_gap_accepted(0, rows, snap, pred, states, in_tl, s0, 0.4)  # 6 >= 2 + 4
    assert not rear_gap_accepted(0, rows, snap, pred, states, in_tl, s0, 0.5)  # 6 < 2 + 5
    # Only the stages where the body is in the TL count; none there: accepted.
    assert rear_gap_accepted(0, rows, snap, pred, states, np.zeros(3, bool), s0, 0.5)
    late = states.copy()
    late[0, 0] = 90.0  # a stage with the plan further back, but outside the TL
    assert rear_gap_accepted(0, rows, snap, pred, late, in_tl, s0, 0.4)


def facilitator_after_one_step(npcs, **coordination):
    """The facilitator of PLATOON among ``npcs`` after the first step, with the
    coordination fields ``coordination`` changed."""
    import dataclasses

    cfg = CFG.replace(coordination=dataclasses.replace(CFG.coordination, **coordination))
    coord = Coordinator("facilitator", cfg, [0, 1, 2], 10.0)
    coord.step(snapshot(PLATOON, npcs), 0, 0.0)
    return coord.agents[0]


#: A TL car 2.5 m behind the facilitator's rear bumper, at its speed (10 m/s).
CLOSE_BEHIND = (PLATOON[0][0] - 2.5 - (L_CAR + L_NPC) / 2, TL, 10.0)


@pytest.mark.parametrize("behind, field, value", [
    ((70.0, TL, 19.0), "rear_safe_decel", 4.0), ((70.0, TL, 19.0), "rear_safe_decel", 0.0),
    (CLOSE_BEHIND, "rear_accept_time", 0.5), (CLOSE_BEHIND, "rear_accept_time", 0.0)])
def test_a_lane_change_that_cuts_off_the_tl_car_behind_does_not_start(behind, field, value):
    """The LC corridor stays open over the horizon, so the trial is feasible, but

    * a TL car 30 m behind the facilitator closes in at 9 m/s and would have to brake at
      about 7 m/s^2 behind the plan's end: with the rear-safety criterion (4 m/s^2) the
      facilitator keeps its lane, with it off (the paper) it starts;
    * a TL car 2.5 m behind it at its speed need not brake (MOBIL's criterion passes),
      but a human driver would not accept a gap of s0 + 0.5 s of that car's speed (7 m)
      behind itself: with coordination.rear_accept_time = 0.5 the facilitator keeps its
      lane, with it off it starts."""
    f = facilitator_after_one_step([behind, (200.0, TL, 10.0), (140.0, 0.0, 10.0)],
                                   **{field: value})
    assert f.stats.lc_trials_feasible >= 1
    if value > 0:
        assert f.mode is Mode.LK and f.stats.rear_unsafe >= 1
    else:
        assert f.mode is Mode.LC and f.stats.rear_unsafe == 0


@pytest.mark.parametrize("since, tries", [(2, False), (5, True)])
def test_after_an_abort_a_cav_waits_before_it_tries_again(since, tries):
    """The TL beside the facilitator is open. A facilitator that aborted a lane change
    ``since`` steps ago makes no LC_feasible trial within coordination.restart_after_s
    (0.25 s = 5 steps), so that the others' plans have reacted to its abort; after that it
    tries, and goes."""
    snap = snapshot(PLATOON, [(40.0, TL, 10.0), (200.0, TL, 10.0), (160.0, 0.0, 10.0)])
    coord = Coordinator("facilitator", CFG, [0, 1, 2], 10.0)
    f = coord.agents[0]
    f.aborted_at = 100
    coord.step(snap, 100 + since, (100 + since) * DT)
    if tries:
        assert f.stats.lc_trials >= 1 and f.mode is Mode.LC
    else:
        assert f.stats.lc_trials == 0 and f.mode is Mode.LK
        assert f.stats.prechecks_rejected == 0  # waiting is not a pre-check answer


@pytest.mark.parametrize("stop_safe", [False, True])
def test_a_lane_change_that_cannot_stop_behind_the_ol_leader_does_not_start(stop_safe):
    """A slow car 12 m ahead of the facilitator in the OL: the facilitator could not stop
    behind it if it braked now (the brake-now row needs slack), but the TL beside it is
    open. With coordination.lc_start_stop_safe the lane change does
    not start; by default it does."""
    f = facilitator_after_one_step([(40.0, TL, 10.0), (200.0, TL, 10.0), (112.0, 0.0, 5.0)],
                                   lc_start_stop_safe=stop_safe)
    assert f.stats.lc_trials_feasible >= 1
    if stop_safe:
        assert f.mode is Mode.LK and f.stats.stop_unsafe >= 1
    else:
        assert f.mode is Mode.LC and f.stats.stop_unsafe == 0


def test_after_an_abort_the_fallback_turns_back_instead_of_driving_the_aborted_plan():
    # CAV 1 half a metre into its lane change, heading for the TL, its LC plan steering on
    # into it; the lane change is aborted and the next solve fails. With
    # coordination.drop_plan_on_abort (the default preset) the fallback holds the lane:
    # it steers back and brakes; without it, it drives the aborted plan on.
    import dataclasses

    from platoonlc.config import preset_config
    from platoonlc.planning.mpc import PlanResult

    def fallback(cfg):
        n = cfg.planner.horizon
        coord = Coordinator("facilitator", cfg, [0, 1, 2], 15.0)
        a = coord.agents[0]
        snap = snapshot([(100.0, 0.5, 10.0), (93.0, 0.0, 10.0), (86.0, 0.0, 10.0)], [])
        snap = dataclasses.replace(snap, e_psi=np.array([0.1, 0.0, 0.0]),
                                   delta=np.array([0.01, 0.0, 0.0]))
        plan = PlanResult(True, np.zeros((n + 1, 4)), np.tile([0.5, 0.02], (n, 1)),
                          np.zeros(n), 0.0, 0.0, "ok", 1)
        a.mode, a.last_plan, a.plan_age = Mode.LC, plan, 0
        coord._end_lane_change(a, done=False)
        return coord._fallback(a, snap, 1)

    default = preset_config("default")
    assert default.coordination.drop_plan_on_abort
    acc, steer = fallback(default)
    assert steer < 0.01 and acc < 0.0  # turning back from 0.01 rad, braking
    off = default.replace(coordination=dataclasses.replace(default.coordination,
                                                           drop_plan_on_abort=False))
    acc, steer = fallback(off)
    assert steer > 0.01 and acc > 0.0  # on along the aborted plan


@pytest.mark.parametrize("keep", [True, False])
def test_a_merging_follower_keeps_its_slot_only_with_lc_keeps_slot(keep):
    # The facilitator is in the TL; CAV 2 changes lanes into its slot. With lc_keeps_slot
    # its LC request carries the GR gap term to its slot (s_ref: the facilitator's
    # prediction), and its plan regulates the gap; without it the LC request has none.
    import dataclasses

    cfg = CFG.replace(coordination=dataclasses.replace(CFG.coordination,
                                                       lc_keeps_slot=keep))
    coord = Coordinator("facilitator", cfg, [0, 1, 2], 10.0)
    f, c2 = coord.agents[0], coord.agents[1]
    f.mode, f.in_tl = Mode.GR, True
    c2.mode = Mode.LC
    snap = snapshot([(100.0, TL, 10.0), (120.0, 0.0, 10.0), (80.0, 0.0, 10.0)], [])
    pred = prediction(coord, snap)
    req = coord.requests.request(c2, Mode.LC, snap, pred)
    if keep:
        np.testing.assert_allclose(req.s_ref, pred.s[0])
        assert req.d_des == coord.slot_offset[2] < 0
    else:
        assert req.s_ref is None and req.d_des == 0.0
    # Changing lanes with the whole platoon at once, nobody keeps a slot.
    c2.lc_with_platoon = True
    assert coord.requests.request(c2, Mode.LC, snap, pred).s_ref is None
    c2.lc_with_platoon = False
    # The facilitator is not in the TL yet: nobody's slot to keep.
    f.in_tl, f.mode = False, Mode.LK
    assert coord.requests.request(c2, Mode.LC, snap, pred).s_ref is None


@pytest.mark.parametrize("from_crossing", [True, False])
def test_the_sequence_goes_on_once_the_facilitator_has_crossed(from_crossing):
    # The facilitator is in LC, its centre 1.2 m from the TL centre (across the lane line,
    # so keep_tl_after_crossing commits it); a TL car beside CAV 2 keeps the followers from
    # changing lanes at once. With sequence_from_crossing the followers read
    # LC_complete^1 as true and form up (LK -> GR), and the facilitator's LC request
    # carries its GR gap term to the car ahead; without it both wait for LC_complete^1.
    import dataclasses

    cfg = CFG.replace(coordination=dataclasses.replace(
        CFG.coordination, sequence_from_crossing=from_crossing))
    coord = Coordinator("facilitator", cfg, [0, 1, 2], 10.0)
    f = coord.agents[0]
    f.mode = Mode.LC
    snap = snapshot([(100.0, TL - 1.2, 10.0), (93.0, 0.0, 10.0), (86.0, 0.0, 10.0)],
                    [(140.0, TL, 9.0), (92.0, TL, 10.0)])
    pred = prediction(coord, snap)
    assert coord.crossed(f, snap)
    assert coord.committed(f, snap) is from_crossing
    req = coord.requests.request(f, Mode.LC, snap, pred)
    if from_crossing:
        ref, gap = coord.requests.gap_target(f, snap, pred)
        assert ref == 3
        np.testing.assert_allclose(req.s_ref, pred.s[3])
        assert req.d_des == gap and req.v_des == pytest.approx(9.0)
    else:
        assert req.s_ref is None and req.v_des == 10.0
    # With every follower changing lanes too, there is no gap to open.
    for b in coord.agents[1:]:
        b.mode = Mode.LC
    assert coord.requests.request(f, Mode.LC, snap, pred).s_ref is None
    for b in coord.agents[1:]:
        b.mode = Mode.LK
    coord.step(snap, 0, 0.0)
    assert f.mode is Mode.LC and not f.in_tl
    expected = Mode.GR if from_crossing else Mode.LK
    assert [b.mode for b in coord.agents[1:]] == [expected, expected]
    # Not yet across the lane line: not committed either way.
    f2 = Coordinator("facilitator", cfg, [0, 1, 2], 10.0)
    f2.agents[0].mode = Mode.LC
    early = snapshot([(100.0, TL - 2.5, 10.0), (93.0, 0.0, 10.0), (86.0, 0.0, 10.0)], [])
    assert not f2.crossed(f2.agents[0], early) and not f2.committed(f2.agents[0], early)


def test_a_change_of_the_whole_platoon_at_once_is_marked_so():
    # An empty TL: the facilitator strategy moves the whole platoon at once, and marks it,
    # so that nobody keeps a slot or opens a gap during that change.
    coord = Coordinator("facilitator", CFG, [0, 1, 2], 10.0)
    snap = snapshot(PLATOON, [])
    coord.step(snap, 0, 0.0)
    assert all(a.mode is Mode.LC and a.lc_with_platoon for a in coord.agents)


def test_a_follower_that_merged_behind_the_facilitator_keeps_its_lane():
    # CAV 2 is in the TL behind the facilitator: its slot is ahead of the facilitator, out
    # of reach in its lane, so it neither holds that slot nor regulates towards it.
    import dataclasses

    cfg = CFG.replace(coordination=dataclasses.replace(CFG.coordination, lc_keeps_slot=True))
    coord = Coordinator("facilitator", cfg, [0, 1, 2], 10.0)
    f, c2, c3 = coord.agents
    snap = snapshot([(100.0, TL, 10.0), (90.0, TL, 10.0), (120.0, 0.0, 10.0)], [])
    assert not coord.holds_slot(c2, snap) and coord.holds_slot(c3, snap)
    f.mode, f.in_tl = Mode.GR, True
    c2.mode = Mode.LC
    pred = prediction(coord, snap)
    assert coord.requests.request(c2, Mode.LC, snap, pred).s_ref is None
    c3.mode = Mode.LC
    assert coord.requests.request(c3, Mode.LC, snap, pred).s_ref is not None


def test_strategies_see_the_coordinator_through_its_protocol_only():
    # No strategy module imports the coordinator (not even for type checking: that was the
    # package's one import cycle), and the coordinator and its CAVs are what the protocol
    # says a strategy may read and call.
    import ast
    from pathlib import Path

    import platoonlc.coordination.strategies as pkg
    from platoonlc.coordination.strategies import STRATEGIES, make_strategy
    from platoonlc.coordination.strategies.protocol import AgentView, CoordinatorView

    for path in Path(pkg.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert node.module != "platoonlc.coordination.coordinator", path.name
    for name in STRATEGIES:
        coord = Coordinator(make_strategy(name, 3), CFG, [0, 1, 2], 15.0)
        assert isinstance(coord, CoordinatorView)
        assert all(isinstance(a, AgentView) for a in coord.agents)


def test_a_trials_pre_check_and_request_compute_its_corridor_once_a_step(monkeypatch):
    coord = Coordinator("passive", CFG, [0, 1, 2], 15.0)
    calls = []
    rear = requests_module.rear_bound
    monkeypatch.setattr(requests_module, "rear_bound",
                        lambda r, rows, *args: calls.append((r, tuple(rows)))
                        or rear(r, rows, *args))
    c2 = coord.agents[1]
    for step, npcs in enumerate(([(60.0, TL, 10.0)], [(70.0, TL, 10.0)])):
        snap = snapshot(PLATOON, npcs)
        pred = prediction(coord, snap)
        coord.requests.begin(step)
        assert coord.requests.corridor_open(c2, snap, pred, set())
        req = coord.requests.request(c2, Mode.LC, snap, pred, set())
        # the same bounds as computed afresh, once for the pre-check and the request
        fresh = rear(c2.row, coord.requests.tl_occupants(c2, snap, pred, set()), snap, pred,
                     CFG.perception.d_gap)
        np.testing.assert_array_equal(req.tl_lb, fresh)
        # other occupants (CAVs 1 and 3 changing with it) are another corridor
        coord.requests.request(c2, Mode.LC, snap, pred, {1, 2, 3})
        assert calls == [(c2.row, (3,)), (c2.row, (0, 2, 3))]
        calls.clear()


def _numpy_reachable(tl_lb, tl_ub, n, s0, v0, dt, a_max, a_min):
    """The numpy form of requests._corridor_reachable (the pre-check's arithmetic)."""
    lb, ub = tl_lb[1:], tl_ub[1:]
    if (lb > ub).any():
        return False
    t = dt * np.arange(1, n + 1)
    s_hi = s0 + v0 * t + 0.5 * a_max * t**2
    s_lo = s0 + np.maximum(v0 * t + 0.5 * a_min * t**2, 0.0)
    return bool((s_hi >= lb).all() and (s_lo <= ub).all())


def test_the_compiled_pre_check_decides_as_the_numpy_form_on_its_edges():
    # Corridors whose bounds sit on the reachable edge itself, one ulp inside or outside
    # it, or cross: any other order of operations decides some of them otherwise.
    rng = np.random.default_rng(11)
    n, dt, a_max, a_min = N, DT, CFG.vehicle.a_max, CFG.vehicle.a_min
    t = dt * np.arange(1, n + 1)
    decided = set()
    for _ in range(3000):
        s0, v0 = rng.uniform(0.0, 300.0), rng.uniform(0.0, 30.0)
        s_hi = s0 + v0 * t + 0.5 * a_max * t**2
        s_lo = s0 + np.maximum(v0 * t + 0.5 * a_min * t**2, 0.0)
        lb = np.r_[-np.inf, s_hi - rng.uniform(0.0, 50.0, n)]
        ub = np.r_[np.inf, s_lo + rng.uniform(0.0, 50.0, n)]
        k = int(rng.integers(1, n + 1))
        edge = rng.integers(0, 5)
        if edge == 0:
            lb[k] = s_hi[k - 1]
        elif edge == 1:
            lb[k] = np.nextafter(s_hi[k - 1], np.inf)
        elif edge == 2:
            ub[k] = s_lo[k - 1]
        elif edge == 3:
            ub[k] = np.nextafter(s_lo[k - 1], -np.inf)
        else:
            lb[k] = ub[k] + 1.0  # closed
        want = _numpy_reachable(lb, ub, n, s0, v0, dt, a_max, a_min)
        assert requests_module._corridor_reachable(lb, ub, n, s0, v0, dt, a_max,
                                                   a_min) is want
        decided.add((int(edge), want))
    # on the edge: reachable (unless that stage is closed); an ulp beyond it or a
    # closed stage: never
    assert {(0, True), (2, True), (1, False), (3, False), (4, False)} <= decided
    assert not decided & {(1, True), (3, True), (4, True)}


def test_every_solver_call_is_counted_with_its_kind():
    # The built-in scene's facilitator run (default preset) to just after its lane change
    # begins at 4.05 s: LK solves, LC_feasible trials, and LC solves under way.
    cfg = preset_config()
    cfg = cfg.replace(simulation=dataclasses.replace(cfg.simulation, duration=5.0))
    run = Simulation(builtin_scene(), "facilitator", cfg)
    while not run.done:
        run.step()
    kinds = []
    for a in run.coord.agents:
        st = a.stats
        assert len(st.solve_kinds) == len(st.solve_ms) == st.solves
        assert st.solve_kinds.count("trial") <= st.lc_trials
        kinds += st.solve_kinds
    assert set(kinds) == {"LK", "LC", "trial"}


def _numpy_prediction(states, age, n, dt, s_now):
    """The numpy form of v2v._shifted_plan (a shared plan shifted, extended, anchored)."""
    st = states[min(age, states.shape[0] - 1):]
    if st.shape[0] < n + 1:
        extra = n + 1 - st.shape[0]
        last = st[-1]
        tail = np.tile(last, (extra, 1))
        tail[:, 0] = last[0] + dt * last[3] * np.arange(1, extra + 1)
        st = np.vstack([st, tail])
    return st[: n + 1, 0] + (s_now - st[0, 0]), st[: n + 1, 1].copy(), st[: n + 1, 3].copy()


def test_a_shared_plan_is_predicted_as_the_numpy_form_to_the_bit():
    # Plans of every length against horizons shorter and longer, of every age up to past
    # their end (a negative age counts from the end, as the slice did).
    rng = np.random.default_rng(13)
    for _ in range(500):
        rows, n = int(rng.integers(1, 90)), int(rng.integers(1, 90))
        states = np.column_stack([np.cumsum(rng.uniform(0, 2, rows)) + rng.uniform(0, 500),
                                  rng.normal(0, 2, rows), rng.normal(0, 0.1, rows),
                                  rng.uniform(0, 30, rows)])
        age = int(rng.integers(-3, rows + 5))
        bus = V2VBus()
        bus.publish(1, 10, states)
        s_now = float(rng.uniform(0, 600))
        got = bus.prediction(1, 10 + age, n, DT, s_now, 0.0, 0.0)
        want = _numpy_prediction(states, age, n, DT, s_now)
        for g, w in zip(got, want, strict=True):
            assert g.tobytes() == w.tobytes()
