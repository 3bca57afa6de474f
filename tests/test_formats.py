"""Issue 26: a run in open formats (netCDF via xarray, pandas) holds the same result as its .npz."""

from __future__ import annotations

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
    run.save(tmp_path / "r.nc")
    with xr.open_dataset(tmp_path / "r.nc") as ds:
        assert ds.attrs["Conventions"].startswith("CF-") and dict(ds.sizes) == {"t": len(run.t)}
        assert ds["t"].attrs["units"] == "s"
        for name, v in ds.data_vars.items():
            assert v.dims == ("t",) and v.dtype == np.float64, name
            assert v.attrs["units"] and v.attrs["long_name"], name
        assert ds["q_th1"].attrs["units"] == "rad" and ds["q_x0"].attrs["units"] == "m"
        assert ds["tau_tau1"].attrs["units"] == "N m" and ds["w_norm"].attrs["units"] == "1"
        for key in ("status", "scenario", "controller", "library_hash", "config"):
            assert ds.attrs[key], key
        assert ds.attrs["library_hash"] == run.meta["library_hash"]
        np.testing.assert_array_equal(ds["X_dot_th_l_dot"].values, run.X_dot[:, 5])


def test_to_pandas_labels_every_signal(run):
    df = run.to_pandas()
    assert df.index.name == "t" and len(df) == len(run.t)
    width = sum(np.asarray(a).reshape(len(run.t), -1).shape[1] for k, a in run.arrays().items() if k != "t")
    assert df.shape[1] == width and df.attrs["units"]["q.th1"] == "rad"
    np.testing.assert_array_equal(df["tau.tau1"].to_numpy(), run.tau[:, 3])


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
