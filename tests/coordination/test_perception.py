"""The bounds other vehicles put on a CAV's plan: the compiled forms against their numpy
forms, to the bit."""

import numpy as np
import pytest

from platoonlc.coordination.perception import (
    Predictions,
    Snapshot,
    front_bound,
    occupies,
    rear_bound,
)


def _numpy_front(me, rows, snap, pred, d_gap, brake=None, every_stage=False):
    """front_bound as numpy expressions (the form the compiled one replaced)."""
    ahead = rows[(snap.s[rows] > snap.s[me]) & (rows != me)]
    if ahead.size == 0:
        return np.full(pred.s.shape[1], np.inf)
    ds = d_gap + 0.5 * (snap.length[me] + snap.length[ahead])
    bound = pred.s[ahead] - ds[:, None]
    if pred.s_margin is not None:
        bound = bound - pred.s_margin[ahead]
    if brake is None:
        return np.min(bound, axis=0)
    b = np.asarray(brake, float)
    b = b[ahead] if b.ndim else b
    if every_stage:
        out = np.min(bound + pred.v[ahead] ** 2 / (2.0 * (b[:, None] if b.ndim else b)),
                     axis=0)
    else:
        out = np.min(bound, axis=0)
        out[-1] = np.min(bound[:, -1] + pred.v[ahead, -1] ** 2 / (2.0 * b))
    out[0] = np.min(snap.s[ahead] + snap.v[ahead] ** 2 / (2.0 * b) - ds)
    return out


def _numpy_rear(me, rows, snap, pred, d_gap):
    behind = rows[(snap.s[rows] <= snap.s[me]) & (rows != me)]
    if behind.size == 0:
        return np.full(pred.s.shape[1], -np.inf)
    out = pred.s[behind] + (d_gap + 0.5 * (snap.length[me] + snap.length[behind]))[:, None]
    if pred.s_margin is not None:
        out = out + pred.s_margin[behind]
    return np.max(out, axis=0)


def _numpy_occupies(pred, rows, width, band):
    half = 0.5 * width[rows, None]
    e_y = pred.e_y[rows]
    return np.any((e_y + half > band[0]) & (e_y - half < band[1]), axis=1)


@pytest.mark.parametrize("margin", [False, True])
def test_the_compiled_bounds_give_the_numpy_forms_numbers_to_the_bit(margin):
    rng = np.random.default_rng(11)
    n, stages = 60, 41
    s = rng.uniform(0.0, 300.0, n)
    s[7] = s[3]  # a tie in s: not ahead, but behind
    v = rng.uniform(0.0, 30.0, n)
    snap = Snapshot(s=s, e_y=rng.uniform(-5.0, 1.0, n), e_psi=np.zeros(n), v=v,
                    a=np.zeros(n), delta=np.zeros(n), length=rng.uniform(4.0, 12.0, n),
                    width=rng.uniform(1.7, 2.6, n), is_cav=np.zeros(n, bool),
                    cav_index=np.zeros(n, int))
    t = 0.1 * np.arange(stages)
    pv = v[:, None] + rng.normal(0.0, 1.0, (n, 1)) * t
    pred = Predictions(s=s[:, None] + pv * t, e_y=snap.e_y[:, None] + 0.05 * t * rng.normal(
        0.0, 1.0, (n, 1)), v=pv, s_margin=rng.uniform(0.0, 2.0, (n, stages)) if margin else None)
    brakes = [None, 3.0, rng.uniform(6.0, 9.0, n)]
    for me in (3, 7, int(np.argmax(s)), int(np.argmin(s))):
        for rows in (np.arange(n), rng.choice(n, 20, replace=False), np.arange(0)):
            for brake in brakes:
                for every in (False, True):
                    got = front_bound(me, rows, snap, pred, 2.0, brake, every)
                    assert got.tobytes() == _numpy_front(me, rows, snap, pred, 2.0, brake,
                                                         every).tobytes()
            assert rear_bound(me, rows, snap, pred, 2.0).tobytes() == \
                _numpy_rear(me, rows, snap, pred, 2.0).tobytes()
    for band in ((-1.9, 1.9), (-5.7, -1.9), (2.0, 3.0)):
        rows = np.arange(n)
        assert np.array_equal(occupies(pred, rows, snap.width, band),
                              _numpy_occupies(pred, rows, snap.width, band))
