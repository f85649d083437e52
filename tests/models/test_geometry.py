"""Footprints, leaders and collision checks."""

import numpy as np
import pytest

from platoonlc.models import geometry
from platoonlc.models.geometry import collisions, leaders, rectangles_overlap


def test_rectangles_overlap_and_separate():
    a = (0.0, 0.0, 0.0, 4.5, 2.0)
    assert rectangles_overlap(a, (4.0, 0.0, 0.0, 4.5, 2.0))
    assert not rectangles_overlap(a, (4.6, 0.0, 0.0, 4.5, 2.0))
    assert not rectangles_overlap(a, (0.0, 2.1, 0.0, 4.5, 2.0))
    # a rotated car reaches further sideways
    assert rectangles_overlap(a, (0.0, 2.5, 0.5, 4.5, 2.0))


def test_collisions_lists_pairs_once():
    s = np.array([0.0, 3.0, 50.0])
    pairs = collisions(s, np.zeros(3), np.zeros(3), np.full(3, 4.5), np.full(3, 2.0))
    assert pairs == [(0, 1)]


def test_leader_is_nearest_ahead_overlapping_the_lane():
    s = np.array([0.0, 30.0, 10.0, 20.0])
    e_y = np.array([0.0, 0.0, 3.8, 1.5])  # vehicle 3 straddles the lane edge
    w = np.full(4, 2.0)
    length = np.full(4, 4.0)
    lo, hi = np.full(4, -1.9), np.full(4, 1.9)
    idx, gap = leaders(s, e_y, w, length, lo, hi)
    assert idx[0] == 3 and gap[0] == 16.0
    assert idx[1] == -1 and np.isinf(gap[1])


def test_the_vehicles_ahead_are_nearest_first_with_the_net_gaps_of_the_chain():
    # Lane 0: vehicles at s = 0, 10, 25, 45 (lengths 4, 5, 4, 6); one in the other lane at
    # s = 5 is nobody's vehicle ahead in lane 0.
    s = np.array([0.0, 10.0, 25.0, 45.0, 5.0])
    e_y = np.array([0.0, 0.0, 0.0, 0.0, -3.8])
    width = np.full(5, 1.8)
    length = np.array([4.0, 5.0, 4.0, 6.0, 4.0])
    lo, hi = np.full(5, -1.9), np.full(5, 1.9)
    idx, gap = geometry.leaders_ahead(s, e_y, width, length, lo, hi, 3)
    first, first_gap = geometry.leaders(s, e_y, width, length, lo, hi)
    assert np.array_equal(idx[0], first) and np.array_equal(gap[0], first_gap)
    assert list(idx[:, 0]) == [1, 2, 3]
    # Net gaps from vehicle 0: 10 - 4.5 = 5.5; + (15 - 4.5) = 16; + (20 - 5) = 31.
    assert gap[:, 0] == pytest.approx([5.5, 16.0, 31.0])
    # Vehicle 2 has one vehicle ahead; the rows after it are empty.
    assert list(idx[:, 2]) == [3, -1, -1] and np.isinf(gap[1:, 2]).all()


def test_leaders_of_some_rows_are_those_rows_of_everyone_s_leaders():
    # Random traffic on two lanes, ties in s included (they are broken by index either way).
    rng = np.random.default_rng(3)
    n = 40
    s = np.round(rng.uniform(0.0, 200.0, n), 0)
    e_y = rng.choice([0.0, 3.7], n) + rng.normal(0.0, 0.4, n)
    width, length = rng.uniform(1.7, 2.1, n), rng.uniform(4.0, 5.5, n)
    lane = np.where(e_y > 1.85, 3.7, 0.0)
    lo, hi = lane - 1.85, lane + 1.85
    every = leaders(s, e_y, width, length, lo, hi)
    for rows in (np.array([0, 7, 8, 39]), np.flatnonzero(rng.random(n) < 0.3), np.arange(n)):
        idx, gap = leaders(s, e_y, width, length, lo, hi, rows=rows)
        assert np.array_equal(idx, every[0][rows]) and np.array_equal(gap, every[1][rows])


def _leaders_ahead_matrix(s, e_y, width, length, band_lo, band_hi, k):
    """The vehicles ahead as numpy matrix expressions (the form the compiled kernels of
    platoonlc.models.geometry replaced): dist[i, j] = s_j - s_i where j is ahead of i (ties
    by index) and overlaps i's band."""
    n = s.size
    i = np.arange(n)
    ds = s[None, :] - s[:, None]
    half = 0.5 * width
    ov = ((e_y + half)[None, :] > band_lo[:, None]) & ((e_y - half)[None, :] < band_hi[:, None])
    ahead = (ds > 0) | ((ds == 0) & (i[None, :] > i[:, None]))
    dist = np.where(ov & ahead & (i[None, :] != i[:, None]), ds, np.inf)
    k = min(k, max(n - 1, 1))
    order = np.argsort(dist, axis=1, kind="stable")[:, :k].T
    d = np.take_along_axis(dist.T, order, axis=0)
    has = np.isfinite(d)
    ln = length[order]
    between = np.cumsum(ln, axis=0) - ln
    return (np.where(has, order, -1),
            np.where(has, d - 0.5 * (length[None, :] + ln) - between, np.inf))


@pytest.mark.parametrize("seed", range(8))
def test_the_compiled_leader_searches_give_the_matrix_forms_numbers_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 120))
    s = np.round(rng.uniform(0.0, 300.0, n) / 5.0) * 5.0  # many ties in s
    e_y = rng.choice([0.0, 3.7, 7.4], n) + rng.normal(0.0, 0.6, n)
    width, length = rng.uniform(1.6, 2.6, n), rng.uniform(3.5, 16.0, n)
    lane = np.round(e_y / 3.7) * 3.7
    lo, hi = lane - 1.85, lane + 1.85
    for k in (1, 3, 5):
        idx, gap = geometry.leaders_ahead(s, e_y, width, length, lo, hi, k)
        ref_idx, ref_gap = _leaders_ahead_matrix(s, e_y, width, length, lo, hi, k)
        assert np.array_equal(idx, ref_idx) and np.array_equal(gap, ref_gap)
    idx, gap = leaders(s, e_y, width, length, lo, hi)
    ref_idx, ref_gap = _leaders_ahead_matrix(s, e_y, width, length, lo, hi, 1)
    assert np.array_equal(idx, ref_idx[0]) and np.array_equal(gap, ref_gap[0])
    # rows as indices or as a mask; one or two rows (searched without sorting)
    mask = rng.random(n) < 0.5
    for rows in (np.flatnonzero(mask), mask, rng.integers(0, n, 1), rng.integers(0, n, 2)):
        r_idx, r_gap = leaders(s, e_y, width, length, lo, hi, rows=rows)
        assert np.array_equal(r_idx, idx[rows]) and np.array_equal(r_gap, gap[rows])


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_broad_phase_finds_the_pairs_of_the_matrix_form(seed):
    """geometry.collisions' broad phase (compiled) against the (vehicles x vehicles)
    matrix form it replaced: the same candidate pairs in the same order, and so the same
    collisions, on crowded scenes with rotated bodies."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 90))
    s = rng.uniform(0.0, 150.0, n)
    e_y = rng.choice([0.0, 3.7], n) + rng.normal(0.0, 1.0, n)
    psi, length = rng.normal(0.0, 0.3, n), rng.uniform(4.0, 12.0, n)
    width = rng.uniform(1.7, 2.6, n)
    along, across = geometry.turned_extent(psi, length, width)
    hx, hy = 0.5 * along, 0.5 * across
    near = ((np.abs(s[:, None] - s[None, :]) < hx[:, None] + hx[None, :])
            & (np.abs(e_y[:, None] - e_y[None, :]) < hy[:, None] + hy[None, :]))
    ii, jj = np.nonzero(np.triu(near, k=1))
    assert geometry.near_pairs(s, e_y, hx, hy) == list(zip(ii.tolist(), jj.tolist(), strict=True))
    ref = [(i, j) for i, j in zip(ii.tolist(), jj.tolist(), strict=True)
           if rectangles_overlap((s[i], e_y[i], psi[i], length[i], width[i]),
                                 (s[j], e_y[j], psi[j], length[j], width[j]))]
    assert collisions(s, e_y, psi, length, width) == ref and len(ii) > len(ref) > 0
