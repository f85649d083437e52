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

All functions are vectorised over numpy arrays. ``gap`` is the bumper-to-bumper distance to
the leader [m]; ``gap = inf`` means a free road (then a_EIDM = a [1 - (v/v0)^delta]).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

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


def _desired_gap(v, dv, p: DriverParams):
    """IDM desired gap s* [m]; never below s0 (the dynamic term is clipped at 0)."""
    return p.s0 + np.maximum(0.0, v * p.T + v * dv / (2.0 * np.sqrt(p.a * p.b)))


def idm_acceleration(v, v_lead, gap, params: DriverParams):
    """Plain IDM acceleration [m/s^2]; ``gap`` in m (inf = free road)."""
    v = np.asarray(v, dtype=float)
    v_lead = np.asarray(v_lead, dtype=float)
    gap = np.asarray(gap, dtype=float)
    free = 1.0 - (v / params.v0) ** params.delta
    with np.errstate(divide="ignore", invalid="ignore"):
        s_star = _desired_gap(v, v - v_lead, params)
        interaction = np.where(np.isfinite(gap), (s_star / np.maximum(gap, 1e-6)) ** 2, 0.0)
    return params.a * (free - interaction)


def cah_acceleration(v, v_lead, gap, a_lead, params: DriverParams):
    """Constant-acceleration-heuristic acceleration [m/s^2] (finite gaps only)."""
    v = np.asarray(v, dtype=float)
    v_lead = np.asarray(v_lead, dtype=float)
    s = np.maximum(np.asarray(gap, dtype=float), 1e-6)
    a_l = np.minimum(np.asarray(a_lead, dtype=float), params.a)
    dv = v - v_lead
    denom = v_lead**2 - 2.0 * s * a_l
    first = v**2 * a_l / np.where(denom > 0, denom, 1.0)
    second = a_l - np.where(dv > 0, dv**2, 0.0) / (2.0 * s)
    # denom = 0 only for a stopped leader with a_l = 0, where the first branch is 0/0; its
    # limit is -v^2 / (2 s), which the second branch gives.
    return np.where((v_lead * dv <= -2.0 * s * a_l) & (denom > 0), first, second)


def eidm_acceleration(v, v_lead, gap, a_lead, params: DriverParams):
    """EIDM acceleration [m/s^2], vectorised over numpy arrays.

    Args:
        v: own speed [m/s].
        v_lead: leader's speed [m/s] (ignored where gap is inf).
        gap: bumper-to-bumper gap to the leader [m]; ``inf`` for a free road.
        a_lead: leader's acceleration [m/s^2] (ignored where gap is inf).
        params: model parameters.
    """
    v, v_lead, gap, a_lead = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (v, v_lead, gap, a_lead))
    )
    finite = np.isfinite(gap)
    # For the free-road entries feed harmless finite values to the CAH branch.
    gap_f = np.where(finite, gap, 1.0)
    vl_f = np.where(finite, v_lead, v)
    al_f = np.where(finite, a_lead, 0.0)
    a_idm = idm_acceleration(v, vl_f, np.where(finite, gap, np.inf), params)
    a_cah = cah_acceleration(v, vl_f, gap_f, al_f, params)
    c, b = params.c, params.b
    blended = (1.0 - c) * a_idm + c * (a_cah + b * np.tanh((a_idm - a_cah) / b))
    out = np.where(finite & (a_idm < a_cah), blended, a_idm)
    return out if out.ndim else float(out)
