"""The NPC prediction of eq. (3): mean and variance."""

import numpy as np
import pytest

from platoonlc.traffic.prediction import predict_npc


def test_mean_is_constant_speed_and_variance_grows():
    p = predict_npc(100.0, 0.0, 12.0, 0.0, 0.05, 40, 0.2)
    np.testing.assert_allclose(p.s_mean, 100.0 + 12.0 * 0.05 * np.arange(41))
    assert p.s_var[0] == 0.0 and np.all(np.diff(p.s_var) >= 0)
    assert p.v_var[40] == pytest.approx(40 * 0.05**2 * 0.2)
    assert p.s_var[40] == pytest.approx(0.05**4 * 0.2 * 39 * 40 * 79 / 6)


def test_monte_carlo_agrees_with_the_variance():
    rng = np.random.default_rng(1)
    dt, n, sigma2 = 0.05, 40, 0.2
    w = rng.normal(0.0, np.sqrt(sigma2), size=(20000, n))
    v = 10.0 + dt * np.cumsum(np.c_[np.zeros(20000), w[:, :-1]], axis=1)
    s = dt * np.cumsum(v, axis=1)
    p = predict_npc(0.0, 0.0, 10.0, 0.0, dt, n, sigma2)
    assert np.var(s[:, -1]) == pytest.approx(p.s_var[-1], rel=0.05)


def test_vectorised_over_npcs():
    p = predict_npc(np.array([0.0, 50.0]), np.zeros(2), np.array([10.0, 5.0]), 0.0, 0.1, 5, 0.2)
    assert p.s_mean.shape == (2, 6)
    assert p.s_mean[1, -1] == pytest.approx(52.5)
