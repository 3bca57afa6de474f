"""Issue 26: a run in open formats (netCDF via xarray, pandas) holds the same result as its .npz."""

from __future__ import annotations

import json

import numpy as np
import pytest
import xarray as xr

import capture_ctrl as cc
from capture_ctrl.cli import main


@pytest.fixture(scope="module")
def run():
    cfg = cc.Config.preset("corrected").with_changes({"simulation": {"t_end": 2.5}})
    return cc.simulate(cfg)


def test_a_netcdf_file_loads_back_into_the_same_result(run, tmp_path):
    run.save(tmp_path / "r.npz")
    run.save(tmp_path / "r.nc")
    a, b = cc.SimResult.load(tmp_path / "r.nc"), cc.SimResult.load(tmp_path / "r.npz")
    assert a == b == run  # every array bit for bit, and the whole meta
    assert a.status == "complete" and a.meta["columns"] == run.meta["columns"]


def test_the_netcdf_file_follows_cf_conventions(run, tmp_path):
    """Issue 37, item 2: one variable per array, over ("t", D) with D's labels as its
    coordinate; the units of every column in column_units, units when they agree."""
    run.save(tmp_path / "r.nc")
    with xr.open_dataset(tmp_path / "r.nc") as ds:
        assert ds.attrs["Conventions"].startswith("CF-") and ds.sizes["t"] == len(run.t)
        assert ds["t"].attrs["units"] == "s"
        assert set(ds.data_vars) == set(run.arrays()) - {"t"}
        for name, v in ds.data_vars.items():
            assert v.dims[0] == "t" and v.dtype == np.float64 and v.attrs["long_name"], name
            assert len(v.attrs.get("column_units", [v.attrs.get("units")])) == (v.shape[1] if v.ndim == 2 else 1)
        joints = ["x0", "y0", "th0"] + [f"th{i}" for i in range(1, 7)]
        assert ds.q.dims == ("t", "joint") and list(ds.joint.values) == joints
        assert list(ds.q.attrs["column_units"]) == ["m", "m"] + ["rad"] * 7 and "units" not in ds.q.attrs
        assert list(ds.qd.attrs["column_units"]) == ["m/s", "m/s"] + ["rad/s"] * 7
        assert ds.X.dims == ds.X_d.dims == ds.X_dot.dims == ("t", "task")
        assert ds.tau.sel(input="tau1").size == len(run.t) and ds.w_norm.attrs["units"] == "1"
        # issue 35, D20: literal units, not the writer's own tables read back
        assert ds["closure"].attrs["units"] == "1" and "mixed units (m, rad)" in ds["closure"].attrs["comment"]
        assert list(ds.X_dot.attrs["column_units"])[-1] == "rad/s"
        assert list(ds.invariants.attrs["column_units"]) == ["J", "kg m/s", "kg m/s", "kg m^2/s"]
        for key in ("status", "scenario", "controller", "library_hash", "config"):
            assert ds.attrs[key], key
        assert ds.attrs["library_hash"] == run.meta["library_hash"]
        np.testing.assert_array_equal(ds.X_dot.sel(task="th_l").values, run.X_dot[:, 5])
        np.testing.assert_array_equal(ds.q.sel(joint="th1").values, run.q[:, 3])


def _old_layout(run) -> xr.Dataset:
    """A run in the netCDF layout of 0.5: one variable per column, with array and column attributes."""
    ds = xr.Dataset(coords={"t": ("t", run.t, {"units": "s"})},
                    attrs={"capture_ctrl_meta": json.dumps(run.meta, sort_keys=True)})  # fmt: skip
    for array, a in run.arrays().items():
        if array == "t":
            continue
        if a.ndim == 1:
            ds[array] = ("t", a, {"array": array, "column": 0})
        else:
            for i, c in enumerate(run.meta["columns"][array]["columns"]):
                name = c if c.startswith(array + "_") else f"{array}_{c}"
                ds[name] = ("t", a[:, i], {"array": array, "column": i})
    return ds


def test_a_netcdf_file_of_0_5_is_still_read(run, tmp_path):
    _old_layout(run).to_netcdf(tmp_path / "old.nc")
    back = cc.SimResult.load(tmp_path / "old.nc")
    assert all(np.array_equal(getattr(back, k), a) for k, a in run.arrays().items())


def test_to_pandas_labels_every_signal(run):
    df = run.to_pandas()
    assert df.index.name == "t" and len(df) == len(run.t) and df.columns.names == ["array", "column"]
    width = sum(np.asarray(a).reshape(len(run.t), -1).shape[1] for k, a in run.arrays().items() if k != "t")
    assert df.shape[1] == width and df.attrs["units"][("q", "th1")] == "rad"
    np.testing.assert_array_equal(df["tau"]["tau1"].to_numpy(), run.tau[:, 3])
    np.testing.assert_array_equal(df[("closure", "closure")].to_numpy(), run.closure)


def test_the_cli_writes_netcdf_and_refuses_a_damaged_file(tmp_path, capsys):
    out = tmp_path / "run.nc"
    assert main(["-q", "simulate", "--t-end", "0.5", "--out", str(out)]) == 0
    assert cc.SimResult.load(out).success
    bad = tmp_path / "bad.nc"
    bad.write_bytes(b"CDF\x01 not a netcdf file")
    with pytest.raises(cc.ConfigError, match=r"bad.nc is not a capture_ctrl result file"):
        cc.SimResult.load(bad)
    other = tmp_path / "other.nc"
    xr.Dataset({"a": ("x", np.zeros(3))}).to_netcdf(other)
    with pytest.raises(cc.ConfigError, match=r"other.nc is not a capture_ctrl result file .*capture_ctrl_meta"):
        cc.SimResult.load(other)


def _nc_with(run, path, edit) -> None:
    ds = _old_layout(run)
    edit(ds)
    ds.to_netcdf(path)


@pytest.mark.parametrize("what,edit,match", [
    ("duplicate column", lambda ds: ds.__setitem__("q_again", ds["q_th1"]),
     r"variables 'q_th1' and 'q_again' both claim column 3 of array 'q'"),
    ("meta a list", lambda ds: ds.attrs.__setitem__("capture_ctrl_meta", "[1, 2]"),
     r"capture_ctrl_meta is a JSON list, not an object"),
    ("a column missing", lambda ds: ds.__delitem__("q_th1"), r"array 'q' has columns \[0, 1, 2, 4"),
    ("stored twice", lambda ds: ds.__setitem__("q", (("t", "joint"), np.zeros((ds.sizes["t"], 9)))),
     r"array 'q' is stored both whole and by column"),
])  # fmt: skip
def test_a_netcdf_file_that_does_not_hold_one_run_is_refused(run, tmp_path, what, edit, match):
    """Issue 35, A7 and B12: two variables claiming one column (q would get 10 columns), in
    the layout of 0.5 (one variable per column); this version's layout: a column fewer."""
    _nc_with(run, tmp_path / "bad.nc", edit)
    with pytest.raises(cc.ConfigError, match=match):
        cc.SimResult.load(tmp_path / "bad.nc")
    run.to_xarray().isel(joint=slice(0, 8)).to_netcdf(tmp_path / "narrow.nc")
    with pytest.raises(cc.ConfigError, match=r"array 'q' has 8 columns; its meta names 9"):
        cc.SimResult.load(tmp_path / "narrow.nc")


def _npz_with(run, path, **changes) -> None:
    arrays = {**run.arrays(), **{k: v for k, v in changes.items() if k != "meta"}}
    np.savez(path, **arrays, meta=np.array(json.dumps(changes.get("meta", run.meta))))


@pytest.mark.parametrize("suffix", [".npz", ".csv", ".nc"])
@pytest.mark.parametrize("what,changes,match", [
    ("config null", {"meta": "config"}, r"meta.config is NoneType, not a table"),
    ("2-D t", {"t": "2d"}, r"its t has shape \(\d+, 1\)"),
    ("NaN", {"q": "nan"}, r"array 'q' holds values that are not finite \(first at sample 0\)"),
    ("integer status", {"meta": "status"}, r"meta is not a JSON object with a status"),
    ("complete too early", {"meta": "t_end"}, r"says complete but ends at t = 2.5 s, not at simulation.t_end = 9 s"),
])  # fmt: skip
def test_damaged_result_files_are_refused_by_the_one_reader(run, tmp_path, suffix, what, changes, match):
    """Issue 35, B12: every format, through one set of checks (show, plot and report read so)."""
    meta = json.loads(json.dumps(run.meta))
    arrays = dict(run.arrays())
    if changes.get("meta") == "config":
        meta["config"] = None
    elif changes.get("meta") == "status":
        meta["status"] = 1
    elif changes.get("meta") == "t_end":
        meta["config"]["simulation"]["t_end"] = 9.0
    if changes.get("t") == "2d":
        arrays["t"] = arrays["t"][:, None]
    if changes.get("q") == "nan":
        arrays["q"] = np.full_like(arrays["q"], np.nan)
    bad = cc.SimResult.__new__(cc.SimResult)  # the damaged content, written by the package's own writers
    bad.__dict__.update(arrays, meta=meta)
    path = tmp_path / f"bad{suffix}"
    if suffix != ".npz" and what == "2-D t":
        pytest.skip("a netCDF coordinate and a CSV column are one-dimensional by construction")
    from capture_ctrl.results import FORMATS

    FORMATS[suffix][0](bad, path)
    with pytest.raises(cc.ConfigError, match=match):
        cc.SimResult.load(path)
    assert main(["show", str(path)]) == 2


@pytest.mark.parametrize("name", ["r.txt", "r.NC", "r", "r.npz.bak"])
def test_an_output_without_a_format_is_refused_before_the_run(tmp_path, capsys, name):
    """Issue 35, B11 (and issue 37: `--out r.txt` silently wrote npz)."""
    assert main(["simulate", "--t-end", "0.1", "--out", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a result file ends in .npz, .csv, .nc" in err, err
    assert ("did you mean .nc?" in err) == (name == "r.NC") and not list(tmp_path.iterdir())


def test_a_full_disk_while_writing_netcdf_is_one_line_and_leaves_nothing(tmp_path):
    """Issue 35, B10: the netCDF library's RuntimeError ('NetCDF: HDF error') under a file-size limit."""
    import subprocess
    import sys
    from pathlib import Path

    cli_path = Path(sys.executable).parent / "capture-ctrl"
    r = subprocess.run(["bash", "-c", f"ulimit -f 100; {cli_path} simulate --t-end 3 --out full.nc"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("error: cannot write full.nc:") and "nothing was written" in r.stderr, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_one_result_type_for_both_dimensions(run, tmp_path):
    """Issue 34, item 5: planar and spatial runs are one SimResult; the arrays that mean the
    same have the same names (a planar run's v is its qd, the state's second half)."""
    from capture_ctrl.results import SpatialResult

    spatial = cc.simulate(cc.load_config("spatial-dual").with_changes({"simulation": {"t_end": 0.05}}))
    assert type(run) is type(spatial) is cc.SimResult and SpatialResult is cc.SimResult
    assert (run.dimension, spatial.dimension) == (2, 3)
    assert run.v is run.qd and run.v.shape == (len(run.t), 9) and spatial.v.shape == (len(spatial.t), 18)
    for r in (run, spatial):
        assert {"t", "q", "tau", "closure", "invariants", "X", "X_d", "u_model"} <= set(r.arrays())
        assert r.tau.shape[1] == r.v.shape[1] and r.status == "complete"
    with pytest.raises(AttributeError, match="a 3-D run has no array 'qd'"):
        _ = spatial.qd
    with pytest.raises(TypeError, match=r"arrays \['target_q'\] that a 2-D run does not have"):
        cc.SimResult(meta={}, **run.arrays(), target_q=np.zeros((len(run.t), 7)))
