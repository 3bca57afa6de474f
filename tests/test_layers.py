"""Layered configs (issue 37, items 1 and 3): a file holds only what it changes on top of its
``extends`` base, ``--set`` changes one value, ``config show`` names each value's source, and
``cc.load_config`` / ``Config.preset`` take the names ``--config`` takes."""

from __future__ import annotations

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl.cli import main
from capture_ctrl.config import config_layers


def write(path, text: str):
    path.write_text(text)
    return path


def test_a_two_line_file_changes_one_value_of_its_base(tmp_path):
    """The 101-line file is not needed: the rest is the base's, value for value."""
    two = write(tmp_path / "heavy.toml", "[load]\nm_l = 80.0\n")
    cfg, base = cc.load_config(str(two)), cc.Config.preset("corrected")
    assert cfg.robot.target_mass == 80.0 and base.robot.target_mass == 50.0
    want = base.as_tables()
    want["load"]["m_l"] = 80.0
    assert cfg.as_tables() == want and cfg.name == "heavy"
    gamma = write(tmp_path / "g.toml", 'extends = "gamma-reduced"\n[load]\nm_l = 80.0\n')
    assert cc.load_config(str(gamma)).controller.Gamma == (0.004,) * 6


def test_extends_chains_resolve_relative_paths_and_refuse_cycles(tmp_path):
    (tmp_path / "sub").mkdir()
    write(tmp_path / "sub" / "base.toml", 'extends = "noisy"\n[controller]\nomega = 0.7\n')
    top = write(tmp_path / "top.toml", 'extends = "sub/base.toml"\n[simulation]\nt_end = 4.0\n')
    cfg = cc.load_config(str(top))
    assert (cfg.controller.omega, cfg.simulation.t_end, cfg.scenario.noise_X) == (0.7, 4.0, (1e-3,) * 6)
    write(tmp_path / "a.toml", 'extends = "b.toml"\n')
    write(tmp_path / "b.toml", 'extends = "a.toml"\n')
    with pytest.raises(cc.ConfigError, match=r"a.toml: extends makes a cycle \(.*a.toml -> .*b.toml -> .*a.toml\)"):
        cc.load_config(str(tmp_path / "a.toml"))
    write(tmp_path / "self.toml", 'extends = "self.toml"\n')
    with pytest.raises(cc.ConfigError, match=r"extends makes a cycle"):
        cc.load_config(str(tmp_path / "self.toml"))
    with pytest.raises(cc.ConfigError, match=r"extends must be a string"):
        cc.load_config(str(write(tmp_path / "n.toml", "extends = 3\n")))
    with pytest.raises(cc.ConfigError, match=r"config 'corected' is neither .*did you mean 'corrected'"):
        cc.load_config(str(write(tmp_path / "t.toml", 'extends = "corected"\n')))


def test_a_description_replaces_the_base_robot_and_a_spatial_base_takes_changes(tmp_path):
    redundant = cc.load_config("redundant")
    own = write(tmp_path / "r.toml", 'extends = "redundant"\n[simulation]\nt_end = 3.0\n')
    assert cc.load_config(str(own)).robot == redundant.robot
    spatial = write(tmp_path / "s.toml", 'extends = "spatial-dual"\n[simulation]\nt_end = 3.0\n')
    cfg = cc.load_config(str(spatial))
    assert cfg.robot == cc.load_config("spatial-dual").robot and cfg.simulation.t_end == 3.0
    with pytest.raises(cc.ConfigError, match=r"bad.toml: with a \[robot\] description the target is robot.target"):
        cc.load_config(str(write(tmp_path / "bad.toml", 'extends = "redundant"\n[load]\nm_l = 3.0\n')))


@pytest.mark.parametrize("item,match", [
    ("load.m_l=-1", r"--set load.m_l=-1: load.m_l must be > 0 \[kg\]"),
    ("load.nope=1", r"--set load.nope=1: unknown key load.nope"),
    ("m_l=80", r"--set 'm_l=80' must be TABLE.KEY=VALUE"),
    ("controller.K_p=[1, 2]", r"controller.K_p must be a list of 6 or 12 numbers \[1/s\^2\], got \[1, 2\]"),
    ("controller.name=nope", r"controller.name"),
])  # fmt: skip
def test_a_bad_set_is_refused_naming_it(item, match):
    with pytest.raises(cc.ConfigError, match=match):
        cc.load_config(None, [item])


def test_set_on_the_command_line_reaches_the_runs_meta(tmp_path, capsys):
    out = tmp_path / "r.npz"
    assert main(["-q", "simulate", "--config", "noisy", "--set", "load.m_l=80", "--set", "simulation.t_end=0.3",
                 "--set", "controller.name=pd", "--out", str(out)]) == 0  # fmt: skip
    meta = cc.SimResult.load(out).meta
    assert meta["config"]["load"]["m_l"] == 80.0 and meta["config"]["simulation"]["t_end"] == 0.3
    assert meta["controller"] == "pd" and meta["config"]["scenario"]["noise_X"] == [1e-3] * 6
    assert main(["simulate", "--set", "load.m_l=zero", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "--set load.m_l=zero" in err and err.count("\n") == 1 and not (tmp_path / "x.npz").exists()


def test_config_show_names_the_source_of_each_value(tmp_path, capsys):
    two = write(tmp_path / "two.toml", 'extends = "gamma-reduced"\n[load]\nm_l = 80.0\n')
    assert main(["config", "show", "--config", str(two), "--set", "simulation.t_end=5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    line = {ln.split(" = ")[0]: ln for ln in lines if " = " in ln}
    assert line["m_l"].startswith("m_l = 80.0") and line["m_l"].endswith(f"from {two}")
    assert line["t_end"].endswith("from --set") and line["Gamma"].endswith("from preset gamma-reduced")
    _, sources = config_layers(str(two), ["simulation.t_end=5"])
    assert sources["load.m_l"] == str(two) and sources["controller.omega"] == "preset gamma-reduced"


def test_one_loader_for_names_in_python_and_on_the_command_line():
    """`cc.load_config` and `Config.preset` take the example names `--config` takes."""
    for name in ("spatial-dual", "redundant", "noisy", "paper", "corrected"):
        assert cc.Config.preset(name).as_tables() == cc.load_config(name).as_tables(), name
    assert np.isclose(cc.load_config("noisy+disturbed").scenario.bias, [2.0, -1.0, 1.5]).all()
