"""Coordination: per-CAV finite-state machines, the strategy library, V2V plan sharing."""

from platoonlc.coordination.coordinator import Coordinator
from platoonlc.coordination.fsm import (
    facilitator_transition,
    follower_transition,
    passive_transition,
)
from platoonlc.coordination.strategies import STRATEGIES, make_strategy

__all__ = ["Coordinator", "STRATEGIES", "facilitator_transition", "follower_transition",
           "make_strategy", "passive_transition"]
