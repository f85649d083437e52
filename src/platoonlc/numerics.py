"""numpy's elementwise ``minimum`` and ``maximum`` on two floats, for compiled code that
must give numpy's numbers to the bit.

numpy's pick differs from Python's ``min`` and ``max`` where the two are equal: it returns
the second (measured here: ``np.minimum(-0.0, 0.0)`` is 0.0, ``min(-0.0, 0.0)`` is -0.0),
and it returns a NaN of either argument.
"""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def np_min(a: float, b: float) -> float:
    """``np.minimum(a, b)`` of two floats, compiled."""
    return a if (a < b or a != a) else b


@numba.njit(cache=True)
def np_max(a: float, b: float) -> float:
    """``np.maximum(a, b)`` of two floats, compiled."""
    return a if (a > b or a != a) else b
