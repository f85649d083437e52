"""The interface of a lane-change strategy.

A strategy decides, at every step, the FSM mode of every CAV (eq. 5): it reads the FSM
inputs (LC_complete, LC_feasible through the coordinator's trials, r_satisfied), names the
facilitator if it has one (:meth:`CoordinatorView.set_facilitator`, which also gives the
formation and the gap each CAV aims at in GR), and sets the merge order. Everything else,
requests, trials, solves, V2V and the fallback, is the coordinator's; what a strategy may
read and call is :mod:`platoonlc.coordination.strategies.protocol`. Adding a strategy is
adding one module with one subclass of :class:`Strategy` and its name in
:data:`platoonlc.coordination.strategies.REGISTRY`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from platoonlc.planning.mpc import Mode

if TYPE_CHECKING:
    from platoonlc.coordination.perception import Predictions, Snapshot
    from platoonlc.coordination.strategies.protocol import AgentT, CoordinatorView
    from platoonlc.planning.mpc import PlanResult


class Strategy:
    """Base class of the strategies.

    Attributes:
        name: the strategy's name as the CLI and the results spell it.
        joint_abort: if any CAV's lane change fails, every CAV in LC aborts (the passive
            baseline changes lanes as one block); otherwise only the one that failed.
    """

    name: str = ""
    joint_abort: bool = False

    def setup(self, coord: CoordinatorView[AgentT]) -> None:
        """Called once, when the coordinator is built (e.g. to name the facilitator)."""

    def modes(self, coord: CoordinatorView[AgentT], snap: Snapshot, pred: Predictions,
              complete: dict[int, bool], adopted: dict[int, PlanResult]) -> None:
        """Set every CAV's ``mode`` for this step. ``complete`` holds LC_complete^i; a trial
        plan put into ``adopted`` is the CAV's plan of this step (no second solve)."""
        raise NotImplementedError

    def end_lane_change(self, coord: CoordinatorView[AgentT], a: AgentT, done: bool) -> Mode:
        """The mode after CAV ``a``'s LC solve failed: ``done`` if the lane change ends with
        the CAV in the TL (it is then already marked so), else it aborts to the OL."""
        return Mode.LK
