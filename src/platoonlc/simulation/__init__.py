"""Closed-loop simulation of the platoon in traffic."""

from platoonlc.simulation.simulator import RunResult, Simulation, VehicleStates, simulate

__all__ = ["RunResult", "Simulation", "VehicleStates", "simulate"]
