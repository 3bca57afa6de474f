"""Broken configurations never give a traceback: exit 0, or exit 2 with one line (issue 7)."""

from __future__ import annotations

import pathlib
import tempfile

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import capture_ctrl as cc
from capture_ctrl import cli
from capture_ctrl.io import write_toml_tables

TABLES = cc.Config.preset("corrected").as_tables()
KEYS = [(t, k) for t, body in TABLES.items() for k in body]

bad_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10),
    st.text(max_size=5),
    st.booleans(),
    st.lists(st.floats(-5, 5), max_size=13),
)
mutation = st.tuples(
    st.sampled_from(["drop", "set", "add"]), st.sampled_from(KEYS), bad_values, st.text(min_size=1, max_size=6)
)


def _apply(mutations):
    tables = {t: dict(body) for t, body in TABLES.items()}
    for kind, (table, key), value, new_key in mutations:
        if kind == "drop":
            tables[table].pop(key, None)
        elif kind == "set":
            tables[table][key] = value
        else:
            tables[table][new_key.replace('"', "")] = 1.0
    return tables


def _check(capsys, path: pathlib.Path):
    code = cli.main(["config", "show", "--config", str(path)])
    out, err = capsys.readouterr()
    assert code in (0, 2), (code, err)
    if code == 2:
        assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
    else:
        assert err == "" and "[robot]" in out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(mutation, min_size=0, max_size=4))
def test_mutated_configs(capsys, mutations):
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "c.toml"
        try:
            write_toml_tables(path, _apply(mutations))
        except cc.ConfigError as exc:  # only a value TOML cannot hold (nan, inf) is refused when writing
            assert "non-finite" in str(exc)
            return
        _check(capsys, path)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(max_size=200))
def test_random_text_is_rejected_cleanly(capsys, text):
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "c.toml"
        path.write_text(text)
        _check(capsys, path)


def test_nan_written_by_hand_is_rejected(tmp_path, capsys):
    path = tmp_path / "c.toml"
    cc.Config().to_toml(path)
    path.write_text(path.read_text().replace("m0 = 200.0", "m0 = nan"))
    assert cli.main(["config", "show", "--config", str(path)]) == 2
    assert "robot.m0 must be finite [kg], got nan" in capsys.readouterr().err
