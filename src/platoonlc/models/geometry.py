"""Footprints, lane membership, leaders and collisions in the Frenet frame.

A vehicle's footprint is a rectangle of its length and width centred at (s, e_y) and
rotated by e_psi. Collision checks use the separating-axis test on those rectangles.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np


def lateral_overlap(e_y, width, lo, hi):
    """True where the lateral extent [e_y - w/2, e_y + w/2] overlaps the band [lo, hi]."""
    e_y = np.asarray(e_y, float)
    half = 0.5 * np.asarray(width, float)
    return (e_y + half > lo) & (e_y - half < hi)


# The leader searches run several times a step for every vehicle (the human drivers, the
# emergency layer, the log). As numpy expressions over (vehicles x vehicles) matrices they
# cost 86-270 us a call among 93 vehicles. Compiled (numba, cached on disk: a process loads
# them, an installation compiles them once) and walking the vehicles in order of s instead,
# 11-28 us, most of it the call itself, with the same subtractions and the same ties, so
# the same numbers to the bit (tests/models/test_geometry.py holds the matrix form and
# checks the two agree).


def _ahead(s, e_y, width, length, band_lo, band_hi, rows, k, idx, gap):
    """The k x m index (or -1) and net gap (or inf) of the vehicles ahead of the vehicles
    ``rows`` into ``idx`` and ``gap`` (filled with -1 and inf by the caller: compiled code
    that returns arrays pays about 5 us each to hand them back)."""
    n, m = s.size, rows.size
    scan = k == 1 and m < n // 8
    # By s, ties by index: the vehicles ahead of one are those after it in this order.
    order = np.argsort(s, kind="mergesort") if not scan else np.arange(n)
    pos = np.empty(n, np.int64)
    pos[order] = np.arange(n)
    cand_d, cand_j = np.empty(n), np.empty(n, np.int64)
    for r in range(m):
        i = rows[r]
        if scan:
            # A few rows, one leader each: a pass over all vehicles is cheaper than the sort.
            best, lead = np.inf, -1
            for j in range(n):
                ds = s[j] - s[i]
                if j == i or not (ds > 0 or (ds == 0 and j > i)):
                    continue
                half = 0.5 * width[j]
                if e_y[j] + half > band_lo[i] and e_y[j] - half < band_hi[i] and ds < best:
                    best, lead = ds, j
            if lead >= 0:
                idx[0, r] = lead
                gap[0, r] = best - 0.5 * (length[i] + length[lead])
            continue
        c = 0
        for q in range(pos[i] + 1, n):
            j = order[q]
            ds = s[j] - s[i]  # non-decreasing along the walk
            if c >= k and ds > cand_d[c - 1]:
                break  # no later vehicle is nearer than the k-th, nor as near
            half = 0.5 * width[j]
            if e_y[j] + half > band_lo[i] and e_y[j] - half < band_hi[i]:
                cand_d[c], cand_j[c] = ds, j
                c += 1
        # Equal distances in index order, as a stable sort by distance puts them.
        for a in range(1, c):
            d, j = cand_d[a], cand_j[a]
            b = a
            while b > 0 and cand_d[b - 1] == d and cand_j[b - 1] > j:
                cand_d[b], cand_j[b] = cand_d[b - 1], cand_j[b - 1]
                b -= 1
            cand_d[b], cand_j[b] = d, j
        total = 0.0  # the lengths up to the t-th vehicle ahead, summed in order
        for t in range(min(c, k)):
            j = cand_j[t]
            total += length[j]
            idx[t, r] = j
            gap[t, r] = cand_d[t] - 0.5 * (length[i] + length[j]) - (total - length[j])


_ahead_kernel: Callable[..., None] = numba.njit(cache=True)(_ahead)


def _ahead_of(arrays, rows: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_ahead` of the :func:`_arrays` ``arrays``, into new arrays."""
    idx, gap = np.full((k, rows.size), -1, np.int64), np.full((k, rows.size), np.inf)
    _ahead_kernel(*arrays, rows, k, idx, gap)
    return idx, gap


def _arrays(n: int, *xs):
    """Each of ``xs`` as a contiguous float array of ``n`` entries (the kernels' types)."""
    out = []
    for x in xs:
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == (n,)
                and x.flags.c_contiguous):
            x = np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), (n,)))
        out.append(x)
    return out


def leaders(s, e_y, width, length, band_lo, band_hi, rows=None):
    """For every vehicle, the nearest vehicle ahead whose footprint overlaps its band (ahead:
    a larger s, or the same s and a larger index).

    Args:
        s, e_y, width, length: arrays over vehicles [m].
        band_lo, band_hi: per-vehicle lateral band (its lane) [m].
        rows: only the vehicles of these rows (default: all); the others are candidate
            leaders all the same.

    Returns:
        (index of the leader or -1, bumper-to-bumper gap [m] or inf), per vehicle of
        ``rows``.
    """
    n = np.size(s)
    idx, gap = _ahead_of(_arrays(n, s, e_y, width, length, band_lo, band_hi), _rows(n, rows), 1)
    return idx[0], gap[0]


def _rows(n: int, rows) -> np.ndarray:
    """``rows`` (None: all ``n``; a mask; indices) as an int64 index array."""
    if rows is None:
        return np.arange(n)
    rows = np.asarray(rows)
    return np.flatnonzero(rows) if rows.dtype == bool else rows.astype(np.int64).reshape(-1)


def leaders_ahead(s, e_y, width, length, band_lo, band_hi, k):
    """For every vehicle, the ``k`` nearest vehicles ahead whose footprints overlap its band,
    nearest first (the first row is :func:`leaders`).

    Returns:
        (k x n index or -1, k x n net gap [m] or inf): the net gap to the j-th vehicle
        ahead is the bumper distance to it less the lengths of the vehicles between, the
        sum of the j gaps of the chain (Treiber, Kesting and Helbing's 2006 multi-
        anticipation reads the vehicles ahead so).
    """
    n = np.size(s)
    k = min(k, max(n - 1, 1))
    return _ahead_of(_arrays(n, s, e_y, width, length, band_lo, band_hi), np.arange(n), k)


@numba.njit(cache=True)
def turned_extent(psi, length, width):
    """(along s, across) [m]: the sides of the axis-aligned box around each footprint
    turned by its heading ``psi`` [rad] (arrays over vehicles; compiled, numpy's numbers)."""
    along, across = np.empty(psi.size), np.empty(psi.size)
    for i in range(psi.size):
        c, si = abs(math.cos(psi[i])), abs(math.sin(psi[i]))
        along[i] = c * length[i] + si * width[i]
        across[i] = si * length[i] + c * width[i]
    return along, across


def turned_leaders(s, e_y, psi, width, length, rows=None):
    """:func:`leaders` of the footprints turned by their headings: each vehicle's band is
    its own turned lateral extent, and every gap is between the turned boxes (``rows``:
    only those vehicles' leaders, as in :func:`leaders`)."""
    n = np.size(s)
    i = _rows(n, rows)
    lead, gap = np.empty(i.size, np.int64), np.empty(i.size)
    s, e_y, psi, width, length = _arrays(n, s, e_y, psi, width, length)
    turned_leaders_into(s, e_y, psi, width, length, i, lead, gap)
    return lead, gap


@numba.njit(cache=True)
def turned_leaders_into(s, e_y, psi, width, length, rows, lead, gap):
    """:func:`turned_leaders` of the vehicles ``rows`` into ``lead`` and ``gap``; returns
    every vehicle's turned lateral extent [m] (compiled code calls it so)."""
    along, across = turned_extent(psi, length, width)
    idx, g = np.full((1, rows.size), -1, np.int64), np.full((1, rows.size), np.inf)
    _ahead_kernel(s, e_y, across, along, e_y - 0.5 * across, e_y + 0.5 * across, rows, 1,
                  idx, g)
    lead[:], gap[:] = idx[0], g[0]
    return across


def on_rows(n: int, rows, lead: np.ndarray, gap: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leaders and gaps of the vehicles ``rows`` (:func:`leaders` with ``rows``) as arrays
    over all ``n`` vehicles: -1 and inf for the others."""
    lead_all, gap_all = np.full(n, -1), np.full(n, np.inf)
    lead_all[rows], gap_all[rows] = lead, gap
    return lead_all, gap_all


def time_to_collision(gap, closing):
    """Time-to-collision [s] from bumper gaps [m] and closing speeds [m/s]: inf where not
    closing in, 0 where the bodies already overlap (gap <= 0)."""
    ttc = np.where(closing > 0, gap / np.where(closing > 0, closing, 1.0), np.inf)
    return np.where(gap <= 0, 0.0, ttc)


def _corners(s, e_y, psi, length, width):
    c, si = np.cos(psi), np.sin(psi)
    hl, hw = 0.5 * length, 0.5 * width
    dx = np.array([hl, hl, -hl, -hl])
    dy = np.array([hw, -hw, -hw, hw])
    x = s + c * dx - si * dy
    y = e_y + si * dx + c * dy
    return np.stack([x, y], axis=1)


def rectangles_overlap(a, b) -> bool:
    """Separating-axis test of two rectangles given as (s, e_y, psi, length, width)."""
    pa, pb = _corners(*a), _corners(*b)
    for psi in (a[2], b[2]):
        for ax in (np.array([np.cos(psi), np.sin(psi)]), np.array([-np.sin(psi), np.cos(psi)])):
            qa, qb = pa @ ax, pb @ ax
            if qa.max() <= qb.min() or qb.max() <= qa.min():
                return False
    return True


def _near(s, e_y, hx, hy, pairs):
    """The pairs (i, j), i < j, in row-major order, whose axis-aligned boxes of half sides
    ``hx``, ``hy`` overlap (the broad phase of :func:`collisions`) into the rows of
    ``pairs``; returns how many."""
    n, c = s.size, 0
    for i in range(n):
        for j in range(i + 1, n):
            if abs(s[i] - s[j]) < hx[i] + hx[j] and abs(e_y[i] - e_y[j]) < hy[i] + hy[j]:
                pairs[c, 0], pairs[c, 1] = i, j
                c += 1
    return c


_near_kernel: Callable[..., int] = numba.njit(cache=True)(_near)


def near_pairs(s, e_y, hx, hy) -> list[tuple[int, int]]:
    """The pairs (i, j), i < j, in row-major order, whose axis-aligned boxes of half sides
    ``hx``, ``hy`` [m] around (s, e_y) overlap."""
    n = np.size(s)
    if n < 2:
        return []
    pairs = np.empty((n * (n - 1) // 2, 2), np.int64)
    c = _near_kernel(*_arrays(n, s, e_y, hx, hy), pairs)
    return [(int(i), int(j)) for i, j in pairs[:c]]


def collisions(s, e_y, psi, length, width) -> list[tuple[int, int]]:
    """Index pairs (i < j) of vehicles whose footprints overlap."""
    # Broad phase (compiled): the axis-aligned boxes around the rotated footprints must
    # overlap.
    along, across = turned_extent(psi, length, width)
    out = []
    for i, j in near_pairs(s, e_y, 0.5 * along, 0.5 * across):
        if rectangles_overlap((s[i], e_y[i], psi[i], length[i], width[i]),
                              (s[j], e_y[j], psi[j], length[j], width[j])):
            out.append((i, j))
    return out
