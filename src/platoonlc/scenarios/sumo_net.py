"""A highway section of a SUMO network as the run's road (``--net FILE.net.xml --edge ID``).

The project's road is two lanes of one width around an Original Lane of constant curvature
(:class:`~platoonlc.models.road.Road`). From a SUMO network (read with sumolib, the ``sumo``
extra) an edge gives it: the width of its lanes (all of one width, to 1 cm), and the
curvature of the lane chosen as the OL (``--edge ID:LANE``, SUMO's lane index, 0 the
rightmost; default 0), fitted to the lane's shape as the arc from its first point that ends
at its last point with the heading change of its whole shape. A section whose shape leaves
that arc by more than :data:`FIT_TOLERANCE` (an S-bend, a ramp, a curve that tightens) is
refused: the road has one curvature. The TL is the lane beside the OL on the scene's
target side, which the edge must have.

The run's road is the edge's geometry, continued as the same arc as far as the run needs
(a scene of 80 vehicles spans 300-400 m and its platoon drives 500 m more in 25 s, longer
than most edges): not the network itself, whose other edges (ramps, junctions) are not
driven. With ``--traffic sumo`` SUMO's drivers drive on a network of that geometry
(:class:`~platoonlc.traffic.sumo.SumoRoad`).
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from platoonlc.errors import ConfigError, DataError
from platoonlc.models.road import Road

#: The largest distance between a lane's shape and the fitted arc for the lane to count
#: as a section of one curvature [m] (an eighth of a 3.2-m lane; a 500-m curve sampled
#: every 20 m is 0.1 m off its chords).
FIT_TOLERANCE = 0.4
#: A lane's shape within this of its chord is straight [m] (a 400-m chord of a circle of
#: 400 km radius).
STRAIGHT = 0.05
#: Lanes of one edge count as one width within this [m].
WIDTH_TOLERANCE = 0.01


@dataclass(frozen=True)
class NetRoad:
    """The road read from a SUMO network edge.

    Attributes:
        net: the network file; edge: the edge's id; lane: SUMO's index of the OL.
        lanes: how many lanes the edge has [-].
        lane_width: their width [m]; curvature: the OL's fitted curvature [1/m] (left
            positive, as the road's).
        length: the OL's length along its shape [m].
        fit_error: the largest distance of the OL's shape from the fitted arc [m].
    """

    net: Path
    edge: str
    lane: int
    lanes: int
    lane_width: float
    curvature: float
    length: float
    fit_error: float

    def check_target_sides(self, sides) -> None:
        """A ConfigError unless the edge has a lane beside the OL on each of ``sides`` (+1
        left, -1 right: the scenes' target sides)."""
        for side in sorted(set(sides)):
            if not 0 <= self.lane + side < self.lanes:  # SUMO's indices grow to the left
                name = "left" if side > 0 else "right"
                raise ConfigError(f"--edge {self.edge!r}: no lane {name} of lane {self.lane} "
                                  f"for a scene's target lane (name the OL: --edge "
                                  f"{self.edge}:LANE)")

    def road(self, base: Road) -> Road:
        """``base`` with this edge's lane width and curvature."""
        return replace(base, lane_width=self.lane_width, curvature=self.curvature)

    def describe(self) -> str:
        """One line for the user."""
        return (f"road: edge {self.edge!r} of {self.net.name} (lane {self.lane} as the OL, "
                f"{self.lanes} lanes of {self.lane_width:.2f} m, curvature "
                f"{self.curvature:.5f} 1/m, the arc within {self.fit_error:.2f} m of the "
                f"lane's shape over its {self.length:.0f} m)")


def parse_edge_spec(spec: str) -> tuple[str, int]:
    """``ID`` or ``ID:LANE`` -> (edge id, OL lane index)."""
    edge, sep, lane = spec.rpartition(":")
    if not sep:
        edge, lane = spec, "0"
    if not edge.strip():
        raise ConfigError(f"--edge must name an edge (ID or ID:LANE), got {spec!r}")
    try:
        index = int(lane)
    except ValueError:
        raise ConfigError(f"--edge {spec!r}: the lane after ':' must be an integer, got "
                          f"{lane!r}") from None
    if index < 0:
        raise ConfigError(f"--edge {spec!r}: the lane index must be >= 0")
    return edge, index


def fit_arc(points: np.ndarray) -> tuple[float, float, float]:
    """(curvature [1/m], length [m], largest distance [m] of ``points`` from the fit) of a
    polyline ``points`` ((n, 2), n >= 2): the circle of least squares through them (the
    algebraic fit of Kasa, 1976), or the straight line where the points lie within
    :data:`STRAIGHT` of their chord. The curvature's sign is the road's: positive where the
    polyline, followed from its first point, turns left. (A fit to the headings of the end
    segments would not do: netconvert shapes a lane's ends to its nodes.)"""
    points = np.asarray(points, float)
    seg = np.diff(points, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    total = float(lengths.sum())
    start, end = points[0], points[-1]
    chord = end - start
    c = float(np.hypot(*chord))
    if not c > 0:
        raise DataError("the lane's shape has no length")
    off = points - start
    side = (chord[0] * off[:, 1] - chord[1] * off[:, 0]) / c  # left of the chord positive
    if np.max(np.abs(side)) <= STRAIGHT:
        return 0.0, total, float(np.max(np.abs(side)))
    local = points - points.mean(axis=0)  # conditioning
    a = np.c_[2 * local, np.ones(len(local))]
    (cx, cy, k), *_ = np.linalg.lstsq(a, (local**2).sum(axis=1), rcond=None)
    radius = math.sqrt(k + cx**2 + cy**2)
    dist = np.abs(np.hypot(local[:, 0] - cx, local[:, 1] - cy) - radius)
    # The centre lies on the side the polyline bends to.
    centre_side = (chord[0] * (cy - (start[1] - points[:, 1].mean()))
                   - chord[1] * (cx - (start[0] - points[:, 0].mean())))
    return math.copysign(1.0 / radius, centre_side), total, float(np.max(dist))


def read_net_road(net: Path, edge_spec: str) -> NetRoad:
    """The road of edge ``edge_spec`` (``ID`` or ``ID:LANE``) of the SUMO network ``net``
    (module docstring). Raises ConfigError or DataError with one line naming the
    problem."""
    edge_id, lane = parse_edge_spec(edge_spec)
    if not net.is_file():
        raise ConfigError(f"--net {net}: no such file")
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(
                io.StringIO()):
            import sumolib
    except ImportError as e:
        raise ConfigError("--net needs sumolib: pip install 'platoonlc[sumo]'") from e
    try:
        with contextlib.redirect_stderr(io.StringIO()):
            network = sumolib.net.readNet(str(net), withInternal=False)
    except Exception as exc:  # noqa: BLE001 (sumolib parses with lxml or sax, each raising its own)
        raise DataError(f"--net {net}: not a SUMO network ({type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else 'unreadable'})") from None
    if not network.hasEdge(edge_id):
        some = sorted(e.getID() for e in network.getEdges())[:5]
        raise ConfigError(f"--edge {edge_id!r}: no such edge in {net.name} (it has "
                          f"{len(network.getEdges())} edges, e.g. {', '.join(some) or 'none'})")
    edge = network.getEdge(edge_id)
    lanes = edge.getLanes()
    if len(lanes) < 2:
        raise ConfigError(f"--edge {edge_id!r} has {len(lanes)} lane: a lane change needs two")
    if not lane < len(lanes):
        raise ConfigError(f"--edge {edge_spec!r}: the edge has lanes 0-{len(lanes) - 1}")
    widths = [ln.getWidth() for ln in lanes]
    if max(widths) - min(widths) > WIDTH_TOLERANCE:
        raise ConfigError(f"--edge {edge_id!r}: its lanes are {', '.join(f'{w:g}' for w in widths)}"
                          f" m wide; the road has lanes of one width")
    shape = np.asarray(lanes[lane].getShape(), float)[:, :2]
    if len(shape) < 2:
        raise DataError(f"--edge {edge_id!r}: lane {lane} has no shape")
    try:
        kappa, length, err = fit_arc(shape)
    except DataError as exc:
        raise DataError(f"--edge {edge_id!r} of {net.name}: lane {lane}: {exc}") from None
    if err > FIT_TOLERANCE:
        raise ConfigError(f"--edge {edge_id!r} of {net.name}: lane {lane} is not one curve "
                          f"(the arc of curvature {kappa:.5f} 1/m is {err:.2f} m off its shape, "
                          f"more than {FIT_TOLERANCE} m); the road has one curvature: choose a "
                          f"section")
    return NetRoad(net, edge_id, lane, len(lanes), float(np.mean(widths)), kappa, length, err)
