"""The planner's NPC prediction model, paper eq. (3).

The NPC keeps its lane (e_y constant, e_psi = 0) and its speed is a random walk driven by
an acceleration noise ``w_k ~ N(0, sigma^2)``:

    s_{k+1} = s_k + dt v_k / (1 - e_y kappa_k),    v_{k+1} = v_k + dt w_k.

The mean is the constant-speed prediction; the variances follow from the random walk:
Var[v_k] = k dt^2 sigma^2 and, since s_k - s_0 = dt sum_{j<k} v_j with correlated v_j,
Var[s_k] = dt^4 sigma^2 sum_{i=1}^{k-1} i^2 / (1 - e_y kappa)^2
= dt^4 sigma^2 (k - 1) k (2k - 1) / 6 / (1 - e_y kappa)^2. The expectation constraints of eq. (6)
use the mean; the variance is returned for risk-aware tightening.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class NPCPrediction:
    """Predicted longitudinal motion of NPCs over the horizon, k = 0..N.

    Attributes:
        s_mean: E[s_k] [m], shape (..., N+1).
        s_var: Var[s_k] [m^2], shape (..., N+1).
        v_mean: E[v_k] [m/s], shape (..., N+1).
        v_var: Var[v_k] [m^2/s^2], shape (..., N+1).
    """

    s_mean: np.ndarray
    s_var: np.ndarray
    v_mean: np.ndarray
    v_var: np.ndarray


@numba.njit(cache=True)
def s_mean_into(rows, s0, e_y, v0, kappa, dt, out):
    """E[s_k] of eq. (3), k = 0 .. out.shape[1] - 1, of the NPCs ``rows`` into those rows
    of ``out`` [m]: s_0 + dt v_0 k / (1 - e_y kappa) (compiled, with the numbers of the
    numpy expression ``s0 + dt * v0 * scale * k``)."""
    for r in range(rows.size):
        i = rows[r]
        c = dt * v0[i] * (1.0 / (1.0 - e_y[i] * kappa))
        for k in range(out.shape[1]):
            out[i, k] = s0[i] + c * float(k)


def predict_npc(s0, e_y, v0, kappa: float, dt: float, n: int, sigma2: float) -> NPCPrediction:
    """Mean and variance of eq. (3) over ``n`` steps of ``dt`` [s].

    Args:
        s0, e_y, v0: the NPC's current arc length [m], lateral offset [m], speed [m/s];
            scalars, or arrays over NPCs (then every output has a leading NPC axis).
        kappa: road curvature [1/m] (constant over the horizon).
        dt: sampling time [s]; n: horizon length N [-].
        sigma2: variance of the acceleration noise [m^2/s^4].
    """
    squeeze = np.ndim(s0) == 0
    k = np.arange(n + 1, dtype=float)
    s0, e_y, v0 = (np.asarray(x, float)[..., None] for x in (s0, e_y, v0))
    s_mean: np.ndarray = np.empty(
        np.broadcast_shapes(s0.shape, e_y.shape, v0.shape)[:-1] + (n + 1,))
    s0_f, e_y_f, v0_f = (np.ascontiguousarray(np.broadcast_to(x[..., 0], s_mean.shape[:-1]))
                         .ravel() for x in (s0, e_y, v0))
    s_mean_into(np.arange(s0_f.size), s0_f, e_y_f, v0_f, float(kappa), float(dt),
                s_mean.reshape(-1, n + 1))
    v_mean = v0 + 0.0 * k
    v_var = k * dt**2 * sigma2 + 0.0 * v0
    s_var = s_variance(e_y[..., 0], kappa, dt, n, sigma2)
    if s_mean.shape[0] == 1 and np.ndim(s_mean) == 2 and squeeze:
        s_mean, s_var, v_mean, v_var = s_mean[0], s_var[0], v_mean[0], v_var[0]
    return NPCPrediction(s_mean=s_mean, s_var=s_var, v_mean=v_mean, v_var=v_var)


def s_variance(e_y, kappa: float, dt: float, n: int, sigma2: float) -> np.ndarray:
    """Var[s_k] of eq. (3), k = 0 .. n [m^2], of NPCs at lateral offsets ``e_y`` [m]
    (scalar, or an array over NPCs: then a leading NPC axis), without the mean (the
    chance constraints' margin needs only this)."""
    k = np.arange(n + 1, dtype=float)
    scale = 1.0 / (1.0 - np.asarray(e_y, float)[..., None] * kappa)
    return dt**4 * sigma2 * (k - 1.0) * k * (2.0 * k - 1.0) / 6.0 * scale**2
