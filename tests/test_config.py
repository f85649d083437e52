"""Configuration: TOML overrides, and errors that name the field and value."""

import pytest

from platoonlc.config import Config, load_config
from platoonlc.errors import ConfigError


def test_defaults_are_the_papers_table_2():
    cfg = Config()
    assert cfg.planner.horizon == 40 and cfg.planner.dt == 0.05
    assert cfg.vehicle.l_f == 2.235 and cfg.vehicle.a_min == -3.0
    assert cfg.eidm.a == 0.73 and cfg.eidm.b == 1.67 and cfg.eidm.T == 1.0
    assert cfg.road.lane_width == 3.8


def test_toml_overrides(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[planner]\nhorizon = 30\nc_y = 4\n[eidm]\nc = 0.99\n")
    cfg = load_config(p)
    assert cfg.planner.horizon == 30 and cfg.planner.c_y == 4.0 and cfg.eidm.c == 0.99


@pytest.mark.parametrize("text,needle", [
    ("[planner]\nhorizont = 30\n", "planner.horizont"),
    ("[plannerx]\nhorizon = 30\n", "plannerx"),
    ("[planner]\nhorizon = 2.5\n", "planner.horizon"),
    ("[eidm]\nc = 'cool'\n", "eidm.c"),
    ("[eidm]\nc = 3\n", "eidm.c"),
    ("[planner]\nhorizon = \n", "not valid TOML"),
])
def test_bad_fields_are_named(tmp_path, text, needle):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        load_config(p)


def test_dt_mismatch():
    import dataclasses
    cfg = Config()
    with pytest.raises(ConfigError, match="dt"):
        cfg.replace(planner=dataclasses.replace(cfg.planner, dt=0.1))
