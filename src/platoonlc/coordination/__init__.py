"""Coordination: per-CAV finite-state machines, strategies, V2V plan sharing."""

from platoonlc.coordination.fsm import (
    facilitator_transition,
    follower_transition,
    passive_transition,
)
from platoonlc.coordination.strategies import STRATEGIES, Coordinator

__all__ = ["Coordinator", "STRATEGIES", "facilitator_transition", "follower_transition",
           "passive_transition"]
