"""FSM transitions of Table 1 / Fig. 4 (as read in DESIGN-NOTES)."""

from platoonlc.coordination.fsm import (
    facilitator_transition,
    follower_transition,
    passive_transition,
)
from platoonlc.planning.mpc import Mode


def fac(mode, **kw):
    base = dict(lc_feasible=False, lc_complete=False, lc_complete_p=False,
                in_target_lane=False)
    base.update(kw)
    return facilitator_transition(mode, **base)


def fol(mode, **kw):
    base = dict(lc_feasible=False, lc_complete=False, lc_complete_1=False,
                lc_complete_p=False, r_satisfied=False, in_target_lane=False)
    base.update(kw)
    return follower_transition(mode, **base)


def test_facilitator_cycle():
    assert fac(Mode.LK) is Mode.LK
    assert fac(Mode.LK, lc_feasible=True) is Mode.LC
    assert fac(Mode.LC, lc_feasible=True) is Mode.LC
    assert fac(Mode.LC, lc_feasible=False) is Mode.LK  # abort back to the OL
    assert fac(Mode.LC, lc_complete=True) is Mode.GR
    assert fac(Mode.GR) is Mode.GR
    assert fac(Mode.GR, lc_complete_p=True) is Mode.LK
    assert fac(Mode.LK, lc_feasible=True, in_target_lane=True) is Mode.LK


def test_follower_cycle():
    assert fol(Mode.LK) is Mode.LK
    assert fol(Mode.LK, lc_complete_1=True) is Mode.GR
    assert fol(Mode.GR, lc_complete_1=True) is Mode.GR
    assert fol(Mode.GR, r_satisfied=True) is Mode.GR
    assert fol(Mode.GR, lc_feasible=True) is Mode.GR
    assert fol(Mode.GR, r_satisfied=True, lc_feasible=True) is Mode.LC
    assert fol(Mode.LC, lc_feasible=True) is Mode.LC
    assert fol(Mode.LC, lc_feasible=False) is Mode.LK
    assert fol(Mode.LC, lc_complete=True) is Mode.GR  # hold the slot
    assert fol(Mode.LC, lc_complete=True, lc_complete_p=True) is Mode.LK
    assert fol(Mode.GR, in_target_lane=True) is Mode.GR
    assert fol(Mode.GR, in_target_lane=True, lc_complete_p=True) is Mode.LK


def test_passive_two_modes():
    def pas(mode, **kw):
        base = dict(all_feasible=False, lc_complete=False, any_infeasible=False,
                    in_target_lane=False)
        base.update(kw)
        return passive_transition(mode, **base)

    assert pas(Mode.LK) is Mode.LK
    assert pas(Mode.LK, all_feasible=True) is Mode.LC
    assert pas(Mode.LC) is Mode.LC
    assert pas(Mode.LC, any_infeasible=True) is Mode.LK
    assert pas(Mode.LC, lc_complete=True) is Mode.LK
    assert pas(Mode.LK, all_feasible=True, in_target_lane=True) is Mode.LK
