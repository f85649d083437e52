"""Footprints, leaders and collision checks."""

import numpy as np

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
