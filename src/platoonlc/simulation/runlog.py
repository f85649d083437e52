"""The log of a run: every vehicle's state, input and mode per step, what the CAVs
applied, the gaps behind their leaders, the emergency layer's steps, and (optionally) the
plans they executed; :meth:`RunLog.frame` turns it into the run's table."""

from __future__ import annotations

import numpy as np
import pandas as pd

from platoonlc.models import geometry

LOG_COLUMNS = ["t", "vehicle_id", "role", "cav_index", "lane", "s", "e_y", "e_psi", "v", "a",
               "delta", "length", "width", "mode", "x", "y", "heading"]


class RunLog:
    """What a run records at each step (:meth:`record`), before its vehicles move.

    Args:
        cav_rows: the CAVs' rows, CAV 1 first; width, length: every body [m].
        horizon: the planners' horizon N (the plans' length is N + 1).
        record_plans: keep each CAV's executed plan per step.

    Attributes:
        cav_u: per step, the CAVs' applied inputs (n_cav, 2) [m/s^2, rad].
        cav_v: per step, the CAVs' speeds [m/s].
        gaps: per step, (leader row or -1, bumper gap [m], speeds [m/s]) of every vehicle.
        emergency: per step, which CAVs the emergency layer braked.
        plans: {cav_index: per step the executed plan's (s, e_y), (N+1, 2)}.
    """

    def __init__(self, cav_rows: list[int], width: np.ndarray, length: np.ndarray,
                 horizon: int, record_plans: bool, cav_indices: list[int]):
        self.cav_rows, self.width, self.length = cav_rows, width, length
        self.horizon, self.record_plans = horizon, record_plans
        self.columns: dict[str, list[np.ndarray]] = {
            c: [] for c in ("t", "s", "e_y", "e_psi", "v", "a", "delta", "mode")}
        self.cav_u: list[np.ndarray] = []
        self.cav_v: list[np.ndarray] = []
        self.gaps: list = []
        self.emergency: list[np.ndarray] = []
        self.plans: dict[int, list] = {i: [] for i in cav_indices}

    def record(self, t: float, z: np.ndarray, u: np.ndarray, modes: np.ndarray,
               emergency: np.ndarray, agents) -> None:
        """The step at time ``t`` [s]: states ``z`` (4, vehicles), the inputs ``u`` about to
        be applied (2, vehicles), each vehicle's mode name, which CAVs the emergency layer
        brakes, and (record_plans) the plan each CAV of ``agents`` executes."""
        _log_step(self.columns, t, z, u, modes)
        self.emergency.append(emergency.copy())
        if self.record_plans:
            for a in agents:
                self.plans[a.index].append(_executed_plan(a, self.horizon))
        rows = self.cav_rows
        self.cav_u.append(u[:, rows].T.copy())
        self.cav_v.append(z[3, rows].copy())
        lead, gap = geometry.leaders(z[0], z[1], self.width, self.length,
                                     z[1] - 0.5 * self.width, z[1] + 0.5 * self.width)
        self.gaps.append((lead, gap, z[3].copy()))

    def frame(self, veh, ids, is_cav, cav_index, road) -> pd.DataFrame:
        """The run's table: one row per vehicle and step (:data:`LOG_COLUMNS`)."""
        return _log_frame(self.columns, veh, ids, is_cav, cav_index, self.length,
                          self.width, road)

    def executed_plans(self) -> dict | None:
        """{cav_index: (steps, N+1, 2)} if the plans were recorded, else None."""
        if not self.record_plans:
            return None
        return {k: np.array(v) for k, v in self.plans.items()}


def _executed_plan(agent, n: int) -> np.ndarray:
    """The (s, e_y) of the plan ``agent`` executes this step, (n+1, 2): its last plan
    shifted by its age (a fallback step drives on an older plan); NaN if it has none."""
    if agent.last_plan is None or not agent.last_plan.success:
        return np.full((n + 1, 2), np.nan)
    st = agent.last_plan.states[agent.plan_age:, :2]
    return np.vstack([st, np.repeat(st[-1:], n + 1 - st.shape[0], axis=0)])


def _log_step(log, t, z, u, modes) -> None:
    log["t"].append(np.full(z.shape[1], t))
    for k, name in enumerate(("s", "e_y", "e_psi", "v")):
        log[name].append(z[k].copy())
    log["a"].append(u[0].copy())
    log["delta"].append(u[1].copy())
    log["mode"].append(modes.copy())


def _log_frame(log, veh, ids, is_cav, cav_index, length, width, road) -> pd.DataFrame:
    steps = len(log["t"])
    cols = {k: np.concatenate(v) for k, v in log.items()}
    nv = len(veh)
    e_y = cols["e_y"]
    lane = np.where(np.abs(e_y - road.tl_offset) < np.abs(e_y), "TL", "OL")
    xy = road.to_cartesian(cols["s"], e_y)
    ci = np.tile(cav_index, steps).astype(object)
    ci[ci == 0] = None
    return pd.DataFrame({
        "t": np.round(cols["t"], 6),
        "vehicle_id": np.tile(ids, steps),
        "role": np.tile(np.where(is_cav, "cav", "npc"), steps),
        "cav_index": pd.array(ci, dtype="Int64"),
        "lane": lane,
        "s": cols["s"], "e_y": e_y, "e_psi": cols["e_psi"], "v": cols["v"],
        "a": cols["a"], "delta": cols["delta"],
        "length": np.tile(length, steps), "width": np.tile(width, steps),
        "mode": cols["mode"],
        # Cartesian pose (Road.to_cartesian: the OL centre line starts at the origin along +x)
        "x": xy[0], "y": xy[1], "heading": road.heading(cols["s"], cols["e_psi"]),
    }, columns=LOG_COLUMNS).reset_index(drop=True) if nv else pd.DataFrame(columns=LOG_COLUMNS)
