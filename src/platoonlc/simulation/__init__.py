"""Closed-loop simulation of the platoon in traffic."""

from platoonlc.simulation.simulator import RunResult, simulate

__all__ = ["RunResult", "simulate"]
