"""Scenes: the initial condition of one closed-loop run."""

from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.scenarios.scene import Scene, VehicleSpec, load_scene

__all__ = ["Scene", "VehicleSpec", "builtin_scene", "load_scene"]
