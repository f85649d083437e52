"""The audit: lane changes replayed through the tyre plant (experiment.audit)."""

import json
import math

import numpy as np
import pandas as pd

from platoonlc.experiment.audit import audit, audit_markdown
from platoonlc.models.road import Road
from platoonlc.models.vehicle import euler_step

DT = 0.05


def kinematic_lane_change_log(duration, v0=14.0, t_end=12.0):
    """A CAV driving the kinematic steering of a quintic 3.8-m lane change of ``duration``
    s, simulated with the kinematic bicycle (what the paper's simulator logs)."""
    z = np.array([100.0, 0.0, 0.0, v0])
    rows = []
    for k in range(int(t_end / DT)):
        tau = np.clip((k * DT - 1.0) / duration, 0.0, 1.0)
        a_y = 3.8 * (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
        delta = math.atan(4.47 * a_y / v0**2) if 0 < tau < 1 else 0.0
        rows.append({"t": k * DT, "vehicle_id": 1, "role": "cav", "cav_index": 1,
                     "s": z[0], "e_y": z[1], "e_psi": z[2], "v": z[3], "a": 0.0,
                     "delta": delta, "length": 4.47, "width": 2.0})
        z = euler_step(z, np.array([0.0, delta]), 0.0, DT, 2.235, 2.235)
    log = pd.DataFrame(rows)
    road = Road()
    log["x"], log["y"] = road.to_cartesian(log.s.to_numpy(), log.e_y.to_numpy())
    return log, road


def test_a_gentle_lane_change_replays_onto_its_path_and_a_violent_one_does_not():
    log, road = kinematic_lane_change_log(5.0)
    motion, replays = audit(log, road)
    assert len(replays) == 1 and replays[0].max_lateral_deviation_m < 0.3
    assert motion.max_lat_accel < 1.0
    log, road = kinematic_lane_change_log(1.0)
    motion, replays = audit(log, road)
    assert motion.max_lat_accel > 10.0  # the kinematic bicycle does it ...
    assert replays[0].max_lateral_deviation_m > 1.0  # ... a car on tyres does not
    assert "| 1 |" in audit_markdown("x", motion, replays)


def test_audit_through_the_real_cli(tmp_path):
    from tests.test_cli import run
    out = tmp_path / "run"
    assert run("simulate", "--strategy", "passive", "--duration", "1.0", "--out",
               str(out)).returncode == 0
    r = run("audit", str(out))
    assert r.returncode == 0, r.stderr
    assert "no CAV changed lanes" in r.stdout
    data = json.loads((out / "audit.json").read_text())
    assert data["replay"] == [] and data["motion"]["lane_change_s"] == [None, None, None]
    bad = run("audit", str(out), "--mu", "7")
    assert bad.returncode == 2 and "--mu" in bad.stderr
