"""The road: two or more straight or constant-curvature lanes in the Frenet frame of the OL.

The Frenet frame is attached to the centre line of the Original Lane (OL): ``s`` runs along
it and ``e_y`` is the lateral offset, positive to the left. Lane ``j`` has its centre at
``e_y = j * lane_width`` (lane 0 is the OL; the Target Lane is lane +1 or -1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from platoonlc.errors import ConfigError


@dataclass(frozen=True)
class Road:
    """Road geometry.

    Attributes:
        lane_width: width of every lane [m] (paper, Table 2: 3.8 m).
        curvature: curvature of the OL centre line [1/m]; constant along s (0 = straight).
        target_side: +1 if the Target Lane is left of the OL (e_y > 0), -1 if right.
    """

    lane_width: float = 3.8
    curvature: float = 0.0
    target_side: int = 1

    def __post_init__(self) -> None:
        if not self.lane_width > 0:
            raise ConfigError(f"road.lane_width must be > 0, got {self.lane_width!r}")
        if self.target_side not in (-1, 1):
            raise ConfigError(f"road.target_side must be -1 or 1, got {self.target_side!r}")
        if abs(self.curvature) * 4 * self.lane_width >= 1:
            raise ConfigError(
                f"road.curvature {self.curvature!r} 1/m is too sharp for lanes of "
                f"{self.lane_width} m (radius must exceed 4 lane widths)"
            )

    def kappa(self, s):
        """Curvature kappa(s) [1/m] of the OL centre line at arc length(s) ``s`` [m]."""
        return np.full_like(np.asarray(s, dtype=float), self.curvature)

    @property
    def tl_offset(self) -> float:
        """Lateral position e_y of the Target Lane centre [m]."""
        return self.target_side * self.lane_width

    def lane_centre(self, lane: int) -> float:
        """e_y of the centre of lane ``lane`` (0 = OL, ``target_side`` = TL) [m]."""
        return lane * self.lane_width

    def lane_bounds(self, centre: float) -> tuple[float, float]:
        """Lateral extent (lower, upper) e_y of the lane whose centre is ``centre`` [m]."""
        half = 0.5 * self.lane_width
        return centre - half, centre + half

    def road_bounds(self) -> tuple[float, float]:
        """Lateral extent of the two-lane carriageway (OL and TL) [m]."""
        lo = min(0.0, self.tl_offset) - 0.5 * self.lane_width
        hi = max(0.0, self.tl_offset) + 0.5 * self.lane_width
        return lo, hi

    def to_cartesian(self, s, e_y):
        """Map Frenet coordinates (s, e_y) [m] to Cartesian (x, y) [m] for plotting.

        The OL centre line starts at the origin heading along +x; for kappa != 0 it is a
        circular arc of radius 1/kappa.
        """
        s = np.asarray(s, dtype=float)
        e_y = np.asarray(e_y, dtype=float)
        k = self.curvature
        if k == 0.0:
            return s, e_y
        theta = k * s
        r = 1.0 / k
        x = (r - e_y) * np.sin(theta)
        y = r - (r - e_y) * np.cos(theta)
        return x, y

    def heading(self, s, e_psi):
        """Heading in the Cartesian frame of :meth:`to_cartesian` [rad]: the direction of the
        OL centre line at ``s`` (kappa s) plus the heading error ``e_psi``."""
        return self.curvature * np.asarray(s, dtype=float) + np.asarray(e_psi, dtype=float)
