"""Enhanced Intelligent Driver Model (EIDM) of Kesting, Treiber & Helbing (2010).

A. Kesting, M. Treiber, D. Helbing, "Enhanced intelligent driver model to access the impact
of driving strategies on traffic capacity", Phil. Trans. R. Soc. A 368 (2010) 4585-4605,
eqs. (2.2)-(2.6) there:

* IDM:  a_IDM = a [1 - (v/v0)^delta - (s*/s)^2],  s* = s0 + v T + v dv / (2 sqrt(a b)),
  dv = v - v_lead (approach rate).
* Constant-acceleration heuristic (CAH), with the leader's acceleration capped at a,
  a_l~ = min(a_lead, a):
  a_CAH = v^2 a_l~ / (v_lead^2 - 2 s a_l~)          if v_lead dv <= -2 s a_l~,
  a_CAH = a_l~ - dv^2 Theta(dv) / (2 s)             otherwise.
* Blend with coolness c:
  a_EIDM = a_IDM                                                   if a_IDM >= a_CAH,
  a_EIDM = (1 - c) a_IDM + c [a_CAH + b tanh((a_IDM - a_CAH) / b)]  otherwise.

All functions work element by element over numpy arrays. ``gap`` is the bumper-to-bumper distance to
the leader [m]; ``gap = inf`` means a free road (then a_EIDM = a [1 - (v/v0)^delta]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numba
import numpy as np

from platoonlc.errors import ConfigError


class DriverParams(Protocol):
    """What the EIDM functions read of a driver: :class:`EIDMParams`, or per-vehicle arrays
    of the same fields (the human drivers' ``Drivers``) [units of :class:`EIDMParams`]."""

    @property
    def a(self) -> float | np.ndarray: ...
    @property
    def b(self) -> float | np.ndarray: ...
    @property
    def s0(self) -> float | np.ndarray: ...
    @property
    def T(self) -> float | np.ndarray: ...  # noqa: N802 (the model's name)
    @property
    def v0(self) -> float | np.ndarray: ...
    @property
    def delta(self) -> float: ...
    @property
    def c(self) -> float: ...


@dataclass(frozen=True)
class EIDMParams:
    """EIDM parameters (paper, Table 2, "NPC Model Parameters").

    Attributes:
        a: maximum acceleration [m/s^2].
        b: comfortable deceleration [m/s^2] (> 0).
        s0: minimum gap at standstill [m].
        T: desired time headway [s].
        v0: desired speed [m/s] (the paper sets it to the scene's maximum speed).
        delta: acceleration exponent [-] (4 in the IDM).
        c: coolness factor [-] in [0, 1].
    """

    a: float = 0.73
    b: float = 1.67
    s0: float = 2.0
    T: float = 1.0
    v0: float = 30.0
    delta: float = 4.0
    c: float = 1.0

    def __post_init__(self) -> None:
        for name in ("a", "b", "v0", "delta"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"eidm.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("s0", "T"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"eidm.{name} must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.c <= 1.0:
            raise ConfigError(f"eidm.c must be in [0, 1], got {self.c!r}")


# The drivers evaluate EIDM a few hundred times a step. As numpy expressions that cost
# about 135 us a call, most of it the calls themselves; compiled (numba, cached on disk)
# element by element, with numpy's operations in numpy's order, the same numbers to the
# bit. Only tanh stays numpy's: its vectorised tanh need not round as the C library's
# does, and the blend takes it from numpy (tests/traffic/test_eidm.py holds the numpy
# form and checks the two agree).


@numba.njit(cache=True)
def _idm(v, v_lead, gap, a, b, s0, T, v0, delta):  # noqa: N803 (the model's name)
    """IDM acceleration of one driver [m/s^2] (``gap`` inf: free road); the desired gap's
    dynamic term clipped at 0 and the gap at 1e-6 m as numpy's maximum does."""
    free = 1.0 - (v / v0) ** delta
    dyn = v * T + v * (v - v_lead) / (2.0 * math.sqrt(a * b))
    s_star = s0 + (0.0 if 0.0 >= dyn else dyn)
    inter = 0.0
    if math.isfinite(gap):
        q = s_star / (gap if not gap < 1e-6 else 1e-6)
        inter = q * q
    return a * (free - inter)


@numba.njit(cache=True)
def _cah(v, v_lead, gap, a_lead, a):
    """Constant-acceleration-heuristic acceleration of one driver [m/s^2] (finite gap)."""
    s = gap if not gap < 1e-6 else 1e-6
    a_l = a_lead if not a_lead > a else a
    dv = v - v_lead
    denom = v_lead * v_lead - 2.0 * s * a_l
    # denom = 0 only for a stopped leader with a_l = 0, where the first branch is 0/0; its
    # limit is -v^2 / (2 s), which the second branch gives.
    if v_lead * dv <= -2.0 * s * a_l and denom > 0:
        return v * v * a_l / denom
    return a_l - (dv * dv if dv > 0 else 0.0) / (2.0 * s)


@numba.njit(cache=True)
def _eidm_parts(v, v_lead, gap, a_lead, a, b, s0, T, v0, delta,  # noqa: N803
                a_idm, a_cah, arg, blend):
    """Per element: IDM's and CAH's accelerations, the argument of the blend's tanh and
    whether the blend applies (a finite gap where IDM asks for less than CAH); a free
    road's CAH gets harmless finite values (gap 1 m, the own speed, no acceleration)."""
    for i in range(v.size):
        finite = math.isfinite(gap[i])
        vl = v_lead[i] if finite else v[i]
        a_idm[i] = _idm(v[i], vl, gap[i], a[i], b[i], s0[i], T[i], v0[i], delta)
        a_cah[i] = _cah(v[i], vl, gap[i] if finite else 1.0, a_lead[i] if finite else 0.0,
                        a[i])
        arg[i] = (a_idm[i] - a_cah[i]) / b[i]
        blend[i] = finite and a_idm[i] < a_cah[i]


@numba.njit(cache=True)
def _blended(a_idm, a_cah, tanh_arg, blend, b, c, out):
    """EIDM: IDM, or where ``blend`` its blend with CAH of coolness ``c``."""
    for i in range(out.size):
        out[i] = ((1.0 - c) * a_idm[i] + c * (a_cah[i] + b[i] * tanh_arg[i]) if blend[i]
                  else a_idm[i])


def eidm_into(v, v_lead, gap, a_lead, a, b, s0, T, v0, delta: float,  # noqa: N803
              c: float, out: np.ndarray) -> np.ndarray:
    """EIDM accelerations [m/s^2] into ``out``: every argument but ``delta`` and ``c`` a
    contiguous float array of ``out``'s size (units of :class:`EIDMParams`)."""
    n = out.size
    a_idm, a_cah, arg = np.empty(n), np.empty(n), np.empty(n)
    blend = np.empty(n, np.bool_)
    _eidm_parts(v, v_lead, gap, a_lead, a, b, s0, T, v0, float(delta), a_idm, a_cah, arg,
                blend)
    _blended(a_idm, a_cah, np.tanh(arg), blend, b, float(c), out)
    return out


def _flat(shape, *xs) -> list[np.ndarray]:
    """Each of ``xs`` broadcast to ``shape``, as a contiguous flat float array (an array
    that is one already is taken as it is)."""
    return [x.reshape(-1) if (isinstance(x, np.ndarray) and x.dtype == np.float64
                              and x.shape == shape and x.flags.c_contiguous)
            else np.ascontiguousarray(np.broadcast_to(np.asarray(x, float), shape)).ravel()
            for x in xs]


def idm_acceleration(v, v_lead, gap, params: DriverParams):
    """Plain IDM acceleration [m/s^2]; ``gap`` in m (inf = free road)."""
    fields = (params.a, params.b, params.s0, params.T, params.v0)
    shape = np.broadcast_shapes(*(np.shape(x) for x in (v, v_lead, gap, *fields)))
    v, v_lead, gap, a, b, s0, T, v0 = _flat(shape, v, v_lead, gap, *fields)  # noqa: N806
    out = np.empty(v.size)
    _idm_all(v, v_lead, gap, a, b, s0, T, v0, float(params.delta), out)
    return out.reshape(shape) if shape else float(out[0])


@numba.njit(cache=True)
def _idm_all(v, v_lead, gap, a, b, s0, T, v0, delta, out):  # noqa: N803
    """:func:`_idm` of every element into ``out``."""
    for i in range(out.size):
        out[i] = _idm(v[i], v_lead[i], gap[i], a[i], b[i], s0[i], T[i], v0[i], delta)


def eidm_acceleration(v, v_lead, gap, a_lead, params: DriverParams):
    """EIDM acceleration [m/s^2], element by element over numpy arrays (broadcast).

    Args:
        v: own speed [m/s].
        v_lead: leader's speed [m/s] (ignored where gap is inf).
        gap: bumper-to-bumper gap to the leader [m]; ``inf`` for a free road.
        a_lead: leader's acceleration [m/s^2] (ignored where gap is inf).
        params: model parameters.
    """
    fields = (params.a, params.b, params.s0, params.T, params.v0)
    shape = np.broadcast_shapes(*(np.shape(x) for x in (v, v_lead, gap, a_lead, *fields)))
    v, v_lead, gap, a_lead, a, b, s0, T, v0 = _flat(shape, v, v_lead, gap, a_lead,  # noqa: N806
                                                    *fields)
    out = eidm_into(v, v_lead, gap, a_lead, a, b, s0, T, v0, params.delta, params.c,
                    np.empty(v.size))
    return out.reshape(shape) if shape else float(out[0])
