"""The passive baseline (paper Fig. 4a): the platoon changes lanes only as one block, when
every CAV still in the OL can change lanes at the same step."""

from __future__ import annotations

from typing import TYPE_CHECKING

from platoonlc.coordination.fsm import passive_transition
from platoonlc.coordination.strategies.base import Strategy
from platoonlc.planning.mpc import Mode

if TYPE_CHECKING:
    from platoonlc.coordination.perception import Predictions, Snapshot
    from platoonlc.coordination.strategies.protocol import AgentT, CoordinatorView
    from platoonlc.planning.mpc import PlanResult


class PassiveStrategy(Strategy):
    """LK -> LC when every waiting CAV is LC-feasible at once; LC -> LK when done, or when
    any CAV's lane change fails (then all abort)."""

    name = "passive"
    joint_abort = True

    def modes(self, coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
              complete: dict[int, bool], adopted: dict[int, PlanResult]) -> None:
        for a in coord.agents:
            coord.settle(a, complete)
            if a.mode is Mode.LC and a.in_tl:
                a.mode = passive_transition(a.mode, all_feasible=False, lc_complete=True,
                                            any_infeasible=False, in_target_lane=True)
        waiting = [a for a in coord.agents if not a.in_tl]
        if waiting and all(a.mode is Mode.LK for a in waiting):
            trials, _ = coord.group_trial(waiting, snap, pred, all_or_nothing=True)
            go = all(trials.values())
            for a in waiting:
                a.mode = passive_transition(a.mode, all_feasible=go, lc_complete=False,
                                            any_infeasible=False, in_target_lane=False)
                trial = trials[a.index]
                if go and trial is not None:
                    adopted[a.index] = trial

    def end_lane_change(self, coord: CoordinatorView[AgentT], a: AgentT, done: bool) -> Mode:
        return passive_transition(a.mode, all_feasible=False, lc_complete=done,
                                  any_infeasible=not done, in_target_lane=done)
