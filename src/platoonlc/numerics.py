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
import numpy as np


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


#: numpy's pairwise summation: blocks of at most this many doubles are summed with
#: eight running sums, longer runs are split in halves.
_PW_BLOCK = 128


@numba.njit(cache=True)
def _block_sum(a: Any, start: int, n: int) -> float:
    """numpy's sum of a block of at most _PW_BLOCK doubles: eight running sums (below
    eight doubles, one)."""
    if n < 8:
        res = 0.0
        for i in range(start, start + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[start], a[start + 1], a[start + 2], a[start + 3]
    r4, r5, r6, r7 = a[start + 4], a[start + 5], a[start + 6], a[start + 7]
    i = 8
    while i < n - n % 8:
        j = start + i
        r0 += a[j]
        r1 += a[j + 1]
        r2 += a[j + 2]
        r3 += a[j + 3]
        r4 += a[j + 4]
        r5 += a[j + 5]
        r6 += a[j + 6]
        r7 += a[j + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@numba.njit(cache=True)
def np_sum(a: Any, start: int, n: int) -> float:
    """``a[start:start + n].sum()`` of a contiguous float array as numpy sums it (its
    pairwise summation, for the same bits), compiled. numpy splits a run longer than a
    block in halves (the first a multiple of eight) and adds the halves' sums; here the
    same tree is walked with a stack (numba's cache cannot link a recursive function
    into another module's)."""
    if n <= _PW_BLOCK:
        return _block_sum(a, start, n)
    seg_start = np.empty(64, np.int64)  # the runs being split, innermost on top
    seg_n = np.empty(64, np.int64)
    seg_done = np.zeros(64, np.int64)  # how many halves of each are on the value stack
    values = np.empty(64)
    top, vtop = 0, 0
    seg_start[0], seg_n[0] = start, n
    while top >= 0:
        m = seg_n[top]
        if m <= _PW_BLOCK:
            values[vtop] = _block_sum(a, seg_start[top], m)
            vtop += 1
            top -= 1
            continue
        half = m // 2
        half -= half % 8
        if seg_done[top] == 2:
            values[vtop - 2] = values[vtop - 2] + values[vtop - 1]
            vtop -= 1
            top -= 1
            continue
        first = seg_done[top] == 0
        seg_done[top] += 1
        top += 1
        seg_start[top] = seg_start[top - 1] + (0 if first else half)
        seg_n[top] = half if first else m - half
        seg_done[top] = 0
    return values[0]
