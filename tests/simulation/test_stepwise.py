"""The step-wise API: Simulation.step() one sampling time at a time gives what simulate()
gives; a caller's inputs drive a CAV; reset() runs the same run again."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from platoonlc.config import preset_config
from platoonlc.scenarios.builtin import builtin_scene
from platoonlc.simulation.simulator import Simulation, simulate

CFG = preset_config()
CFG = CFG.replace(simulation=dataclasses.replace(CFG.simulation, duration=2.0))


def test_stepping_by_hand_is_simulate():
    run = Simulation(builtin_scene(), "facilitator", CFG)
    states = []
    while not run.done:
        run.step()
        states.append(run.state)
    whole = simulate(builtin_scene(), "facilitator", CFG)
    res = run.result()
    pd.testing.assert_frame_equal(res.log, whole.log)
    np.testing.assert_array_equal(res.cav_inputs, whole.cav_inputs)
    assert res.summary.steps == whole.summary.steps == 40 == len(states)
    # the state after the last step: t = 2 s, the CAVs' inputs those of the last step
    last = states[-1]
    assert last.t == pytest.approx(2.0)
    cav1 = int(np.flatnonzero(last.cav_index == 1)[0])
    assert last.a[cav1] == whole.cav_inputs[-1, 0, 0]
    assert set(last.modes[last.is_cav]) <= {"LK", "LC", "GR"}
    with pytest.raises(RuntimeError, match="reset"):
        run.step()


def test_a_callers_inputs_drive_a_cav_and_reset_runs_again():
    run = Simulation(builtin_scene(), "passive", CFG)
    v0 = run.state.v[run.state.cav_index == 3][0]
    for _ in range(20):
        run.step({3: (-1.0, 0.0)})  # CAV 3 brakes at 1 m/s^2, straight on
    res = run.result()
    a3 = res.cav_inputs[:, 2, 0]
    np.testing.assert_array_equal(a3, -1.0)
    v3 = run.state.v[run.state.cav_index == 3][0]
    assert v3 < v0 - 0.5  # 20 steps of 0.05 s at about -1 m/s^2, through the actuator lag
    run.reset()
    assert run.step_index == 0 and not run.done
    while not run.done:
        run.step()
    again = run.result()
    pd.testing.assert_frame_equal(again.log, simulate(builtin_scene(), "passive", CFG).log)
    with pytest.raises(ValueError, match="no CAV 7"):
        Simulation(builtin_scene(), "passive", CFG).step({7: (0.0, 0.0)})


def test_the_readmes_step_by_step_example_runs():
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, re.S)
    example = next(b for b in blocks if "Simulation(" in b)
    scope: dict = {}
    exec(compile(example, "README.md", "exec"), scope)  # noqa: S102 - the README's own code
    run = scope["run"]
    assert run.t == pytest.approx(2.0) and not run.done
    # CAV 3 was driven by the example's controller: its inputs are the gap law's
    a3 = run.result().cav_inputs[:, 2, 0]
    assert np.all(np.abs(a3) <= 50.0) and np.any(a3 != 0.0)
