"""The strategy library: each strategy's FSM on one crafted step, each in closed loop on a
fixed scene, every platoon size from 2 to 6, and either side of the road."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import Config
from platoonlc.coordination.coordinator import Coordinator
from platoonlc.coordination.strategies import STRATEGIES, make_strategy, strategy_name
from platoonlc.errors import ConfigError
from platoonlc.planning.mpc import Mode
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.scenarios.scene import CAV_BODY, Scene, VehicleSpec
from platoonlc.simulation.simulator import simulate
from tests.coordination.test_strategies import PLATOON, TL, snapshot

CFG = Config()
#: An NPC in the TL at s = 96 m closes the TL beside CAV 1 (100 m) and CAV 2 (93 m); CAV 3
#: (86 m) is 10 m behind it, with room behind; an OL leader far ahead.
BESIDE_FRONT = [(96.0, TL, 10.0), (160.0, 0.0, 10.0)]


def _modes(strategy: str, npcs, n: int = 3) -> list[Mode]:
    coord = Coordinator(strategy, CFG, list(range(n)), 10.0)
    coord.step(snapshot(PLATOON[:n], npcs), 0, 0.0)
    return coord, [a.mode for a in coord.agents]


def test_names_and_bad_names():
    assert strategy_name("facilitator:1") == "facilitator"
    assert strategy_name("facilitator:2") == "facilitator:2"
    assert set(STRATEGIES) >= {"passive", "facilitator", "leader-first", "last-first", "auto"}
    for bad in ("facilitator:0", "facilitator:x", "leaderfirst", ""):
        with pytest.raises(ConfigError):
            strategy_name(bad)
    with pytest.raises(ConfigError, match="only 3 CAVs"):
        make_strategy("facilitator:4", 3)


@pytest.mark.parametrize(("strategy", "expected"), [
    # Only CAV 3 can go: the paper's facilitator (CAV 1) and the baseline wait,
    ("facilitator", [Mode.LK, Mode.LK, Mode.LK]),
    ("passive", [Mode.LK, Mode.LK, Mode.LK]),
    # the rear CAV as facilitator goes, last-first starts with it,
    ("facilitator:last", [Mode.LK, Mode.LK, Mode.LC]),
    ("facilitator:3", [Mode.LK, Mode.LK, Mode.LC]),
    ("last-first", [Mode.LK, Mode.LK, Mode.LC]),
    # leader-first waits for CAV 1, and auto makes CAV 3 its facilitator.
    ("leader-first", [Mode.LK, Mode.LK, Mode.LK]),
    ("auto", [Mode.LK, Mode.LK, Mode.LC]),
])
def test_first_step_of_each_fsm(strategy, expected):
    coord, modes = _modes(strategy, BESIDE_FRONT)
    assert modes == expected
    if strategy == "auto":
        assert coord.fac is coord.agents[2]
        # the others form up ahead of it, CAV 1 in front
        assert coord.formation == coord.agents[:2]
        assert coord.slot_offset[1] < coord.slot_offset[2] < 0


def test_with_the_tl_open_the_sequential_strategies_send_one_cav_and_the_others_all():
    open_tl = [(40.0, TL, 10.0), (160.0, 0.0, 10.0)]
    assert _modes("leader-first", open_tl)[1] == [Mode.LC, Mode.LK, Mode.LK]
    assert _modes("last-first", open_tl)[1] == [Mode.LK, Mode.LK, Mode.LC]
    for together in ("passive", "facilitator", "auto", "facilitator:last"):
        assert _modes(together, open_tl)[1] == [Mode.LC] * 3, together


def test_sequential_turn_passes_on_only_after_the_lane_change_is_complete():
    coord = Coordinator("leader-first", CFG, [0, 1, 2], 10.0)
    c1 = coord.agents[0]
    c1.mode = Mode.LC  # CAV 1 half-way across: CAV 2 must wait
    snap = snapshot([(100.0, 0.5 * TL, 10.0), (93.0, 0.0, 10.0), (86.0, 0.0, 10.0)],
                    [(40.0, TL, 10.0), (160.0, 0.0, 10.0)])
    coord.step(snap, 0, 0.0)
    assert coord.agents[1].mode is Mode.LK


def test_auto_hands_the_role_over_after_an_abort():
    coord, _ = _modes("auto", BESIDE_FRONT)
    c3 = coord.agents[2]
    assert coord.fac is c3
    # CAV 3's lane change aborts (back in the OL, LK): with the TL now open beside CAV 1
    # only, CAV 1 takes the role.
    c3.mode = Mode.LK
    snap = snapshot(PLATOON, [(80.0, TL, 10.0), (150.0, 0.0, 10.0)])
    coord.step(snap, 1, 0.05)
    assert coord.fac is coord.agents[0] and coord.agents[0].mode is Mode.LC


def _sparse_scene(n: int, side: int = 1) -> Scene:
    """n CAVs in the OL behind a slow leader, an empty TL: every strategy can finish."""
    cavs = [VehicleSpec(i + 1, "cav", i + 1, "OL", 200.0 - 8.0 * i, 12.0, *CAV_BODY)
            for i in range(n)]
    lead = VehicleSpec(n + 1, "npc", None, "OL", 240.0, 12.0, 4.5, 1.9)
    far = VehicleSpec(n + 2, "npc", None, "TL", 420.0, 12.0, 4.5, 1.9)
    return Scene(id=f"sparse-{n}", source="test", v_des=14.0,
                 vehicles=tuple(cavs) + (lead, far), target_side=side)


@pytest.mark.parametrize("strategy", STRATEGIES)
@pytest.mark.parametrize("n", [2, 5])
def test_every_strategy_completes_an_open_road_for_two_and_five_cavs(strategy, n):
    cfg = CFG.replace(simulation=dataclasses.replace(CFG.simulation, duration=20.0,
                                                     stop_when_complete_s=0.5))
    s = simulate(_sparse_scene(n), strategy, cfg).summary
    assert s.completed and s.collisions == 0, (strategy, n, s.cav_completion_s)
    t = s.cav_completion_s
    if strategy == "leader-first":
        assert t == sorted(t) and len(set(t)) == n  # one at a time, front to back
    elif strategy == "last-first":
        assert t == sorted(t, reverse=True) and len(set(t)) == n
    else:
        assert len(set(t)) == 1  # the open road: the whole platoon at once


def test_closed_loop_on_the_dense_scene():
    # The built-in dense scene (TL gaps fit one CAV): the baseline and the strategies
    # without a gap-opener never get the platoon across; auto and the rear facilitator do.
    done = {st: simulate(builtin_scene(), st, CFG).summary for st in
            ("auto", "facilitator:last", "leader-first")}
    assert done["auto"].completed and done["facilitator:last"].completed
    assert not done["leader-first"].completed
    assert all(s.collisions == 0 for s in done.values())
    assert done["auto"].mode_time_s["2"]["GR"] > 0  # CAV 2 opened the gap


@pytest.mark.parametrize("n", [2, 6])
def test_every_size_runs_on_the_dense_scene(n):
    cfg = CFG.replace(simulation=dataclasses.replace(CFG.simulation, duration=4.0))
    for strategy in STRATEGIES:
        s = simulate(builtin_scene(n), strategy, cfg).summary
        assert s.collisions == 0 and len(s.cav_completion_s) == n


@pytest.mark.parametrize("strategy", ["facilitator", "auto"])
def test_the_right_side_is_the_mirror_image_of_the_left(strategy):
    left = builtin_scene()
    right = dataclasses.replace(left, target_side=-1)
    a, b = simulate(left, strategy, CFG), simulate(right, strategy, CFG)
    assert a.summary.completed and b.summary.completed
    assert b.summary.completion_time_s == pytest.approx(a.summary.completion_time_s, abs=0.051)
    assert (b.log.e_y[b.log.role == "cav"] < -1.0).any()  # it really went right
    np.testing.assert_allclose(b.log.s, a.log.s, atol=1e-4)
    np.testing.assert_allclose(b.log.e_y, -a.log.e_y, atol=1e-4)
    assert (a.log.lane == b.log.lane).all()
