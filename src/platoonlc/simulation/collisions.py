"""Collisions of a run: which bodies touch after each step, who is at fault (the rear
vehicle, unless the front one cut in), and the first collision's record."""

from __future__ import annotations

import numpy as np

from platoonlc.models import geometry


class CollisionMonitor:
    """The collisions of one run, checked after every step (:meth:`check`).

    Args:
        ids: vehicle ids; is_cav: which rows are CAVs.
        length, width: the bodies [m].
        lanes: the lanes' centres [m]; lane_width [m].
        z0: the initial states (4, vehicles): every body's lanes at the start count as
            entered long before (-inf).

    Attributes:
        collided: {(id, id): time [s]} of every pair that touched, first contact.
        cav_at_fault: the pairs whose collision a CAV is at fault for.
        first: :func:`collision_record` of the first collision, or None.
    """

    def __init__(self, ids: np.ndarray, is_cav: np.ndarray, length: np.ndarray,
                 width: np.ndarray, lanes: tuple[float, ...], lane_width: float,
                 z0: np.ndarray):
        self.ids, self.is_cav, self.length, self.width = ids, is_cav, length, width
        self.lane_lo = np.array(lanes) - 0.5 * lane_width
        self.lane_width = lane_width
        self.collided: dict[tuple[int, int], float] = {}
        self.cav_at_fault: set[tuple[int, int]] = set()
        self.first: dict | None = None
        # Who is at fault (collision_fault): when each vehicle's body last began to
        # overlap each lane [s] (-inf: it was there from the start).
        self.in_lane = self.lanes_overlapped(z0)
        self.entered = np.full(self.in_lane.shape, -np.inf)

    def lanes_overlapped(self, z: np.ndarray) -> np.ndarray:
        """(vehicles x lanes): whether each body overlaps each lane."""
        return geometry.lateral_overlap(z[1][:, None], self.width[:, None], self.lane_lo,
                                        self.lane_lo + self.lane_width)

    def check(self, t: float, z: np.ndarray, replayed: np.ndarray | None = None) -> None:
        """The bodies at time ``t`` [s] in states ``z``: record every new contact.
        ``replayed`` marks vehicles on recorded tracks (two of them touching is the
        data's, not the run's)."""
        now_in = self.lanes_overlapped(z)
        self.entered[now_in & ~self.in_lane] = t
        self.in_lane = now_in
        for i, j in geometry.collisions(z[0], z[1], z[2], self.length, self.width):
            if replayed is not None and replayed[i] and replayed[j]:
                continue
            key = (int(self.ids[i]), int(self.ids[j]))
            if key in self.collided:
                continue
            self.collided[key] = round(t, 6)
            rear = i if z[0][i] < z[0][j] else j
            front = j if rear == i else i
            fault, cut_in = collision_fault(rear, front, self.in_lane, self.entered, t)
            if self.is_cav[fault]:
                self.cav_at_fault.add(key)
            if self.first is None:
                self.first = collision_record(t, z, i, j, rear, self.ids, self.is_cav,
                                              fault, cut_in)


#: A collision within this long after the front vehicle's body began to enter the lane
#: the two share is the front vehicle's fault: it cut in closer than the rear one could
#: answer (a response time of about 1 s and a braking build-up) [s].
CUT_IN_WINDOW_S = 3.0


def collision_fault(rear: int, front: int, in_lane: np.ndarray, entered: np.ndarray,
                    t: float) -> tuple[int, bool]:
    """(the row at fault, whether it cut in) of a collision between ``rear`` and ``front``
    at time ``t`` [s]: the rear vehicle, unless the front one entered a lane both occupy
    after the rear one did and at most :data:`CUT_IN_WINDOW_S` before the contact.
    ``in_lane`` (vehicles x lanes) says which lanes each body overlaps, ``entered`` since
    when [s]."""
    shared = in_lane[rear] & in_lane[front]
    cut = shared & (entered[front] > entered[rear]) & (t - entered[front] <= CUT_IN_WINDOW_S)
    return (front, True) if bool(cut.any()) else (rear, False)


def collision_record(t: float, z: np.ndarray, i: int, j: int, rear: int, ids: np.ndarray,
                     is_cav: np.ndarray, fault: int | None = None,
                     cut_in: bool = False) -> dict:
    """The first collision of a run: time [s], the two vehicle ids (rear one first), the id
    of the vehicle at fault (``fault``; default the rear one) and whether it is because it
    cut in (:func:`collision_fault`), whether a CAV is at fault, and the closing speed
    [m/s], the magnitude of the two bodies' relative velocity in the road frame at
    contact."""
    front = j if rear == i else i
    fault = rear if fault is None else fault
    vel = z[3] * np.stack([np.cos(z[2]), np.sin(z[2])])
    closing = float(np.hypot(*(vel[:, rear] - vel[:, front])))
    return {"t": round(float(t), 6), "rear_id": int(ids[rear]), "front_id": int(ids[front]),
            "at_fault_id": int(ids[fault]), "cut_in": bool(cut_in),
            "cav_at_fault": bool(is_cav[fault]), "closing_speed": round(closing, 4)}
