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
    """Latest plan of every CAV received over the channel.

    The ideal channel (the default) delivers a plan broadcast at step k for step k + 1 and
    loses none. ``latency_steps`` delays each delivery by that many steps more; ``loss`` drops
    each broadcast with that probability (drawn from ``rng``). A receiver acts on the
    latest plan it has, however old, shifted by its age (:meth:`prediction`).
    """

    def __init__(self, latency_steps: int = 0, loss: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        self._latest: dict[int, PlanMessage] = {}
        self._pending: list[tuple[int, int, PlanMessage]] = []
        self.latency_steps = int(latency_steps)
        self.loss = float(loss)
        if self.loss > 0 and rng is None:
            raise ValueError("a lossy channel needs a random generator")
        self._rng = rng
        self.sent = 0  #: plans broadcast
        self.lost = 0  #: plans the channel dropped

    def publish(self, cav_index: int, step: int, states: np.ndarray) -> None:
        self.sent += 1
        if self.loss > 0 and self._rng is not None and self._rng.random() < self.loss:
            self.lost += 1
            return
        msg = PlanMessage(step, np.asarray(states, float).copy())
        if self.latency_steps == 0:
            self._latest[cav_index] = msg
        else:
            self._pending.append((step + self.latency_steps, cav_index, msg))

    def _deliver(self, step: int) -> None:
        """Hand over the delayed plans due before ``step`` (in broadcast order)."""
        if not self._pending:
            return
        keep = []
        for due, cav_index, msg in self._pending:
            if due < step:
                self._latest[cav_index] = msg
            else:
                keep.append((due, cav_index, msg))
        self._pending = keep

    def prediction(self, cav_index: int, step: int, n: int, dt: float,
                   s_now: float, e_y_now: float, v_now: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predicted (s, e_y, v), each of shape (n+1,), of a CAV from time ``step`` on.

        The latest plan is shifted by its age and anchored at the measured position; past its
        end it is extended at constant speed. Without a plan: constant speed, lane kept.
        """
        self._deliver(step)
        k = np.arange(n + 1)
        msg = self._latest.get(cav_index)
        if msg is None:
            return s_now + dt * v_now * k, np.full(n + 1, e_y_now), np.full(n + 1, v_now)
        age = step - msg.step
        # A plan older than its horizon (lost or late updates) leaves only its last state.
        st = msg.states[min(age, msg.states.shape[0] - 1):]
        if st.shape[0] < n + 1:
            extra = n + 1 - st.shape[0]
            last = st[-1]
            tail = np.tile(last, (extra, 1))
            tail[:, 0] = last[0] + dt * last[3] * np.arange(1, extra + 1)
            st = np.vstack([st, tail])
        s = st[: n + 1, 0] + (s_now - st[0, 0])
        return s, st[: n + 1, 1].copy(), st[: n + 1, 3].copy()
