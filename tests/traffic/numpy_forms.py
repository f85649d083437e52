"""The drivers' arithmetic as numpy expressions over arrays: the forms the compiled code
in ``platoonlc.traffic`` replaced, kept here so that the tests can check the two give the
same numbers to the bit (with the C library's pow and exp, tests/libm.py)."""

from collections import deque

import numpy as np

from platoonlc.models import geometry
from platoonlc.traffic.eidm import eidm_acceleration
from platoonlc.traffic.human import HumanTraffic, mobil_neighbours, no_changes
from tests import libm


def idm(v, v_lead, gap, p):
    """IDM acceleration [m/s^2] (``gap`` inf: free road); ``p`` EIDMParams or Drivers."""
    v, v_lead, gap = (np.asarray(x, dtype=float) for x in (v, v_lead, gap))
    free = 1.0 - libm.pow(v / p.v0, p.delta)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_star = p.s0 + np.maximum(0.0, v * p.T + v * (v - v_lead) / (2.0 * np.sqrt(p.a * p.b)))
        interaction = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 1e-6)) ** 2, 0.0)
    return p.a * (free - interaction)


def cah(v, v_lead, gap, a_lead, p):
    """Constant-acceleration-heuristic acceleration [m/s^2] (finite gaps)."""
    v, v_lead = np.asarray(v, dtype=float), np.asarray(v_lead, dtype=float)
    s = np.maximum(np.asarray(gap, dtype=float), 1e-6)
    a_l = np.minimum(np.asarray(a_lead, dtype=float), p.a)
    dv = v - v_lead
    denom = v_lead**2 - 2.0 * s * a_l
    first = v**2 * a_l / np.where(denom > 0, denom, 1.0)
    second = a_l - np.where(dv > 0, dv**2, 0.0) / (2.0 * s)
    return np.where((v_lead * dv <= -2.0 * s * a_l) & (denom > 0), first, second)


def eidm(v, v_lead, gap, a_lead, p):
    """EIDM acceleration [m/s^2]."""
    v, v_lead, gap, a_lead = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (v, v_lead, gap, a_lead)))
    finite = np.isfinite(gap)
    vl_f = np.where(finite, v_lead, v)
    a_idm = idm(v, vl_f, np.where(finite, gap, np.inf), p)
    a_cah = cah(v, vl_f, np.where(finite, gap, 1.0), np.where(finite, a_lead, 0.0), p)
    blended = (1.0 - p.c) * a_idm + p.c * (a_cah + p.b * np.tanh((a_idm - a_cah) / p.b))
    return np.where(finite & (a_idm < a_cah), blended, a_idm)


class NumpyPerception(HumanTraffic):
    """HumanTraffic whose drivers perceive and evaluate EIDM by the numpy forms, on a
    history of its own (a deque of the steps' s, v and a)."""

    def set_reactions(self, reaction):
        super().set_reactions(reaction)
        self.history: deque = deque(maxlen=self._ring.shape[1])

    def _remember(self, z, u):
        super()._remember(z, u)
        self.history.append((z[0].copy(), z[3].copy(), u[0].copy()))

    def _delayed(self, i, j, k):
        stack = np.stack([self.history[-1 - m][k] for m in range(len(self.history))])
        i0 = np.minimum(self.back_i[i], len(self.history) - 1)
        i1 = np.minimum(self.back_i[i] + 1, len(self.history) - 1)
        f = self.back_f[i]
        return (1 - f) * stack[i0, j] + f * stack[i1, j]

    def _wanted(self, z, e_app, w_app):
        sc, dr = self.sc, self.dr
        band_lo, band_hi = self._bands()
        ahead, _ = geometry.leaders_ahead(z[0], e_app, w_app, sc.length, band_lo, band_hi,
                                          self.p.anticipation)
        k, n = ahead.shape
        passed = np.where(ahead >= 0, sc.length[np.maximum(ahead, 0)], 0.0)
        between = np.zeros((k, n))
        between[1:] = np.cumsum(passed, axis=0)[:-1]
        row, lead, between = np.tile(np.arange(n), k), ahead.ravel(), between.ravel()
        gap, v_l, a_l = np.full(row.size, np.inf), z[3][row], np.zeros(row.size)
        q = np.nonzero(lead >= 0)[0]
        i, j = row[q], lead[q]
        s_j, v_j, a_j = (self._delayed(i, j, f) for f in range(3))
        g = s_j + dr.reaction[i] * v_j - z[0][i] - 0.5 * (sc.length[i] + sc.length[j])
        g = (g - between[q]) * libm.exp(self.p.distance_error * self.w[0, i])
        gap[q] = g
        v_l[q] = v_j - self.p.speed_error * np.maximum(g, 0.0) * self.w[1, i]
        a_l[q] = a_j
        jj = np.repeat(np.arange(1, k + 1), n)

        class _Pair:  # the drivers' fields per pair, with j s0 and j T
            a, b, v0, delta, c = dr.a[row], dr.b[row], dr.v0[row], dr.delta, dr.c
            s0, T = jj * dr.s0[row], jj * dr.T[row]  # noqa: N815
        return np.min(eidm(z[3][row], v_l, gap, a_l, _Pair).reshape(k, n), axis=0)


def mobil_incentive(a_c, a_c_new, a_n, a_n_new, a_o, a_o_new, politeness):
    """MOBIL's incentive [m/s^2]: the driver's gain plus p times its followers' (new n,
    old o) change of acceleration (absent followers: enter their terms as 0)."""
    return a_c_new - a_c + politeness * (a_n_new - a_n + a_o_new - a_o)


def mobil_decisions(z, u, e_app, w_app, home, sc, dr, p, free):
    """``platoonlc.traffic.human.mobil_decisions`` with its arithmetic as numpy
    expressions over the free drivers (:func:`mobil_arithmetic`)."""
    me = np.flatnonzero(free)
    out = no_changes(z.shape[1])
    if me.size:
        mobil_arithmetic(out, me, z[0], z[3], u[0], sc.length, dr, p,
                         *mobil_neighbours(z[0], e_app, w_app, home, sc, me))
    return out


def mobil_arithmetic(out, me, s, v, a, length, dr, p, lead_c, gap_c, fol_c, gap_fc, lead_n,
                     gap_n, fol_n, gap_fn):
    """MOBIL's decisions of the drivers ``me`` into ``out`` (change, incentive, new
    leader, new follower), from their neighbours."""
    go, gain, lead_out, fol_out = out

    def acc(who, lead_row, gap):
        """EIDM of vehicles ``who`` behind ``lead_row`` (-1: free road) at ``gap``."""
        has = lead_row >= 0
        lr = np.where(has, lead_row, who)
        return eidm_acceleration(v[who], np.where(has, v[lr], v[who]),
                                 np.where(has, gap, np.inf), np.where(has, a[lr], 0.0),
                                 dr.pick(who))

    def behind(rear, front):
        """The bumper gap of ``rear`` behind ``front`` (-1: inf) [m]."""
        f = np.where(front >= 0, front, rear)
        return np.where(front >= 0, s[f] - s[rear] - 0.5 * (length[f] + length[rear]), np.inf)

    has_n, has_o = fol_n >= 0, fol_c >= 0
    fn, fo = np.where(has_n, fol_n, me), np.where(has_o, fol_c, me)
    # The driver now and after; the new follower now (behind the driver's new leader) and
    # after (behind the driver); the old follower now (behind the driver) and after
    # (behind the driver's old leader): one evaluation of all six.
    a_c, a_c_new, a_n, a_n_new, a_o, a_o_new = acc(
        np.concatenate([me, me, fn, fn, fo, fo]),
        np.concatenate([lead_c, lead_n, lead_n, me, me, lead_c]),
        np.concatenate([gap_c, gap_n, behind(fn, lead_n), gap_fn, gap_fc, behind(fo, lead_c)]),
    ).reshape(6, me.size)
    a_n, a_n_new = np.where(has_n, a_n, 0.0), np.where(has_n, a_n_new, 0.0)
    a_o, a_o_new = np.where(has_o, a_o, 0.0), np.where(has_o, a_o_new, 0.0)
    # Safe: the new follower brakes no harder than b_safe, the driver neither, and both
    # gaps are ones a driver accepts (accept_time).
    lag_ok = gap_fn >= dr.s0[fn] + p.accept_time * v[fn]
    lead_ok = gap_n >= dr.s0[me] + p.accept_time * v[me]
    safe = ((~has_n | (lag_ok & (a_n_new >= -p.b_safe)))
            & ((lead_n < 0) | lead_ok) & (a_c_new >= -p.b_safe))
    gain[me] = mobil_incentive(a_c, a_c_new, a_n, a_n_new, a_o, a_o_new, dr.politeness[me])
    go[me] = safe & (gain[me] > p.threshold)
    lead_out[me], fol_out[me] = lead_n, fol_n
