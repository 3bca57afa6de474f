"""Parameters and configuration files: defaults, round trips, bad input."""

from __future__ import annotations

import math

import pytest

import capture_ctrl as cc
from capture_ctrl.config import Config


def test_paper_values():
    P = cc.Params.paper()
    assert (P.m0, P.m_l, P.I0, P.I_l, P.d0, P.psi1, P.psi2) == (200, 50, 50, 20, 1.062, 2.791, 0.349)
    assert (P.l1, P.l3, P.m3, P.I3, P.d_L, P.d_R) == (2, 0.5, 2.5, 2, 0.5, 0.5)
    assert (P.alpha_L, P.alpha_R) == (0.0, math.pi)


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("m0", -1.0, r"robot.m0 must be > 0 \[kg\], got -1.0"),
        ("I_l", 0.0, r"load.I_l must be > 0 \[kg m\^2\]"),
        ("l2", math.nan, r"robot.l2 must be finite \[m\]"),
        ("m1", math.inf, r"robot.m1 must be finite"),
        ("d0", "1.0", r"robot.d0 must be a number \[m\], got str"),
        ("d_L", -0.1, r"load.d_L must be >= 0"),
    ],
)
def test_bad_values_name_field_unit_and_rule(field, value, match):
    with pytest.raises(cc.ConfigError, match=match):
        cc.Params.paper().replace(**{field: value})


def test_unknown_parameter_suggests_closest():
    with pytest.raises(cc.ConfigError, match=r"unknown parameter 'I_L'.*did you mean 'I_l'"):
        cc.Params.paper().replace(I_L=1.0)


def test_params_toml_round_trip(tmp_path):
    P = cc.Params.paper().replace(m0=321.5, psi1=-0.25)
    path = tmp_path / "p.toml"
    P.to_toml(path)
    assert cc.Params.from_toml(path) == P


def test_config_toml_round_trip(tmp_path):
    c = Config.preset("corrected")
    path = tmp_path / "c.toml"
    c.to_toml(path)
    back = Config.from_toml(path)
    assert back.params == c.params and back.controller == c.controller and back.simulation == c.simulation
    assert back.capture == c.capture


def test_missing_and_unknown_keys(tmp_path, caplog):
    path = tmp_path / "c.toml"
    Config().to_toml(path)
    text = path.read_text()
    (tmp_path / "missing.toml").write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("m_l ")))
    # issue 37: a file without extends is layered on the default scenario, and says which physical values it takes
    with caplog.at_level("WARNING", logger="capture_ctrl.config"):
        loaded = Config.from_toml(tmp_path / "missing.toml")
    assert loaded.robot.target_mass == Config.preset("corrected").robot.target_mass
    assert "missing.toml names no base (extends)" in caplog.text and "(load.m_l)" in caplog.text
    with pytest.raises(cc.ConfigError, match=r"missing key load.m_l"):
        cc.Params.from_toml(tmp_path / "missing.toml")
    (tmp_path / "unknown.toml").write_text(text.replace("omega =", "omgea ="))
    with pytest.raises(cc.ConfigError, match=r"unknown key controller.omgea.*did you mean 'omega'"):
        Config.from_toml(tmp_path / "unknown.toml")
    (tmp_path / "bad.toml").write_text("[robot\nm0 = 1")
    with pytest.raises(cc.ConfigError, match=r"not valid TOML"):
        Config.from_toml(tmp_path / "bad.toml")


def test_configs_folder_matches_presets():
    """configs/*.toml are the presets, written by `capture-ctrl config init`."""
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1] / "configs"
    from capture_ctrl.config import SCENARIOS, load_config

    for name in ("paper", "corrected", "gamma-reduced", *(s for s in SCENARIOS if s != "paper")):
        on_disk = Config.from_toml(root / f"{name}.toml")
        assert on_disk.as_tables() == load_config(name).as_tables(), name
