"""V2V plan sharing: every CAV publishes its planned trajectory every step; the others use
the latest plan received, shifted to the current time."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlanMessage:
    """One broadcast plan.

    Attributes:
        step: simulation step at which the plan was made [-].
        states: planned states, shape (N+1, 4): s [m], e_y [m], e_psi [rad], v [m/s].
    """

    step: int
    states: np.ndarray


class V2VBus:
    """Latest plan of every CAV (ideal channel: no loss, one-step latency)."""

    def __init__(self) -> None:
        self._latest: dict[int, PlanMessage] = {}

    def publish(self, cav_index: int, step: int, states: np.ndarray) -> None:
        self._latest[cav_index] = PlanMessage(step, np.asarray(states, float).copy())

    def prediction(self, cav_index: int, step: int, n: int, dt: float,
                   s_now: float, e_y_now: float, v_now: float):
        """Predicted (s, e_y, v), each of shape (n+1,), of a CAV from time ``step`` on.

        The latest plan is shifted by its age and anchored at the measured position; past its
        end it is extended at constant speed. Without a plan: constant speed, lane kept.
        """
        k = np.arange(n + 1)
        msg = self._latest.get(cav_index)
        if msg is None:
            return s_now + dt * v_now * k, np.full(n + 1, e_y_now), np.full(n + 1, v_now)
        age = step - msg.step
        st = msg.states[age:]
        if st.shape[0] < n + 1:
            extra = n + 1 - st.shape[0]
            last = st[-1]
            tail = np.tile(last, (extra, 1))
            tail[:, 0] = last[0] + dt * last[3] * np.arange(1, extra + 1)
            st = np.vstack([st, tail])
        s = st[: n + 1, 0] + (s_now - st[0, 0])
        return s, st[: n + 1, 1].copy(), st[: n + 1, 3].copy()
