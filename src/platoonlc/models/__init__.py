"""Road and vehicle models shared by the simulator (numpy) and the planner (CasADi)."""

from platoonlc.models.road import Road
from platoonlc.models.vehicle import VehicleParams, bicycle_rhs, euler_step

__all__ = ["Road", "VehicleParams", "bicycle_rhs", "euler_step"]
