"""Statistics of paired benchmark runs: the same scenes, two strategies or two versions."""

from __future__ import annotations

import math


def mcnemar_exact(gained: int, lost: int) -> float:
    """Exact two-sided p-value of McNemar's test for paired binary outcomes: the chance,
    were a pair as likely to change one way as the other, of a split of the
    ``gained + lost`` discordant pairs at least as uneven as this one (the binomial
    distribution with p = 1/2); 1.0 without discordant pairs. A small value says the
    change of outcomes has a direction; a large one, that it is no more than pairs
    flipping both ways, as closed-loop runs do when their paths part by a solver's
    tolerance."""
    n = gained + lost
    k = min(gained, lost)
    # In integers: 2.0 ** n overflows a float past n = 1023.
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n)
