"""V2V plan sharing: every CAV publishes its planned trajectory every step; the others use
the latest plan received, shifted to the current time."""

from __future__ import annotations

from dataclasses import dataclass

import numba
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
        s, e_y, v = np.empty(n + 1), np.empty(n + 1), np.empty(n + 1)
        self.prediction_into(cav_index, step, n, dt, s_now, e_y_now, v_now, s, e_y, v)
        return s, e_y, v

    def prediction_into(self, cav_index: int, step: int, n: int, dt: float, s_now: float,
                        e_y_now: float, v_now: float, s: np.ndarray, e_y: np.ndarray,
                        v: np.ndarray) -> None:
        """:meth:`prediction` into the arrays ``s``, ``e_y`` and ``v`` (n+1 each)."""
        self._deliver(step)
        msg = self._latest.get(cav_index)
        if msg is None:
            s[:] = s_now + dt * v_now * np.arange(n + 1)
            e_y[:], v[:] = e_y_now, v_now
            return
        _shifted_plan(msg.states, step - msg.step, n, float(dt), float(s_now), s, e_y, v)


# The CAVs' predictions are built every step from the plans they shared. As numpy
# operations (a slice, a tiled tail, a stack, three copies) they cost about 18 us a CAV and
# step (1 us compiled; numba, cached on disk), with numpy's operations in numpy's order, the
# same numbers to the bit (tests/coordination/test_strategies.py keeps the numpy form).


@numba.njit(cache=True)
def _shifted_plan(states: np.ndarray, age: int, n: int, dt: float, s_now: float,
                  s: np.ndarray, e_y: np.ndarray, v: np.ndarray) -> None:
    """A plan's states (rows [s, e_y, e_psi, v]) from ``age`` steps on, as a Python slice
    takes them (a plan older than its horizon leaves its last state), extended past its
    end at the last state's speed, s anchored at ``s_now`` [m]: into ``s``, ``e_y``, ``v``
    (n+1 each)."""
    rows = states.shape[0]
    first = min(age, rows - 1)
    if first < 0:  # a negative start counts from the end, as in a slice
        first = max(rows + first, 0)
    have = rows - first
    shift = s_now - states[first, 0]
    last = rows - 1
    for k in range(n + 1):
        if k < have:
            s[k] = states[first + k, 0] + shift
            e_y[k], v[k] = states[first + k, 1], states[first + k, 3]
        else:
            j = k - have + 1
            s[k] = (states[last, 0] + dt * states[last, 3] * j) + shift
            e_y[k], v[k] = states[last, 1], states[last, 3]
