"""A strategy chosen from outside, while the run goes on (the RL environments of
:mod:`platoonlc.envs`).

Until :meth:`AgentStrategy.commit` every CAV keeps its lane (LK: it drives on, nobody
starts a lane change). ``commit(coord, name)`` hands the run to the library strategy
``name`` (``passive``, ``facilitator:K``, ...) from that step on, as if it had run from the
start: its set-up (the facilitator and the formation's slots) is made then, so that a
commit before the first step gives the strategy's own run.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from platoonlc.coordination.strategies.base import Strategy

if TYPE_CHECKING:
    from platoonlc.coordination.perception import Predictions, Snapshot
    from platoonlc.coordination.strategies.protocol import AgentT, CoordinatorView
    from platoonlc.planning.mpc import Mode, PlanResult


class AgentStrategy(Strategy):
    """Every CAV keeps its lane until the agent commits to a strategy; then that one."""

    name = "agent"

    def __init__(self) -> None:
        self.delegate: Strategy | None = None

    @property
    def joint_abort(self) -> bool:  # type: ignore[override]
        return bool(self.delegate is not None and self.delegate.joint_abort)

    def commit(self, coord: CoordinatorView[AgentT], spec: str) -> None:
        """Run the strategy ``spec`` from now on (once: a second commit is an error)."""
        from platoonlc.coordination.strategies import make_strategy

        if self.delegate is not None:
            raise RuntimeError(f"already committed to {self.delegate.name}")
        self.delegate = make_strategy(spec, len(coord.agents))
        self.delegate.setup(coord)
        self.name = f"agent:{self.delegate.name}"

    def modes(self, coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
              complete: dict[int, bool], adopted: dict[int, PlanResult]) -> None:
        if self.delegate is not None:
            self.delegate.modes(coord, snap, pred, complete, adopted)
            return
        for a in coord.agents:
            coord.settle(a, complete)

    def end_lane_change(self, coord: CoordinatorView[AgentT], a: AgentT, done: bool) -> Mode:
        if self.delegate is not None:
            return self.delegate.end_lane_change(coord, a, done)
        return super().end_lane_change(coord, a, done)
