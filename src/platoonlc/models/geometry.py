"""Footprints, lane membership, leaders and collisions in the Frenet frame.

A vehicle's footprint is a rectangle of its length and width centred at (s, e_y) and
rotated by e_psi. Collision checks use the separating-axis test on those rectangles.
"""

from __future__ import annotations

import numpy as np


def lateral_overlap(e_y, width, lo, hi):
    """True where the lateral extent [e_y - w/2, e_y + w/2] overlaps the band [lo, hi]."""
    e_y = np.asarray(e_y, float)
    half = 0.5 * np.asarray(width, float)
    return (e_y + half > lo) & (e_y - half < hi)


def _distances_ahead(s, e_y, width, band_lo, band_hi, rows=None) -> np.ndarray:
    """dist[i, j] = s_j - s_i where vehicle j is ahead of i (ties broken by index) and its
    footprint overlaps i's band, else inf; with ``rows``, only the rows i of ``rows``
    (dist[k, j] for i = rows[k])."""
    n = s.size
    i = np.arange(n) if rows is None else np.asarray(rows)
    ds = s[None, :] - s[i, None]  # ds[k, j] = s_j - s_i
    half = 0.5 * np.asarray(width, float)
    ov = ((e_y[None, :] + half[None, :]) > band_lo[i, None]) & (
        (e_y[None, :] - half[None, :]) < band_hi[i, None])
    ahead = (ds > 0) | ((ds == 0) & (np.arange(n)[None, :] > i[:, None]))
    cand = ov & ahead
    cand[np.arange(i.size), i] = False
    return np.where(cand, ds, np.inf)


def leaders(s, e_y, width, length, band_lo, band_hi, rows=None):
    """For every vehicle, the nearest vehicle ahead whose footprint overlaps its band.

    Args:
        s, e_y, width, length: arrays over vehicles [m].
        band_lo, band_hi: per-vehicle lateral band (its lane) [m].
        rows: only the vehicles of these rows (default: all); the others are candidate
            leaders all the same.

    Returns:
        (index of the leader or -1, bumper-to-bumper gap [m] or inf), per vehicle of
        ``rows``.
    """
    s = np.asarray(s, float)
    length = np.asarray(length, float)
    i = np.arange(s.size) if rows is None else np.asarray(rows)
    dist = _distances_ahead(s, e_y, width, band_lo, band_hi, i)
    m = i.size
    j = np.argmin(dist, axis=1)
    has = np.isfinite(dist[np.arange(m), j])
    idx = np.where(has, j, -1)
    gap = np.where(has, dist[np.arange(m), j] - 0.5 * (length[i] + length[j]), np.inf)
    return idx, gap


def leaders_ahead(s, e_y, width, length, band_lo, band_hi, k):
    """For every vehicle, the ``k`` nearest vehicles ahead whose footprints overlap its band,
    nearest first (the first row is :func:`leaders`).

    Returns:
        (k x n index or -1, k x n net gap [m] or inf): the net gap to the j-th vehicle
        ahead is the bumper distance to it less the lengths of the vehicles between, the
        sum of the j gaps of the chain (Treiber, Kesting and Helbing's 2006 multi-
        anticipation reads the vehicles ahead so).
    """
    s = np.asarray(s, float)
    length = np.asarray(length, float)
    n = s.size
    dist = _distances_ahead(s, e_y, width, band_lo, band_hi)
    k = min(k, max(n - 1, 1))
    order = np.argsort(dist, axis=1, kind="stable")[:, :k].T  # k x n
    d = np.take_along_axis(dist.T, order, axis=0)
    has = np.isfinite(d)
    idx = np.where(has, order, -1)
    ln = length[order]
    between = np.cumsum(ln, axis=0) - ln  # lengths of the vehicles before the j-th
    gap = np.where(has, d - 0.5 * (length[None, :] + ln) - between, np.inf)
    return idx, gap


def turned_extent(psi, length, width):
    """(along s, across) [m]: the sides of the axis-aligned box around each footprint
    turned by its heading ``psi`` [rad]."""
    c, si = np.abs(np.cos(psi)), np.abs(np.sin(psi))
    return c * length + si * width, si * length + c * width


def turned_leaders(s, e_y, psi, width, length, rows=None):
    """:func:`leaders` of the footprints turned by their headings: each vehicle's band is
    its own turned lateral extent, and every gap is between the turned boxes (``rows``:
    only those vehicles' leaders, as in :func:`leaders`)."""
    along, across = turned_extent(psi, length, width)
    return leaders(s, e_y, across, along, e_y - 0.5 * across, e_y + 0.5 * across, rows)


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


def collisions(s, e_y, psi, length, width) -> list[tuple[int, int]]:
    """Index pairs (i < j) of vehicles whose footprints overlap."""
    s = np.asarray(s, float)
    ds = np.abs(s[:, None] - s[None, :])
    dy = np.abs(e_y[:, None] - e_y[None, :])
    # Broad phase: the axis-aligned boxes around the rotated footprints must overlap.
    along, across = turned_extent(psi, length, width)
    hx, hy = 0.5 * along, 0.5 * across
    near = (ds < hx[:, None] + hx[None, :]) & (dy < hy[:, None] + hy[None, :])
    ii, jj = np.nonzero(np.triu(near, k=1))
    out = []
    for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
        if rectangles_overlap((s[i], e_y[i], psi[i], length[i], width[i]),
                              (s[j], e_y[j], psi[j], length[j], width[j])):
            out.append((i, j))
    return out
