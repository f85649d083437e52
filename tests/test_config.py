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
    # non-finite and out-of-range values
    ("[simulation]\nduration = inf\n", "simulation.duration"),
    ("[simulation]\nduration = 1e9\n", "simulation.duration"),
    ("[simulation]\nseed = -1\n", "simulation.seed"),
    ("[road]\ncurvature = nan\n", "road.curvature"),
    ("[planner]\nc_s = nan\n", "planner.c_s"),
    ("[simulation]\nnpc_lateral_gain = nan\n", "simulation.npc_lateral_gain"),
    ("[planner]\nmax_iter = 0\n", "planner.max_iter"),
    ("[planner]\nrti_rescue_margin = -0.01\n", "planner.rti_rescue_margin"),
    ("[planner]\nrti_rescue_sqp = -1\n", "planner.rti_rescue_sqp"),
    ("[planner]\nrti_rescue_ipopt_iter = 20000\n", "planner.rti_rescue_ipopt_iter"),
    ("[planner]\nresponse_time = 6\n", "planner.response_time"),
    ("[coordination]\nrear_accept_time = nan\n", "coordination.rear_accept_time"),
    ("[planner]\ntol = -1\n", "planner.tol"),
    ("[planner]\nqp_tol_comp = 0.1\n", "planner.qp_tol_comp"),
    ("[planner]\nqp_tol_comp = nan\n", "planner.qp_tol_comp"),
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


def test_presets_load_and_the_paper_preset_sets_the_papers_values():
    from platoonlc.config import PRESETS, preset_config

    assert set(PRESETS) == {"default", "per-step", "paper", "realistic"}
    assert preset_config("per-step") == Config()
    assert preset_config() == preset_config("default") != Config()
    paper = preset_config("paper")
    assert paper.planner.c_s == 20.0 and paper.planner.c_s_quad == 0.0
    assert paper.vehicle.v_min == 1.0 and paper.vehicle.rate_bounds == "per_second"
    # Table 2's rate bounds in its units: 2 m/s^3 and 0.3 rad/s.
    assert paper.vehicle.step_rate_bounds(paper.planner.dt) == pytest.approx(
        (-0.1, 0.1, -0.015, 0.015))
    assert not (paper.planner.safe_stop_now or paper.planner.safe_stop_terminal)
    assert paper.planner.heading_max == float("inf") and paper.planner.lane_set == "road"
    assert paper.coordination.facilitator_margin == 0.0
    assert not paper.coordination.simultaneous_followers
    for name in PRESETS:
        preset_config(name)
    default = preset_config("default")
    assert default.plant.model == "single_track" and default.aeb.enabled
    assert default.planner.safe_distance == "rss" and default.vehicle.lateral_limited
    assert default.vehicle.steer_accel_limited and default.planner.rti_rescue_qp
    with pytest.raises(ConfigError, match="unknown preset"):
        preset_config("nonsense")


def test_config_file_over_a_preset(tmp_path):
    from platoonlc.config import preset_config

    p = tmp_path / "c.toml"
    p.write_text("[planner]\nc_s = 30\n")
    cfg = load_config(p, base=preset_config("paper"))
    assert cfg.planner.c_s == 30.0 and cfg.vehicle.rate_bounds == "per_second"


def test_non_utf8_config_is_a_config_error(tmp_path):
    p = tmp_path / "c.toml"
    p.write_bytes(b"[planner]\nc_s = 3\n# \xff\xfe\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(p)


@pytest.mark.parametrize("value", ["lanes", "ROAD"])
def test_bad_choice_fields_are_named(tmp_path, value):
    p = tmp_path / "c.toml"
    p.write_text(f'[planner]\nlane_set = "{value}"\n')
    with pytest.raises(ConfigError, match="planner.lane_set"):
        load_config(p)


def test_inf_is_allowed_where_it_means_no_bound(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[planner]\nheading_max = inf\n")
    assert load_config(p).planner.heading_max == float("inf")


def test_the_presets_doc_lists_every_field_each_preset_sets():
    # docs/presets.md is written by scripts/presets_table.py from the shipped presets; a
    # preset changed without it is out of date.
    import runpy
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    script = runpy.run_path(str(root / "scripts" / "presets_table.py"))
    assert (root / "docs" / "presets.md").read_text(encoding="utf-8") == script["table"]()
    assert "| `vehicle.steer_accel_max` | inf | 1.0 |" in script["table"]()


def test_fields_filed_elsewhere_are_read_under_their_old_names_with_a_warning(tmp_path):
    # planner.d_gap, sigma2, npc_lc_v_lat, chance_risk are perception's now, planner.dt is
    # simulation.dt: the old names are read for one release, each with a warning.
    from platoonlc.errors import ConfigWarning

    p = tmp_path / "old.toml"
    p.write_text("[planner]\nd_gap = 3.0\nsigma2 = 0.5\nchance_risk = 0.05\ndt = 0.1\n"
                 "horizon = 30\n")
    with pytest.warns(ConfigWarning) as got:
        cfg = load_config(p)
    assert len(got) == 4
    assert "planner.d_gap is perception.d_gap now" in str(got[0].message)
    assert (cfg.perception.d_gap, cfg.perception.sigma2, cfg.perception.chance_risk) == (
        3.0, 0.5, 0.05)
    assert cfg.simulation.dt == cfg.planner.dt == 0.1 and cfg.planner.horizon == 30
    new = tmp_path / "new.toml"
    new.write_text("[perception]\nd_gap = 3.0\nsigma2 = 0.5\nchance_risk = 0.05\n"
                   "[simulation]\ndt = 0.1\n[planner]\nhorizon = 30\n")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_config(new) == cfg
    both = tmp_path / "both.toml"
    both.write_text("[planner]\nd_gap = 3.0\n[perception]\nd_gap = 2.5\n")
    with pytest.raises(ConfigError, match="planner.d_gap = 3.0 is perception.d_gap now"):
        load_config(both)


def test_the_printed_configuration_loads_back_to_itself_without_a_warning(tmp_path):
    import warnings

    from platoonlc.config import config_toml, preset_config

    for name in ("default", "paper"):
        cfg = preset_config(name)
        p = tmp_path / f"{name}.toml"
        p.write_text(config_toml(cfg))
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert load_config(p) == cfg
