"""Automatic emergency braking (AEB): the CAVs' safety layer under the planner.

The planner brakes at most at the comfort bound ``vehicle.a_min`` and assumes, in its
brake-now row, that the vehicle ahead brakes no harder. A driver who brakes at 9 m/s², or a
plan that arrives late over V2V, breaks that assumption (docs/results.md, the fault
campaign). The layer here is what a production car adds under any planner: when the
time-to-collision with the vehicle ahead falls below a threshold it brakes at the car's
physical limit, and keeps braking while it is still closing in.
"""

from __future__ import annotations

import numpy as np

from platoonlc.config import EmergencyBrakeParams


def emergency_braking(active: np.ndarray, rows: np.ndarray, lead: np.ndarray,
                      gap: np.ndarray, v: np.ndarray,
                      params: EmergencyBrakeParams) -> np.ndarray:
    """Which CAVs brake at ``params.decel`` this step.

    Args:
        active: per CAV, whether it was braking in the previous step [-].
        rows: the CAVs' rows in the vehicle arrays.
        lead, gap: per vehicle, the vehicle ahead overlapping its own lateral extent (-1 if
            none) and the bumper gap to it [m] (:func:`platoonlc.models.geometry.leaders`).
        v: speed of every vehicle [m/s].
        params: the layer's parameters.

    Returns:
        per CAV, whether it brakes: its time-to-collision is below ``params.ttc_s``
        (an overlap counts as 0), or it braked in the previous step and is still closing in.
    """
    if not params.enabled:
        return np.zeros(rows.size, bool)
    ld = lead[rows]
    has = ld >= 0
    closing = np.where(has, v[rows] - v[np.where(has, ld, rows)], 0.0)
    g = gap[rows]
    ttc = np.where(g <= 0, 0.0, np.where(closing > 0, g / np.where(closing > 0, closing, 1.0),
                                         np.inf))
    return has & ((ttc < params.ttc_s) | (active & (closing > 0)))
