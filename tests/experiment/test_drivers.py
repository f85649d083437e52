"""The drivers' EIDM parameters read from NGSIM data: known headways and standstill gaps
come back, and a parameter that belongs to the driver shows in both halves of its track."""

import warnings
from pathlib import Path

import pytest

from platoonlc.experiment.drivers import drivers_markdown, fit_drivers
from platoonlc.scenarios.ngsim import read_ngsim

FT = 0.3048
HEADER = ("Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,"
          "v_Length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,"
          "Time_Headway")
LENGTH = 15 * FT  # every vehicle 15 ft long
DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "ngsim-i80-cam6" / \
    "i80-0400-0415-camera6.csv"
#: (standstill gap [m], time headway [s]) of the followers in lanes 1, 2, 3.
DRIVERS = ((2.0, 1.0), (3.0, 1.5), (4.0, 2.0))


def _file(tmp_path: Path) -> Path:
    """In each lane a leader and a follower stand for 3 s at the follower's s0; the leader
    drives off at 10 m/s, the follower waits (recorded at 5 m/s: neither stopped nor
    steady) until its gap is s0_all + 10 T (s0_all = 3 m, the drivers' median standstill
    gap) and follows at 10 m/s, 8 s in all."""
    lines = [HEADER]
    for lane, (s0, T) in enumerate(DRIVERS, start=1):
        wait = int(round((3.0 + 10.0 * T - s0) / 1.0))  # frames until the gap is reached
        for k in range(120):
            lead = 100.0 + max(k - 30, 0) * 1.0
            v_lead = 10.0 if k >= 30 else 0.0
            go = 30 + wait
            follow = 100.0 - s0 - LENGTH + max(k - go, 0) * 1.0
            v_fol = 10.0 if k >= go else (5.0 if k >= 30 else 0.0)
            for vid, s, v in ((10 * lane, lead, v_lead), (10 * lane + 1, follow, v_fol)):
                y_front = (s + 0.5 * LENGTH) / FT
                lines.append(f"{vid},{k + 1},0,0,0,{y_front:.4f},0,0,15,6,2,{v / FT:.4f},0,"
                             f"{lane},0,0,0,0")
    path = tmp_path / "drivers.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_known_standstill_gaps_and_headways_come_back(tmp_path):
    fit = fit_drivers(read_ngsim(_file(tmp_path)), lanes=(1, 2, 3))
    # every vehicle stops: the leaders (no leader, no gap) do not count, the followers do
    assert fit["s0"]["drivers"] == 3
    assert fit["s0"]["median"] == pytest.approx(3.0, abs=1e-3)
    assert fit["s0"]["p10"] == pytest.approx(2.2, abs=1e-3)  # between 2 and 3 m
    assert fit["T"]["drivers"] == 3
    assert fit["T"]["median"] == pytest.approx(1.5, abs=1e-3)
    # constant within each driver: the halves agree exactly
    assert fit["T"]["split_half_corr"] == pytest.approx(1.0)
    assert fit["a"]["drivers"] == 0  # 12 s of track, below the 15 s a needs
    md = drivers_markdown(fit, {"T": 0.25})
    assert "| T | 1 | 3 | 1.5 |" in md and "| 0.25 |" in md


@pytest.mark.skipif(not DATA.is_file(), reason=f"the shared I-80 data is not at {DATA}")
def test_on_i80_headways_belong_to_the_driver_and_accelerations_to_the_traffic():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = fit_drivers(read_ngsim(DATA))
    assert fit["T"]["drivers"] > 500 and 1.0 < fit["T"]["median"] < 1.3
    assert fit["T"]["split_half_corr"] > 0.8
    for name in ("a", "b"):
        assert fit[name]["drivers"] > 150 and abs(fit[name]["split_half_corr"]) < 0.2
