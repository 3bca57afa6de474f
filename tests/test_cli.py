"""The command line: outputs, exit codes, one-line errors (issues 3, 6, 7)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl import cli
from capture_ctrl.cli import main
from capture_ctrl.config import load_config


def run(capsys, *argv):
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_writes_the_contract_arrays(tmp_path, capsys):
    out = tmp_path / "run.npz"
    code, stdout, err = run(capsys, "simulate", "--t-end", "2.5", "--out", str(out), "--csv", "-q")
    assert code == 0, err
    with np.load(out, allow_pickle=False) as z:
        n = len(z["t"])
        assert n == 251 and z["t"][-1] == 2.5
        for name, width in [("q", 9), ("qd", 9), ("X", 6), ("tau", 9)]:
            assert z[name].shape == (n, width)
        assert z["closure"].shape == (n,)
        meta = json.loads(str(z["meta"]))
    assert meta["controller"] == "rfnn-hinf" and meta["config"]["controller"]["omega"] == 0.5
    assert {"params", "library_hash", "package_version", "config"} <= set(meta)
    assert (tmp_path / "run.csv").exists()


def test_no_control_is_free_motion(tmp_path, capsys):
    out = tmp_path / "free.npz"
    assert run(capsys, "simulate", "--no-control", "--t-end", "1", "--out", str(out), "-q")[0] == 0
    with np.load(out) as z:
        assert np.abs(z["tau"]).max() == 0


@pytest.mark.parametrize(
    "argv,match",
    [
        (["simulate", "--config", "paper", "--t-end", "2.5"], "eq. 39 has no stabilising positive definite solution"),
        (["simulate", "--config", "nowhere.toml"], "config file nowhere.toml does not exist"),
        (["simulate", "--config", "bogus-preset"], "neither a TOML file, a preset"),
        (["simulate", "--scenario", "unknwon-target"], "unknown scenario 'unknwon-target'"),
    ],
)
def test_user_errors_exit_2_with_one_line(tmp_path, capsys, argv, match):
    out = tmp_path / "x.npz"
    code, _, err = run(capsys, *argv, "--out", str(out))
    assert code == 2
    assert match in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_bad_value_in_config_file(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    assert run(capsys, "config", "init", str(cfg))[0] == 0
    cfg.write_text(cfg.read_text().replace("m0 = 200.0", "m0 = -5.0"))
    code, _, err = run(capsys, "simulate", "--config", str(cfg), "--out", str(tmp_path / "x.npz"))
    assert code == 2 and "robot.m0 must be > 0 [kg], got -5.0" in err


def test_existing_output_needs_force(tmp_path, capsys):
    out = tmp_path / "run.npz"
    out.write_bytes(b"keep")
    code, _, err = run(capsys, "simulate", "--t-end", "0.1", "--out", str(out))
    assert code == 2 and "exists; pass --force" in err and out.read_bytes() == b"keep"
    assert run(capsys, "simulate", "--t-end", "0.1", "--out", str(out), "--force", "-q")[0] == 0


def test_config_show_and_verbose_traceback(capsys):
    code, out, _ = run(capsys, "config", "show", "--config", "paper")
    assert code == 0 and "omega = 0.05" in out and "[controller]" in out
    code, _, err = run(capsys, "simulate", "-v", "--config", "nowhere.toml")
    assert code == 2 and "Traceback" in err


def test_stopped_run_saves_the_partial_result(tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    assert run(capsys, "config", "init", str(cfg))[0] == 0
    cfg.write_text(cfg.read_text().replace("max_rate = 100.0", "max_rate = 0.2"))
    out = tmp_path / "run.npz"
    code, _, err = run(
        capsys, "simulate", "--config", str(cfg), "--no-control", "--t-end", "2", "--out", str(out), "-q"
    )
    assert code == 1 and "run stopped" in err and "exceeds simulation.max_rate" in err and err.count("\n") == 1
    with np.load(out, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        assert meta["status"] == "incomplete" and "max_rate" in meta["message"]
        assert len(z["t"]) >= 1 and z["t"][-1] < 2


def test_compare_records_a_controller_that_cannot_start(tmp_path, capsys):
    out = tmp_path / "cmp"
    code, stdout, err = run(capsys, "compare", "--config", "paper", "--controllers", "rfnn-hinf,no-compensation",
                            "--t-end", "2.5", "--out-dir", str(out))  # fmt: skip
    assert code == 0 and err == ""
    table = (out / "metrics.md").read_text()
    assert "| rfnn-hinf | error: eq. 39 has no stabilising positive definite solution" in table
    assert "| no-compensation | complete |" in table
    code, _, err = run(capsys, "compare", "--config", "paper", "--controllers", "rfnn-hinf", "--t-end", "2.5",
                       "--out-dir", str(tmp_path / "none"))  # fmt: skip
    assert code == 2 and err.startswith("error: no controller could run: rfnn-hinf") and err.count("\n") == 1


def test_plot_and_show_a_single_run(tmp_path, capsys):
    out = tmp_path / "run.npz"
    assert run(capsys, "simulate", "--t-end", "2.3", "--out", str(out), "-q")[0] == 0
    code, stdout, err = run(capsys, "show", str(out))
    assert (
        code == 0 and stdout.startswith("status      complete") and "final error" in stdout and "peak input" in stdout
    )
    code, stdout, err = run(capsys, "plot", str(out), "--out", str(tmp_path / "figs"), "--no-gif", "-q")
    assert code == 0, err
    names = {p.name for p in (tmp_path / "figs").iterdir()}
    assert {"outputs.png", "tracking_error.png", "torques.png", "snapshots.png"} <= names
    code, _, err = run(capsys, "show", str(tmp_path / "missing.npz"))
    assert code == 2 and "does not exist" in err and err.count("\n") == 1


def test_verbose_before_or_after_the_subcommand(capsys):
    for argv in (["-v", "simulate", "--config", "nowhere.toml"], ["simulate", "-v", "--config", "nowhere.toml"]):
        code, _, err = run(capsys, *argv)
        assert code == 2 and "Traceback" in err


def test_result_repr_and_equality(tmp_path, capsys):
    out = tmp_path / "run.npz"
    assert run(capsys, "simulate", "--no-control", "--t-end", "0.2", "--out", str(out), "-q")[0] == 0
    from capture_ctrl import SimResult

    a, b = SimResult.load(out), SimResult.load(out)
    assert len(repr(a)) < 200 and "status='complete'" in repr(a)
    assert a == b and not (a != b)
    b.q[0, 0] += 1.0
    assert a != b
    assert a.meta["columns"]["X_dot"]["units"][0] == "m/s"


@pytest.mark.slow
def test_quickstart_notebook_runs_headless():
    """docs/tutorials/quickstart.ipynb is committed without outputs and runs from top to bottom."""
    import pathlib

    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    path = pathlib.Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "quickstart.ipynb"
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") and c.get("execution_count") is None for c in nb.cells if c.cell_type == "code")
    nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    ).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "symmetric: True" in text and "same library: True" in text and "rfnn-hinf" in text


def test_damaged_or_inconsistent_result_files_are_one_line_errors(tmp_path, capsys):
    """Issue 23, A6 and B12: truncated, empty, a list as meta, q shorter than t, random bytes."""
    run = tmp_path / "run.npz"
    assert main(["simulate", "--no-control", "--t-end", "0.3", "--out", str(run)]) == 0
    capsys.readouterr()
    good = dict(np.load(run))
    cases = {"truncated.npz": run.read_bytes()[: run.stat().st_size // 2], "empty.npz": b"",
             "random.npz": np.random.default_rng(0).bytes(4000)}  # fmt: skip
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    np.savez(tmp_path / "list_meta.npz", **{**good, "meta": np.array("[1, 2]")})
    np.savez(tmp_path / "short_q.npz", **{**good, "q": good["q"][:-5]})
    np.savez(tmp_path / "no_samples.npz", **{k: (v[:0] if v.ndim else v) for k, v in good.items()})
    np.save(tmp_path / "pickled.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    (tmp_path / "pickled.npz").write_bytes((tmp_path / "pickled.npy").read_bytes())
    assert main(["simulate", "--no-control", "--t-end", "0.3", "--out", str(tmp_path / "c.npz"), "--csv"]) == 0
    capsys.readouterr()
    lines = (tmp_path / "c.csv").read_text().splitlines()
    fewer = [",".join(x.split(",")[:-3]) for x in lines[2:]]
    csv_cases = {"no_rows.csv": lines[:2], "few_columns.csv": lines[:2] + fewer,
                 "list_meta.csv": ["# meta: [1, 2]", *lines[1:]], "half.csv": lines[: len(lines) // 2]}  # fmt: skip
    for name, rows in csv_cases.items():
        (tmp_path / name).write_text("\n".join(rows) + "\n")
    for name in [*cases, "list_meta.npz", "short_q.npz", "no_samples.npz", "pickled.npz", *csv_cases]:
        for cmd in (["show"], ["plot", "--out", str(tmp_path / f"fig_{name}")]):
            assert main([*cmd[:1], str(tmp_path / name), *cmd[1:]]) == 2, (name, cmd)
            err = capsys.readouterr().err
            assert "is not a capture_ctrl result file" in err and err.count("\n") == 1, err
            assert "allow_pickle" not in err
        assert not (tmp_path / f"fig_{name}").exists()


def test_show_of_a_run_that_never_settles(tmp_path, capsys):
    """An all-NaN error never settles: not 'settling 0 s' (issue 23, A6)."""
    from capture_ctrl.metrics import _settling_time

    t = np.linspace(0, 1, 11)
    assert _settling_time(t, np.full(11, np.nan), np.nan) == float("inf")
    assert _settling_time(t, np.r_[np.zeros(10), np.nan], 1.0) == float("inf")
    assert _settling_time(t, np.zeros(11), 1.0) == 0.0


def test_rate_units_in_meta_and_csv_are_literal(tmp_path, capsys):
    """Issue 23, mutant: qd losing its /s in meta and in the CSV header."""
    assert main(["simulate", "--no-control", "--t-end", "0.2", "--out", str(tmp_path / "r.npz"), "--csv"]) == 0
    capsys.readouterr()
    meta = json.loads(str(np.load(tmp_path / "r.npz")["meta"]))
    assert meta["columns"]["qd"]["units"] == ["m/s", "m/s"] + ["rad/s"] * 7
    assert meta["columns"]["q"]["units"] == ["m", "m"] + ["rad"] * 7
    header = (tmp_path / "r.csv").read_text().splitlines()[1]
    assert "qd.x0_dot [m/s]" in header and "qd.th6_dot [rad/s]" in header and "q.th6 [rad]" in header


def test_a_network_bound_above_its_tolerance_is_said(tmp_path, capsys, caplog):
    """Issue 23, C21: a warning on stderr and a mark in show."""
    import capture_ctrl as cc

    cfg = cc.Config.preset("corrected").with_changes({"controller": {"rfnn_max_rank": 1}, "simulation": {"t_end": 2.3}})
    p = tmp_path / "c.toml"
    cfg.to_toml(p)
    with caplog.at_level("WARNING"):
        assert main(["simulate", "--config", str(p), "--out", str(tmp_path / "r.npz")]) == 0
    assert "exceeds controller.rfnn_tolerance" in caplog.text
    capsys.readouterr()
    assert main(["show", str(tmp_path / "r.npz")]) == 0
    assert "EXCEEDS the tolerance" in capsys.readouterr().out


def test_help_version_and_show_import_no_scipy_casadi_or_sympy(tmp_path, capsys):
    """Issue 25, start-up: the heavy libraries load only where they are used."""
    import subprocess
    import sys

    assert main(["simulate", "--no-control", "--t-end", "0.1", "--out", str(tmp_path / "r.npz")]) == 0
    heavy = "('scipy', 'casadi', 'sympy', 'matplotlib', 'distributed')"
    code = (
        "import sys\nfrom capture_ctrl import cli\n"
        "for argv in (['--help'], ['--version'], ['show', sys.argv[1]]):\n"
        "    try:\n        cli.main(argv)\n    except SystemExit:\n        pass\n"
        f"print(sorted(m for m in {heavy} if m in sys.modules))"
    )
    r = subprocess.run([sys.executable, "-c", code, str(tmp_path / "r.npz")], capture_output=True, text=True,
                       timeout=120)  # fmt: skip
    assert r.returncode == 0 and r.stdout.strip().splitlines()[-1] == "[]", r.stdout + r.stderr


def test_help_and_version_start_without_numpy_and_the_registries_fill_on_demand():
    """Issue 38, a quick start: ``--help`` and ``--version`` import no NumPy (the package
    imports its modules when a name is used), and the built-in kinds register however the
    package is entered."""
    import subprocess
    import sys

    code = (
        "import sys\nfrom capture_ctrl import cli\n"
        "for argv in (['--help'], ['--version'], ['simulate', '--help']):\n"
        "    try:\n        cli.main(argv)\n    except SystemExit:\n        pass\n"
        "print('numpy' in sys.modules)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip().splitlines()[-1] == "False", r.stdout + r.stderr
    code = (
        "from capture_ctrl.robot import Robot\nfrom capture_ctrl.examples import example_path\n"
        "r = Robot.from_toml(example_path('spatial-dual'))\n"
        "import capture_ctrl as cc, capture_ctrl.simulate\n"
        "print(r.dimension, type(r).__name__, callable(cc.simulate), cc.simulate.__module__)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.split() == ["3", "SpatialRobot", "True", "capture_ctrl.simulate"], r.stderr


def test_the_suffixes_the_command_line_names_are_the_result_formats():
    from capture_ctrl.names import RESULT_FORMATS
    from capture_ctrl.results import FORMATS

    assert RESULT_FORMATS == tuple(FORMATS)


def test_tool_versions_read_without_importlib_metadata_agree_with_it():
    from importlib.metadata import version

    from capture_ctrl_core.manifest import tool_version

    for name in ("sympy", "casadi", "numpy"):
        assert tool_version(name) == version(name)


def test_version_names_the_cache_the_library_key_and_the_compiler(capsys, monkeypatch, tmp_path):
    """Issue 26: what a bug report needs."""
    monkeypatch.setenv("CAPTURE_CTRL_CACHE", str(tmp_path / "c"))
    with pytest.raises(SystemExit) as exc:
        cli.build_parser().parse_args(["--version"])
    out = capsys.readouterr().out
    assert exc.value.code == 0 and out.startswith("capture_ctrl ")
    assert f"cache: {tmp_path / 'c'}" in out and "library key of the paper's robot: " in out and "compiler: " in out


def test_examples_ship_with_the_package_and_stand_for_files(tmp_path, capsys, monkeypatch):
    """Issue 26: the example robots, configs and the sweep spec are package data; a name
    works wherever a file is asked, from any folder."""
    import tomllib

    from capture_ctrl.examples import catalogue, resolve

    monkeypatch.chdir(tmp_path)  # no checkout folders here
    shipped = catalogue()
    assert {"redundant", "asymmetric", "single-arm", "free-arm", "paper-robot", "sweep", "noisy"} <= set(shipped)
    root = Path(__file__).resolve().parents[1]
    setuptools = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    data = setuptools["package-data"]
    src = root / "src"
    for ex in shipped.values():  # every example is covered by the package data of its folder (a script: a module)
        package = ".".join(ex.path.parent.relative_to(src).parts)
        if ex.kind == "script":
            assert ex.path.suffix == ".py" and package in setuptools["packages"], ex.path
            continue
        assert any(ex.path.match(g) for g in data.get(package, [])), ex.path
    assert main(["examples"]) == 0
    out = capsys.readouterr().out
    assert "redundant" in out and "7 degrees of freedom" in out and "sweep" in out
    assert resolve("redundant") == shipped["redundant"].path and resolve("no-such") == "no-such"
    assert load_config("redundant").robot.structure.slug == "4g-3g"
    assert main(["config", "init", "s.toml", "--sweep"]) == 0
    assert "[distributions]" in (tmp_path / "s.toml").read_text()
    assert main(["config", "init", "a.toml", "--robot", "asymmetric"]) == 0
    assert cc.Config.from_toml(tmp_path / "a.toml").robot == load_config("asymmetric").robot
    assert main(["simulate", "--config", "redundnat", "--out", "x.npz"]) == 2
    assert "did you mean 'redundant'" in capsys.readouterr().err and not (tmp_path / "x.npz").exists()


def test_every_subcommand_help_ends_with_an_example_that_parses(capsys):
    """Issue 26: ``--help`` shows an example per subcommand; each example is a valid command line."""
    import shlex

    from capture_ctrl.cli import HELP_EXAMPLES, build_parser

    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices  # the subcommands argparse knows
    assert set(HELP_EXAMPLES) == set(commands)
    for name, lines in HELP_EXAMPLES.items():
        assert main([name, "--help"]) == 0
        out = capsys.readouterr().out
        assert "example:\n  capture-ctrl " in out and f"capture-ctrl {name}" in out.split("example:")[1]
        for line in lines:
            for part in line.split("#")[0].split("&&"):
                argv = shlex.split(part)
                if argv[0] == "capture-ctrl":
                    build_parser().parse_args(argv[1:])


@pytest.mark.parametrize("args", [["--version"], ["--help"], ["examples"]])
def test_a_reader_that_left_is_no_traceback(args):
    """`capture-ctrl --version | head -1`: stdout's reader gone before the write."""
    import os
    import subprocess
    import sys

    r, w = os.pipe()
    os.close(r)
    try:
        p = subprocess.run([sys.executable, "-m", "capture_ctrl.cli", *args], stdout=w, stderr=subprocess.PIPE,
                           text=True, timeout=120)  # fmt: skip
    finally:
        os.close(w)
    assert p.returncode == 0 and "Traceback" not in p.stderr and "Error" not in p.stderr, p.stderr


def test_compare_refuses_to_replace_any_earlier_run_before_running(tmp_path, capsys, monkeypatch):
    """Issue 35, A2: runs/pd.npz alone (no metrics.csv) is not replaced without --force, in the
    CLI or the API, and nothing runs."""
    from capture_ctrl.compare import compare

    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "pd.npz").write_bytes(b"mine")
    monkeypatch.setattr("capture_ctrl.compare.run_campaign", lambda *a, **k: pytest.fail("a run started"))
    assert main(["compare", "--controllers", "pd", "--out-dir", str(tmp_path), "--t-end", "2.1"]) == 2
    err = capsys.readouterr().err
    assert f"output file {tmp_path / 'runs' / 'pd.npz'} exists; pass --force" in err and err.count("\n") == 1
    with pytest.raises(cc.ConfigError, match=r"pd.npz exists; pass force=True to overwrite it"):
        compare(cc.Config.preset("corrected"), ["pd"], tmp_path)
    assert (tmp_path / "runs" / "pd.npz").read_bytes() == b"mine" and not (tmp_path / "metrics.csv").exists()
