"""``auto``: the facilitator is chosen online.

While no CAV has changed lanes, every step tries the whole platoon at once, then each CAV
alone, front to back; the first CAV whose own lane change is feasible becomes the
facilitator (the others form up ahead of it, as in ``facilitator:K``). If the facilitator
aborts before it reaches the TL, the role is free again and the choice starts over. Once
the facilitator is in the TL the strategy is the facilitator strategy with that CAV.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from platoonlc.coordination.strategies.facilitator import FacilitatorStrategy
from platoonlc.planning.mpc import Mode

if TYPE_CHECKING:
    from platoonlc.coordination.perception import Predictions, Snapshot
    from platoonlc.coordination.strategies.protocol import AgentT, CoordinatorView
    from platoonlc.planning.mpc import PlanResult


class AutoStrategy(FacilitatorStrategy):
    """The facilitator strategy with the facilitator chosen by whoever first can go."""

    def __init__(self) -> None:
        super().__init__("auto", 1)

    def start(self, coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
              adopted: dict[int, PlanResult]) -> bool:
        switched, trials, solved, fresh = self.platoon_trial(coord, snap, pred, adopted)
        if switched:
            return True
        if len(fresh) < len(coord.agents):
            # Someone is in the TL or changing lanes: the role is taken (not reached here
            # while the facilitator is in LC or GR; kept for abort paths of the others).
            return super().start(coord, snap, pred, adopted)
        for a in fresh:
            res = trials[a.index] if a.index in solved else coord.group_trial(
                [a], snap, pred, False)[0][a.index]
            if res is not None:
                if a is not coord.fac:
                    coord.set_facilitator(a)
                a.mode = Mode.LC
                adopted[a.index] = res
                return False
        return False
