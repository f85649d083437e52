"""The facilitator strategy of the paper (Fig. 4b), with any CAV as the facilitator.

``facilitator`` is the paper's: CAV 1, the platoon's front CAV. ``facilitator:K`` makes
CAV K the facilitator (``facilitator:last`` the rear one). The facilitator changes lanes
first, alone, then regulates the gap ahead of itself in the TL (GR) until the others have
moved into it; the others form up ahead of it in their platoon order (slots of
:meth:`Coordinator.set_facilitator`), move to their slots in GR and change lanes there,
front to back. Whenever the whole platoon, or every CAV still waiting, can change lanes at
once, it does (docs/deviations.md#simultaneous-followers).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from platoonlc.coordination.fsm import facilitator_transition, follower_transition
from platoonlc.coordination.strategies.base import Strategy
from platoonlc.planning.mpc import Mode

if TYPE_CHECKING:
    from platoonlc.coordination.perception import Predictions, Snapshot
    from platoonlc.coordination.strategies.protocol import AgentT, CoordinatorView, Trials
    from platoonlc.planning.mpc import PlanResult


class FacilitatorStrategy(Strategy):
    """Facilitator: LK -> LC -> GR -> LK; the others: LK -> GR -> LC -> GR -> LK."""

    def __init__(self, name: str, k: int | None):
        self.name = name
        #: 1-based index of the facilitator, None for the last CAV
        self.k = k

    def setup(self, coord: CoordinatorView[AgentT]) -> None:
        coord.set_facilitator(coord.agents[-1] if self.k is None else coord.agents[self.k - 1])

    @staticmethod
    def platoon_trial(coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
                      adopted: dict[int, PlanResult]
                      ) -> tuple[bool, Trials, set[int], list[AgentT]]:
        """The whole platoon at once, while nobody has left the OL: (switched, trials,
        solved, fresh), ``fresh`` the CAVs in LK in the OL."""
        fresh = [a for a in coord.agents if a.mode is Mode.LK and not a.in_tl]
        if len(fresh) == len(coord.agents) > 1:
            switched, trials, solved = coord.go_together(fresh, snap, pred, adopted)
            for a in fresh:
                a.lc_with_platoon = switched
            return switched, trials, solved, fresh
        return False, {}, set(), fresh

    def start(self, coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
              adopted: dict[int, PlanResult]) -> bool:
        """LK -> LC of the facilitator, or of the whole platoon at once if that is feasible
        (True then: the step's modes are decided)."""
        f = coord.facilitator()
        switched, trials, solved, _ = self.platoon_trial(coord, snap, pred, adopted)
        if switched:
            return True
        # At most one trial solve per CAV and step: if the platoon trial already solved
        # the facilitator's problem, its answer stands for this step.
        if f.index in solved:
            res = trials[f.index]
        else:
            res = coord.group_trial([f], snap, pred, False)[0][f.index]
        f.mode = facilitator_transition(f.mode, lc_feasible=res is not None,
                                        lc_complete=False, lc_complete_p=False,
                                        in_target_lane=False)
        if res is not None:
            adopted[f.index] = res
        return False

    def modes(self, coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
              complete: dict[int, bool], adopted: dict[int, PlanResult]) -> None:
        for a in coord.agents:
            coord.settle(a, complete)
        f = coord.facilitator()
        others = coord.formation
        co = coord.cfg.coordination
        lc_p = all(b.in_tl for b in others)
        f.mode = facilitator_transition(f.mode, lc_feasible=f.mode is Mode.LC,
                                        lc_complete=f.in_tl, lc_complete_p=lc_p,
                                        in_target_lane=f.in_tl)
        # LC_complete^1 as the followers read it (coordination.sequence_from_crossing: the
        # facilitator's lane change is committed).
        lc_1 = coord.committed(f, snap)
        for b in others:
            b.mode = follower_transition(b.mode, lc_feasible=b.mode is Mode.LC,
                                         lc_complete=b.in_tl, lc_complete_1=lc_1,
                                         lc_complete_p=lc_p, r_satisfied=False,
                                         in_target_lane=b.in_tl,
                                         hold_slot=coord.holds_slot(b, snap))
        if f.mode is Mode.LK and not f.in_tl and self.start(coord, snap, pred, adopted):
            return
        # Whenever every CAV still in the OL can change lanes at once, they all do,
        # wherever they are: the baseline's move, so that the facilitator strategy takes
        # every simultaneous opening it meets (for the superset property; docs/deviations
        # 29). Tried only when every pre-check passes; a CAV whose slot trial below also
        # runs then solves twice in that step.
        waiting = coord.waiting()
        if (co.simultaneous_followers and waiting and (f.in_tl or f.mode is Mode.LC)
                and coord.go_together(waiting, snap, pred, adopted)[0]):
            return
        # GR -> LC at the slots, front to back: a CAV is ready at its slot once every CAV
        # ahead of it in the formation is in the TL or ready too (a contiguous group may
        # go at once).
        ready = []
        for pos, b in enumerate(others):
            if b.in_tl or b.mode is Mode.LC:
                continue
            if b.mode is Mode.GR and coord.r_satisfied(b, snap) and (
                    not co.merge_front_to_back
                    or all(c.in_tl or c in ready for c in others[:pos])):
                ready.append(b)
            elif co.merge_front_to_back:
                break
        if ready:
            trials, _ = coord.group_trial(ready, snap, pred, all_or_nothing=False)
            for b in ready:
                b.mode = follower_transition(b.mode, lc_feasible=trials[b.index] is not None,
                                             lc_complete=False, lc_complete_1=lc_1,
                                             lc_complete_p=lc_p, r_satisfied=True,
                                             in_target_lane=b.in_tl)
                trial = trials[b.index]
                if trial is not None:
                    adopted[b.index] = trial

    def end_lane_change(self, coord: CoordinatorView[AgentT], a: AgentT, done: bool) -> Mode:
        f = coord.facilitator()
        lc_p = done and all(b.in_tl for b in coord.formation)
        if a is f:
            return facilitator_transition(a.mode, lc_feasible=False, lc_complete=done,
                                          lc_complete_p=lc_p, in_target_lane=done)
        return follower_transition(a.mode, lc_feasible=False, lc_complete=done,
                                   lc_complete_1=True, lc_complete_p=lc_p, r_satisfied=False,
                                   in_target_lane=done,
                                   hold_slot=coord.snapshot is not None
                                   and coord.holds_slot(a, coord.snapshot))
