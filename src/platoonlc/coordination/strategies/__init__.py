"""The library of lane-change strategies (one module each; see :mod:`.base`).

Names, as the CLI and the results spell them:

* ``passive``: the paper's baseline, the whole platoon at once or nobody;
* ``facilitator``: the paper's strategy, CAV 1 as the facilitator;
* ``facilitator:K``: CAV K as the facilitator (``facilitator:last``: the rear CAV);
* ``leader-first`` / ``last-first``: one CAV at a time, front to back / back to front,
  no facilitator;
* ``auto``: the facilitator chosen online, whoever first can change lanes.

``all`` (benchmark ``--strategies all``) stands for :data:`STRATEGIES`.
"""

from __future__ import annotations

from collections.abc import Callable

from platoonlc.coordination.strategies.auto import AutoStrategy
from platoonlc.coordination.strategies.base import Strategy
from platoonlc.coordination.strategies.facilitator import FacilitatorStrategy
from platoonlc.coordination.strategies.passive import PassiveStrategy
from platoonlc.coordination.strategies.sequential import SequentialStrategy
from platoonlc.errors import ConfigError

#: every strategy without a parameter, by name
REGISTRY: dict[str, Callable[[], Strategy]] = {
    "passive": PassiveStrategy,
    "facilitator": lambda: FacilitatorStrategy("facilitator", 1),
    "facilitator:last": lambda: FacilitatorStrategy("facilitator:last", None),
    "leader-first": lambda: SequentialStrategy("leader-first", leader_first=True),
    "last-first": lambda: SequentialStrategy("last-first", leader_first=False),
    "auto": AutoStrategy,
}

#: what ``--strategies all`` runs
STRATEGIES = tuple(REGISTRY)

#: the paper's pair, the default of the benchmark
PAPER_STRATEGIES = ("facilitator", "passive")

FACILITATOR_PREFIX = "facilitator:"


def strategy_name(spec: str) -> str:
    """The canonical name of ``spec`` (``facilitator:1`` is ``facilitator``); ConfigError
    with the choices if it names no strategy."""
    spec = str(spec).strip()
    if spec in REGISTRY:
        return spec
    if spec.startswith(FACILITATOR_PREFIX):
        k = spec[len(FACILITATOR_PREFIX):]
        if k.isdigit() and int(k) >= 1:
            return "facilitator" if int(k) == 1 else f"{FACILITATOR_PREFIX}{int(k)}"
    raise ConfigError(f"unknown strategy {spec!r}; choose from "
                      f"{', '.join(STRATEGIES)} or facilitator:K (K = 1, 2, ...)")


def make_strategy(spec: str, n_cavs: int) -> Strategy:
    """The strategy ``spec`` for a platoon of ``n_cavs`` CAVs."""
    name = strategy_name(spec)
    if name in REGISTRY:
        return REGISTRY[name]()
    k = int(name[len(FACILITATOR_PREFIX):])
    if k > n_cavs:
        raise ConfigError(f"strategy {spec!r}: the platoon has only {n_cavs} CAVs")
    return FacilitatorStrategy(name, k)


__all__ = ["PAPER_STRATEGIES", "REGISTRY", "STRATEGIES", "Strategy", "make_strategy",
           "strategy_name"]
