"""A SUMO network's edge as the road (--net, --edge): the arc fit, networks built by
netconvert (curved, S-bent, one lane), and the real command on a curved network."""

import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from platoonlc.errors import ConfigError, DataError
from platoonlc.scenarios.sumo_net import FIT_TOLERANCE, fit_arc, parse_edge_spec, read_net_road
from tests.test_cli import run

sumo = pytest.importorskip("sumo", reason="SUMO is the sumo extra (make test installs it)")
pytest.importorskip("sumolib", reason="sumolib is the sumo extra (make test installs it)")

NETCONVERT = Path(sumo.SUMO_HOME) / "bin" / "netconvert"


def _arc(kappa, length, n, theta0=0.3, start=(10.0, -5.0)):
    s = np.linspace(0.0, length, n)
    if kappa == 0:
        return np.c_[start[0] + s * math.cos(theta0), start[1] + s * math.sin(theta0)]
    th = theta0 + kappa * s
    return np.c_[start[0] + (np.sin(th) - math.sin(theta0)) / kappa,
                 start[1] - (np.cos(th) - math.cos(theta0)) / kappa]


@pytest.mark.parametrize("kappa", [0.0, 1 / 400, -1 / 250])
def test_the_fit_recovers_an_arc(kappa):
    got, length, err = fit_arc(_arc(kappa, 300.0, 301))
    assert got == pytest.approx(kappa, rel=1e-6, abs=1e-12)
    assert length == pytest.approx(300.0, rel=1e-4)
    assert err < 1e-3


def test_the_fit_sees_an_s_bend():
    left = _arc(1 / 300, 150.0, 151, theta0=0.0, start=(0.0, 0.0))
    th = 150.0 / 300
    right = _arc(-1 / 300, 150.0, 151, theta0=th, start=tuple(left[-1]))
    _, _, err = fit_arc(np.r_[left, right[1:]])
    assert err > FIT_TOLERANCE


def _net(tmp_path, shape, lanes=3, width=3.2, name="road"):
    pts = " ".join(f"{x:.3f},{y:.3f}" for x, y in shape)
    (tmp_path / "n.nod.xml").write_text(
        f'<nodes><node id="a" x="{shape[0][0]:.3f}" y="{shape[0][1]:.3f}"/>'
        f'<node id="b" x="{shape[-1][0]:.3f}" y="{shape[-1][1]:.3f}"/></nodes>\n')
    (tmp_path / "n.edg.xml").write_text(
        f'<edges><edge id="{name}" from="a" to="b" numLanes="{lanes}" speed="30" '
        f'width="{width}" spreadType="center" shape="{pts}"/></edges>\n')
    out = tmp_path / "n.net.xml"
    subprocess.run([str(NETCONVERT), "--node-files", str(tmp_path / "n.nod.xml"),
                    "--edge-files", str(tmp_path / "n.edg.xml"), "-o", str(out),
                    "--no-turnarounds", "true", "--no-warnings", "true"], check=True,
                   capture_output=True, timeout=60)
    return out


def test_a_curved_edge_gives_its_lane_width_and_curvature(tmp_path):
    # The shape netconvert is given is the edge's centre line (spreadType center); SUMO's
    # lane 0 (rightmost) lies one lane width to its right on a 3-lane edge, where a left
    # curve of radius 500 m has the radius 503.2 m.
    net = _net(tmp_path, _arc(1 / 500, 400.0, 81))
    road = read_net_road(net, "road")
    assert (road.lanes, road.lane) == (3, 0)
    assert road.lane_width == pytest.approx(3.2)
    assert road.curvature == pytest.approx(1 / (500 + 3.2), rel=2e-3)
    assert road.fit_error < 0.1
    left = read_net_road(net, "road:2")
    assert left.curvature == pytest.approx(1 / (500 - 3.2), rel=2e-3)
    road.check_target_sides([1])
    with pytest.raises(ConfigError, match="no lane right of lane 0"):
        road.check_target_sides([1, -1])


def test_sections_the_road_cannot_be_are_refused(tmp_path):
    left = _arc(1 / 300, 150.0, 31, theta0=0.0, start=(0.0, 0.0))
    right = _arc(-1 / 300, 150.0, 31, theta0=0.5, start=tuple(left[-1]))
    sbend = _net(tmp_path, np.r_[left, right[1:]])
    with pytest.raises(ConfigError, match=rf"'road' of {sbend.name}: lane 0 is not one curve"):
        read_net_road(sbend, "road")
    with pytest.raises(ConfigError, match="1 lane"):
        read_net_road(_net(tmp_path, _arc(0.0, 200.0, 3), lanes=1), "road")
    with pytest.raises(ConfigError, match="no such edge"):
        read_net_road(_net(tmp_path, _arc(0.0, 200.0, 3)), "motorway")
    bad = tmp_path / "bad.net.xml"
    bad.write_text("<net><edge")
    with pytest.raises(DataError, match="not a SUMO network"):
        read_net_road(bad, "road")
    assert parse_edge_spec("a:1") == ("a", 1)
    for spec in ("", "a:x", "a:-1"):
        with pytest.raises(ConfigError):
            parse_edge_spec(spec)


def test_simulate_runs_on_a_curved_sumo_network_with_sumo_drivers(tmp_path):
    net = _net(tmp_path, _arc(-1 / 600, 400.0, 81), lanes=2, width=3.5)
    out = tmp_path / "run"
    r = run("simulate", "--strategy", "facilitator", "--net", str(net), "--edge", "road",
            "--traffic", "sumo", "--duration", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "road: edge 'road'" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    road = summary["config"]["road"]
    assert road["lane_width"] == pytest.approx(3.5)
    assert road["curvature"] == pytest.approx(-1 / (600 - 0.5 * 3.5), rel=2e-3)
    assert summary["collisions"] == 0 and summary["traffic"]["sumo"]["collisions"] == 0
    bad = run("simulate", "--strategy", "facilitator", "--net", str(net), "--edge", "road:1",
              "--duration", "1", "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2
    assert bad.stderr.strip().splitlines() == [
        "road: edge 'road' of n.net.xml (lane 1 as the OL, 2 lanes of 3.50 m, curvature "
        + bad.stderr.split("curvature ")[1].splitlines()[0],
        "platoonlc: error: --edge 'road': no lane left of lane 1 for a scene's target lane "
        "(name the OL: --edge road:LANE)"]
