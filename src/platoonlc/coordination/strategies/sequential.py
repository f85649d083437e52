"""One CAV at a time, in a fixed order, without a facilitator: ``leader-first`` (CAV 1,
2, ..., n) and ``last-first`` (CAV n, ..., 1).

The CAV whose turn it is changes lanes as soon as its own lane change is feasible (a solo
trial every step); the others keep their lane, following the traffic ahead of them. The
next CAV's turn begins once the previous one's lane change is complete; an aborted lane
change is tried again. Nobody opens a gap: each CAV takes what the TL traffic leaves.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from platoonlc.coordination.strategies.base import Strategy
from platoonlc.planning.mpc import Mode

if TYPE_CHECKING:
    from platoonlc.coordination.perception import Predictions, Snapshot
    from platoonlc.coordination.strategies.protocol import AgentT, CoordinatorView
    from platoonlc.planning.mpc import PlanResult


class SequentialStrategy(Strategy):
    """LK -> LC for the CAV whose turn it is, when its LC is feasible; LC -> LK when it is
    complete (the turn passes on) or infeasible (abort, the turn stays)."""

    def __init__(self, name: str, leader_first: bool):
        self.name = name
        self.leader_first = leader_first

    def order(self, coord: CoordinatorView[AgentT]) -> list[AgentT]:
        """The CAVs in the order they change lanes."""
        return list(coord.agents) if self.leader_first else coord.agents[::-1]

    def modes(self, coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
              complete: dict[int, bool], adopted: dict[int, PlanResult]) -> None:
        for a in coord.agents:
            coord.settle(a, complete)
            if a.mode is Mode.LC and a.in_tl:
                a.mode = Mode.LK
        turn = next((a for a in self.order(coord) if not a.in_tl), None)
        if turn is None or turn.mode is not Mode.LK:
            return
        res = coord.group_trial([turn], snap, pred, all_or_nothing=False)[0][turn.index]
        if res is not None:
            turn.mode = Mode.LC
            adopted[turn.index] = res
