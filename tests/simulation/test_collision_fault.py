"""Who is at fault in a collision: the rear vehicle, unless the one ahead cut in."""

import numpy as np
import pytest

from platoonlc.simulation.collisions import CUT_IN_WINDOW_S, collision_fault

# two vehicles (rows 0: rear, 1: front), two lanes (columns)
BOTH_IN_LANE_0 = np.array([[True, False], [True, False]])


@pytest.mark.parametrize("entered_front, t, expected", [
    (-np.inf, 10.0, (0, False)),  # both there from the start: the rear one ran into it
    (9.0, 10.0, (1, True)),  # the front one entered 1 s before the contact: it cut in
    (10.0 - CUT_IN_WINDOW_S - 0.05, 10.0, (0, False)),  # long enough ago: the rear's
    (10.0 - CUT_IN_WINDOW_S, 10.0, (1, True)),
])
def test_a_recent_cut_in_puts_the_fault_on_the_vehicle_ahead(entered_front, t, expected):
    entered = np.array([[-np.inf, -np.inf], [entered_front, -np.inf]])
    assert collision_fault(0, 1, BOTH_IN_LANE_0, entered, t) == expected


def test_the_rear_vehicle_that_entered_last_is_at_fault():
    # The rear one merged behind the front one (after it) and ran into it.
    entered = np.array([[9.5, -np.inf], [8.0, -np.inf]])
    assert collision_fault(0, 1, BOTH_IN_LANE_0, entered, 10.0) == (0, False)


def test_only_a_lane_both_bodies_occupy_counts():
    # The front one entered lane 1 a moment ago, but the contact is in lane 0, where it
    # has been all along (its body straddles the line).
    in_lane = np.array([[True, False], [True, True]])
    entered = np.array([[-np.inf, -np.inf], [-np.inf, 9.8]])
    assert collision_fault(0, 1, in_lane, entered, 10.0) == (0, False)
