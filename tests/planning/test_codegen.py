"""The compiled QP data of the native path (platoonlc.planning.codegen) computes what the
interpreted Functions compute."""

import dataclasses

import numpy as np
import pytest

from platoonlc.config import preset_config
from platoonlc.planning import codegen, hpipm
from platoonlc.planning.backends import RTIBackend

pytestmark = [
    pytest.mark.skipif(not hpipm.available(),
                       reason=f"native QP path: {hpipm.unavailable_reason()}"),
    pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler"),
]


@pytest.mark.parametrize("steer_accel", [False, True])
def test_the_mapped_compiled_blocks_are_the_interpreted_ones(steer_accel, tmp_path,
                                                             monkeypatch):
    monkeypatch.setenv("PLATOONLC_CACHE_DIR", str(tmp_path))
    pp = dataclasses.replace(preset_config("default").planner, horizon=12)
    fast = RTIBackend(dataclasses.replace(pp, codegen=True), steer_accel)
    slow = RTIBackend(dataclasses.replace(pp, codegen=False), steer_accel)
    assert fast.compiled and not slow.compiled
    assert list(tmp_path.glob("platoonlc/codegen/*.so"))  # cached
    rng = np.random.default_rng(1)
    for _ in range(3):
        values = [rng.normal(size=a.size) for a in fast._blocks.inputs]
        values[2] -= 5.0  # some finite and some infinite bounds
        values[3] += 5.0
        values[3][::7] = np.inf
        for be in (fast, slow):
            for a, v in zip(be._blocks.inputs, values, strict=True):
                a[:] = v
            be._blocks()
            be._fg()
        np.testing.assert_allclose(fast._records, slow._records, rtol=1e-13, atol=1e-13)
        for a, b in zip(fast._fg.outputs, slow._fg.outputs, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_without_a_compiler_the_functions_stay_interpreted(monkeypatch):
    monkeypatch.setenv("PLATOONLC_CODEGEN", "0")
    pp = dataclasses.replace(preset_config("default").planner, horizon=12, codegen=True)
    assert not RTIBackend(pp, True).compiled
