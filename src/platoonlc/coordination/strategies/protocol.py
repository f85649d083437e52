"""What a strategy may read and do: the typed view of the coordinator and its CAVs that
every :class:`~platoonlc.coordination.strategies.base.Strategy` is handed.

A strategy sets each CAV's FSM ``mode`` (and, through the coordinator, names the
facilitator, marks a lane change complete and runs LC_feasible trials); it reads nothing
else. :class:`~platoonlc.coordination.coordinator.Coordinator` and its ``CAVAgent`` satisfy
these protocols (a test checks it), so the strategies need not import the coordinator, and
a strategy written against this page works with any coordinator that keeps it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, TypeVar, runtime_checkable

if TYPE_CHECKING:
    from platoonlc.config import Config
    from platoonlc.coordination.perception import Predictions, Snapshot
    from platoonlc.planning.mpc import Mode, PlanResult

#: LC_feasible trials of a group: each CAV's trial plan (None: infeasible or not tried),
#: by cav_index.
Trials = dict[int, "PlanResult | None"]


@runtime_checkable
class AgentView(Protocol):
    """One CAV as a strategy sees it.

    Attributes:
        index: its cav_index (1 = the platoon's front CAV) [-].
        mode: its FSM mode, which the strategy sets.
        in_tl: LC_complete^i: it has changed lanes (set through :meth:`CoordinatorView.settle`).
        lc_with_platoon: its lane change is the whole platoon's at once (the strategy sets
            it when a platoon trial switches).
    """

    index: int
    mode: Mode
    in_tl: bool
    lc_with_platoon: bool


#: the coordinator's own CAV type (a strategy reads it as an :class:`AgentView`)
AgentT = TypeVar("AgentT", bound=AgentView)


@runtime_checkable
class CoordinatorView(Protocol[AgentT]):
    """The coordinator as a strategy sees it, generic in the coordinator's CAV type (a
    strategy's methods take ``CoordinatorView[AgentT]`` and read each CAV through
    :class:`AgentView`).

    Attributes:
        agents: the CAVs, front to back.
        cfg: the run's configuration (read only).
        fac: the facilitator, or None (:meth:`set_facilitator`).
        formation: the other CAVs, in the order they form up ahead of the facilitator.
        snapshot: the snapshot of the step being decided.
    """

    agents: list[AgentT]
    cfg: Config
    fac: AgentT | None
    formation: list[AgentT]
    snapshot: Snapshot | None

    def set_facilitator(self, fac: AgentT | None) -> None:
        """Name the facilitator (None: none); the formation and its slots follow."""

    def facilitator(self) -> AgentT:
        """The facilitator, in a strategy that has named one (an error otherwise)."""

    def settle(self, a: AgentT, complete: dict[int, bool]) -> None:
        """Mark ``a`` in the TL if it is in LC and its LC_complete (``complete``) holds."""

    def committed(self, a: AgentT, snap: Snapshot) -> bool:
        """Whether ``a``'s lane change is committed (its centre in the TL, or complete)."""

    def holds_slot(self, a: AgentT, snap: Snapshot) -> bool:
        """Whether ``a``, a follower, keeps regulating its slot (it has not merged behind
        the facilitator)."""

    def r_satisfied(self, a: AgentT, snap: Snapshot) -> bool:
        """Whether follower ``a`` has reached its slot (r_satisfied of Table 1)."""

    def waiting(self) -> list[AgentT]:
        """The followers still in the OL and not changing lanes."""

    def group_trial(self, group: list[AgentT], snap: Snapshot, pred: Predictions,
                    all_or_nothing: bool) -> tuple[Trials, set[int]]:
        """LC_feasible of each CAV of ``group`` changing lanes together: (each one's trial
        plan or None, the indices that were solved)."""

    def go_together(self, group: list[AgentT], snap: Snapshot, pred: Predictions,
                    adopted: dict[int, PlanResult]) -> tuple[bool, Trials, set[int]]:
        """The group trial, all or nothing; on success every CAV of ``group`` is in LC with
        its trial plan in ``adopted``: (switched, trials, solved)."""
