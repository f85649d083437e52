"""The single-track plant with tyres and actuator lags (models.plant): physics sanity."""

import math

import numpy as np
import pytest

from platoonlc.errors import ConfigError
from platoonlc.models.plant import ACC, G, Plant, PlantParams, lag_feedforward
from platoonlc.models.vehicle import euler_step

L_F = L_R = 2.235
DT = 0.05


def straight(_s):
    return 0.0


def quintic_lane_change(plant_params, v0, duration, steps):
    """Drive the kinematic steering of a quintic 3.8-m lane change of ``duration`` s at
    ``v0`` through the plant and the kinematic bicycle; their e_y over time."""
    plant = Plant(plant_params, [(L_F, L_R)], np.array([[0.0], [0.0], [0.0], [v0]]),
                  np.zeros(1))
    zk = np.array([[0.0], [0.0], [0.0], [v0]])
    ey_plant, ey_kin = [], []
    for k in range(steps):
        tau = min(k * DT / duration, 1.0)
        a_y = 3.8 * (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
        u = np.array([[0.0], [math.atan((L_F + L_R) * a_y / v0**2)]])
        ey_plant.append(plant.step(u, straight, DT)[1, 0])
        zk = euler_step(zk, u, 0.0, DT, L_F, L_R)
        ey_kin.append(zk[1, 0])
    return np.array(ey_plant), np.array(ey_kin)


def test_a_gentle_lane_change_follows_the_kinematic_bicycle():
    # Peak 0.6 m/s^2 (a 6-s lane change): the tyres barely slip, the paths agree.
    p, k = quintic_lane_change(PlantParams(model="single_track"), 14.0, 6.0, 140)
    assert np.max(np.abs(p - k)) < 0.1
    assert p[-1] == pytest.approx(3.8, abs=0.1)


def test_a_two_g_lane_change_is_beyond_the_tyres():
    # 1.2 s for 3.8 m needs 15 m/s^2: the kinematic bicycle does it, the car cannot.
    p, k = quintic_lane_change(PlantParams(model="single_track"), 14.0, 1.2, 60)
    assert np.max(np.abs(p - k)) > 1.0


def test_steady_cornering_saturates_at_mu_g():
    # 0.1 rad of steering at 20 m/s asks the kinematic bicycle for 9 m/s^2: the lateral
    # acceleration the car reaches, v (r + beta'), stays at or below mu g.
    for mu in (0.5, 0.9):
        plant = Plant(PlantParams(model="single_track", mu=mu), [(L_F, L_R)],
                      np.array([[0.0], [0.0], [0.0], [20.0]]), np.zeros(1))
        lat = []
        prev_heading = None
        for _ in range(60):
            z = plant.step(np.array([[0.0], [0.1]]), straight, DT)
            beta, r = plant.slip()[:, 0]
            heading = z[2, 0] + beta
            if prev_heading is not None:
                lat.append(z[3, 0] * (heading - prev_heading) / DT)
            prev_heading = heading
        assert max(np.abs(lat)) <= mu * G * 1.05
        assert max(np.abs(lat)) > 0.5 * mu * G


def test_the_actuator_lag_and_its_feedforward():
    # Without the feedforward a step to -0.1 m/s^2 (the comfort jerk's step) reaches
    # 1 - exp(-0.05 / 0.25) of it in a step; with it the delivered acceleration is the
    # commanded one at the step's end.
    for ff, expected in ((False, -0.1 * (1 - math.exp(-0.2))), (True, -0.1)):
        plant = Plant(PlantParams(model="single_track", accel_feedforward=ff),
                      [(L_F, L_R)], np.array([[0.0], [0.0], [0.0], [14.0]]), np.zeros(1))
        plant.step(np.array([[-0.1], [0.0]]), straight, DT)
        assert plant.x[0][ACC] == pytest.approx(expected, rel=1e-3)
    # The feedforward never asks the actuator for more than mu g.
    assert lag_feedforward(-8.0, 0.0, 0.25, DT, 8.8) == -8.8
    # Emergency braking bypasses it and builds up through the lag.
    plant = Plant(PlantParams(model="single_track"), [(L_F, L_R)],
                  np.array([[0.0], [0.0], [0.0], [14.0]]), np.zeros(1))
    plant.step(np.array([[-8.0], [0.0]]), straight, DT, direct=np.array([True]))
    assert plant.x[0][ACC] == pytest.approx(-8.0 * (1 - math.exp(-0.2)), rel=1e-3)


def test_a_stopped_car_stays_stopped_and_never_reverses():
    plant = Plant(PlantParams(model="single_track"), [(L_F, L_R)],
                  np.array([[0.0], [0.0], [0.0], [0.5]]), np.zeros(1))
    for _ in range(40):
        z = plant.step(np.array([[-3.0], [0.05]]), straight, DT)
    assert z[3, 0] == 0.0 and np.isfinite(z).all()


def test_a_car_that_braked_to_a_stop_pulls_away_as_commanded():
    # An emergency stop leaves the brake actuator far below 0; then the planner's command
    # rises from 0 at its jerk bound. The car standing on its brakes is held, not slowed by a
    # "resistance": it moves once its brakes are released, and its acceleration (from its
    # speed) follows the command's ramp. (Before, the feedforward took the held car's
    # missing deceleration for a resistance and kept the actuator negative for 2 s, until
    # the car lurched off at 0.9 m/s^2 in one step: 12.5 m/s^3, synthetic-0067.)
    plant = Plant(PlantParams(model="single_track"), [(L_F, L_R)],
                  np.array([[0.0], [0.0], [0.0], [1.0]]), np.zeros(1))
    for _ in range(20):
        z = plant.step(np.array([[-8.0], [0.0]]), straight, DT, direct=np.array([True]))
    assert z[3, 0] == 0.0 and plant.x[0][ACC] < -4.0
    v = [0.0]
    for k in range(1, 41):  # the command: 0.1 m/s^2 more each step (2 m/s^3)
        v.append(plant.step(np.array([[0.1 * k], [0.0]]), straight, DT)[3, 0])
    acc = np.diff(v) / DT
    jerk = np.diff(acc) / DT
    # The brakes release at the actuator's limit (mu g feedforward, 0.15 s from -7.9 m/s^2)
    # and the car moves in the fourth step; from the step after, it follows the command's
    # ramp at 2 m/s^3. The start itself is a jerk of 6.7 m/s^3: the command rose while the
    # brakes released.
    assert v[3] == 0.0 and v[4] > 0.0
    assert np.abs(jerk[4:]).max() == pytest.approx(2.0, abs=1e-6)
    assert np.abs(jerk).max() < 7.0
    assert acc[-1] == pytest.approx(3.95, abs=0.05)


@pytest.mark.parametrize("field, value", [("model", "bicycle"), ("mu", 0.0),
                                          ("tau_accel", -1.0), ("substeps", 0),
                                          ("parameter_set", 4)])
def test_bad_plant_fields_are_refused(field, value):
    with pytest.raises(ConfigError, match=f"plant.{field}"):
        PlantParams(**{field: value})


def test_the_steering_lag_and_its_feedforward():
    # A steering command of 0.005 rad (within the set's 0.4 rad/s rate over a step): with
    # the feedforward the wheels are there at the step's end, without it 1 - exp(-0.5) of
    # the way.
    from platoonlc.models.plant import STEER
    for ff, expected in ((False, 0.005 * (1 - math.exp(-0.5))), (True, 0.005)):
        plant = Plant(PlantParams(model="single_track", steer_feedforward=ff),
                      [(L_F, L_R)], np.array([[0.0], [0.0], [0.0], [14.0]]), np.zeros(1))
        plant.step(np.array([[0.0], [0.005]]), straight, DT)
        assert plant.x[0][STEER] == pytest.approx(expected, rel=1e-3)


def test_the_drive_controller_makes_up_for_the_cornering_resistance():
    # A steady turn at 3 m/s^2 commanded at a = 0: the tyres' side forces take speed, which
    # the low-level controller (accel_feedforward) measures and makes up for; without it
    # the car slows in the turn.
    def speed_after_turn(feedforward: bool) -> float:
        v0 = 12.0
        plant = Plant(PlantParams(model="single_track", accel_feedforward=feedforward),
                      [(L_F, L_R)], np.array([[0.0], [0.0], [0.0], [v0]]), np.zeros(1))
        steer = math.atan((L_F + L_R) * 3.0 / v0**2)
        for _ in range(60):
            v = plant.step(np.array([[0.0], [steer]]), straight, DT)[3, 0]
        return v0 - v
    assert abs(speed_after_turn(True)) < 0.01
    assert speed_after_turn(False) > 0.05


#: A manoeuvre through the plant: three CAVs of three axle geometries, a curved road,
#: braking to a stop, steering and a lane change's worth of steering rate, emergency
#: braking for one; the states after every step printed as hex.
_MANOEUVRE = """
import numpy as np
from platoonlc.models.plant import Plant, PlantParams
for ff in (True, False):
    plant = Plant(PlantParams(model="single_track", accel_feedforward=ff, steer_feedforward=ff),
                  [(1.2, 1.5), (2.235, 2.235), (1.4, 1.6)],
                  np.array([[0.0, 20.0, 40.0], [0.1, -0.2, 3.7], [0.01, 0.0, -0.02],
                            [12.0, 2.0, 25.0]]), np.array([0.0, -1.0, 0.5]))
    for k in range(120):
        u = np.array([[-3.0 if k < 60 else 1.0, -8.0, 0.5 * np.sin(0.1 * k)],
                      [0.02 * np.sin(0.2 * k), 0.05, -0.03 * np.cos(0.15 * k)]])
        z = plant.step(u, lambda s: np.full_like(s, 2e-3), 0.1,
                       direct=np.array([False, True, False]))
        print(z.tobytes().hex(), plant.x.tobytes().hex())
"""


def test_the_compiled_plant_steps_as_its_python_does_to_the_bit():
    """The plant runs compiled (numba), commonroad's tyre and limit functions with it; run
    as the Python it is compiled from (NUMBA_DISABLE_JIT), every state of a manoeuvre has
    the same bits."""
    import os
    import subprocess
    import sys

    def run(**env):
        return subprocess.run([sys.executable, "-c", _MANOEUVRE], capture_output=True,
                              text=True, check=True, env={**os.environ, **env}).stdout

    compiled, interpreted = run(), run(NUMBA_DISABLE_JIT="1")
    assert len(compiled.splitlines()) == 240
    assert compiled == interpreted
