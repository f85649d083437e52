"""The finite-state machines of the paper (Fig. 4, Table 1), as pure transition functions.

``z_FSM(t + dt) = f(z_FSM(t), x_FSM)`` (eq. 5). The binary inputs are those of Table 1:
``lc_feasible`` (LC_feasible^i), ``lc_complete`` (LC_complete^i), ``lc_complete_1``
(the facilitator's LC_complete^1), ``lc_complete_p`` (LC_complete^P, all non-facilitators)
and ``r_satisfied`` (r_satisfied^i, the CAV is at its slot).

The strategies evaluate LC_feasible lazily: only where the transition depends on it.
"""

from __future__ import annotations

from platoonlc.planning.mpc import Mode


def facilitator_transition(mode: Mode, *, lc_feasible: bool, lc_complete: bool,
                           lc_complete_p: bool, in_target_lane: bool) -> Mode:
    """Facilitator (CAV 1): LK -> LC -> GR -> LK.

    LK -> LC when still in the OL and LC_feasible^1; LC -> GR when LC_complete^1;
    LC -> LK (abort, back to the OL) when LC is no longer feasible; GR -> LK when
    LC_complete^P.
    """
    if mode is Mode.LK:
        return Mode.LC if (not in_target_lane and lc_feasible) else Mode.LK
    if mode is Mode.LC:
        if lc_complete:
            return Mode.LK if lc_complete_p else Mode.GR
        return Mode.LC if lc_feasible else Mode.LK
    # GR
    return Mode.LK if lc_complete_p else Mode.GR


def follower_transition(mode: Mode, *, lc_feasible: bool, lc_complete: bool,
                        lc_complete_1: bool, lc_complete_p: bool, r_satisfied: bool,
                        in_target_lane: bool, hold_slot: bool = True) -> Mode:
    """Non-facilitator CAV i >= 2: LK -> GR -> LC -> GR -> LK.

    LK -> GR when LC_complete^1 (and not yet in the TL); GR -> LC when r_satisfied^i and
    LC_feasible^i; LC -> LK (abort) when LC is no longer feasible. After LC_complete^i the
    CAV keeps holding its slot in the TL (GR) until LC_complete^P, then LK; the paper goes
    LC -> LK at once (``hold_slot = False``), which lets a CAV that changed first drive up
    into the slot of a CAV still waiting (see docs/deviations.md).
    """
    if mode is Mode.LK:
        return Mode.GR if (lc_complete_1 and not in_target_lane) else Mode.LK
    if mode is Mode.GR:
        if in_target_lane:
            return Mode.LK if lc_complete_p else Mode.GR
        return Mode.LC if (r_satisfied and lc_feasible) else Mode.GR
    # LC
    if lc_complete:
        return Mode.LK if (lc_complete_p or not hold_slot) else Mode.GR
    return Mode.LC if lc_feasible else Mode.LK


def passive_transition(mode: Mode, *, all_feasible: bool, lc_complete: bool,
                       any_infeasible: bool, in_target_lane: bool) -> Mode:
    """Passive baseline (Fig. 4a), two modes: LK -> LC only when every CAV still in the
    OL is LC-feasible at the same step; LC -> LK when done or when any CAV's LC fails."""
    if mode is Mode.LK:
        return Mode.LC if (not in_target_lane and all_feasible) else Mode.LK
    if lc_complete or any_infeasible:
        return Mode.LK
    return Mode.LC
