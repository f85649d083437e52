"""MPC path planning (paper eq. 6)."""

from platoonlc.planning.mpc import Mode, MPCPlanner, PlanRequest, PlanResult

__all__ = ["Mode", "MPCPlanner", "PlanRequest", "PlanResult"]
