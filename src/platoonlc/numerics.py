"""Helpers of the compiled (numba) code that must give the numbers of the numpy and Python
code it replaces to the bit: numpy's elementwise ``minimum`` and ``maximum`` on two floats,
and a function's copy with other globals (so that one source serves several forms).

numpy's pick differs from Python's ``min`` and ``max`` where the two are equal: it returns
the second (measured here: ``np.minimum(-0.0, 0.0)`` is 0.0, ``min(-0.0, 0.0)`` is -0.0),
and it returns a NaN of either argument.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import Any

import numba


def rebound(f: Callable, **names: Any) -> Callable:
    """A copy of the function ``f`` with its global ``names`` bound to other values (a
    module to compute with, or compiled functions in place of the Python ones it calls)."""
    return types.FunctionType(f.__code__, {**f.__globals__, **names}, f.__name__,
                              f.__defaults__, f.__closure__)


@numba.njit(cache=True)
def np_min(a: float, b: float) -> float:
    """``np.minimum(a, b)`` of two floats, compiled."""
    return a if (a < b or a != a) else b


@numba.njit(cache=True)
def np_max(a: float, b: float) -> float:
    """``np.maximum(a, b)`` of two floats, compiled."""
    return a if (a > b or a != a) else b
