"""EIDM sanity: equilibrium, never below s0, CAH blending, vectorisation."""

import numpy as np
import pytest

from platoonlc.traffic.eidm import EIDMParams, eidm_acceleration, idm_acceleration

P = EIDMParams(v0=20.0)


def test_free_road():
    assert eidm_acceleration(10.0, 0.0, np.inf, 0.0, P) == pytest.approx(
        P.a * (1 - (10.0 / 20.0) ** 4))
    assert eidm_acceleration(20.0, 0.0, np.inf, 0.0, P) == pytest.approx(0.0)


def test_follower_settles_at_equilibrium_gap_and_never_below_s0():
    v_lead = 10.0
    s_eq = (P.s0 + v_lead * P.T) / np.sqrt(1 - (v_lead / P.v0) ** 4)
    dt = 0.05
    gap, v = 60.0, 16.0
    min_gap = gap
    for _ in range(int(200 / dt)):
        a = eidm_acceleration(v, v_lead, gap, 0.0, P)
        v = max(v + dt * a, 0.0)
        gap += dt * (v_lead - v)
        min_gap = min(min_gap, gap)
    assert gap == pytest.approx(s_eq, rel=1e-3)
    assert v == pytest.approx(v_lead, abs=1e-3)
    assert min_gap > P.s0


def test_approaching_a_stopped_car_is_crash_free():
    # The EIDM brakes less than the IDM when the CAH judges the situation uncritical, so
    # on this hard approach it stops a little inside s0 (as Kesting et al. describe), but
    # without a collision.
    dt = 0.05
    gap, v = 40.0, 12.0
    for _ in range(int(60 / dt)):
        a = max(eidm_acceleration(v, 0.0, gap, 0.0, P), -9.0)
        v = max(v + dt * a, 0.0)
        gap -= dt * v
    assert v < 1e-3
    assert gap > 1.0


def test_coolness_zero_is_plain_idm_and_cah_softens_cut_ins():
    idm = EIDMParams(v0=20.0, c=0.0)
    args = (15.0, 15.0, 8.0, 0.0)
    assert eidm_acceleration(*args, idm) == pytest.approx(idm_acceleration(15.0, 15.0, 8.0, idm))
    # A cut-in at equal speed: the IDM brakes hard, the EIDM much less.
    assert eidm_acceleration(*args, P) > idm_acceleration(15.0, 15.0, 8.0, P) + 1.0


def test_vectorised():
    v = np.array([10.0, 10.0, 10.0])
    out = eidm_acceleration(v, np.array([10.0, 12.0, 0.0]), np.array([np.inf, 20.0, 5.0]),
                            np.zeros(3), P)
    assert out.shape == (3,)
    assert out[0] > out[1] > out[2]


@pytest.mark.parametrize("field,value", [("a", 0.0), ("b", -1.0), ("c", 1.5), ("T", -1.0)])
def test_bad_params(field, value):
    with pytest.raises(ValueError, match=field):
        EIDMParams(**{field: value})


def test_the_compiled_eidm_gives_the_numpy_forms_numbers_to_the_bit():
    # Per-driver parameters, free roads, gaps below the 1e-6 floor and overlaps, stopped
    # leaders, leaders accelerating harder than a: every branch of IDM, CAH and the blend.
    from platoonlc.traffic.human import TrafficParams, draw_drivers
    from tests.traffic import numpy_forms

    rng = np.random.default_rng(7)
    n = 20_000
    dr = draw_drivers(EIDMParams(), 25.0, TrafficParams(), np.zeros(n, bool), rng)
    v = rng.uniform(0.0, 35.0, n)
    v_lead = np.where(rng.random(n) < 0.1, 0.0, rng.uniform(0.0, 35.0, n))
    gap = rng.choice([np.inf, 1e-7, -0.5, 0.0, 3.0, 40.0], n) * rng.uniform(0.5, 1.5, n)
    gap = np.where(rng.random(n) < 0.5, rng.uniform(-1.0, 80.0, n), gap)
    a_lead = rng.normal(0.0, 2.0, n)
    for p in (dr, P, EIDMParams(v0=20.0, c=0.3)):
        assert eidm_acceleration(v, v_lead, gap, a_lead, p).tobytes() == \
            numpy_forms.eidm(v, v_lead, gap, a_lead, p).tobytes()
        assert idm_acceleration(v, v_lead, gap, p).tobytes() == \
            numpy_forms.idm(v, v_lead, gap, p).tobytes()
