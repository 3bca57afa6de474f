"""Open formats of a result: an xarray Dataset (netCDF, CF conventions) and a pandas table.

A :class:`~capture_ctrl.results.SimResult` becomes a Dataset with the dimension ``t`` (the
sample time, in s) and one variable per array: ``closure`` and ``w_norm`` over ``("t",)``,
each other array over ``("t", D)``, where ``D`` names its columns (:data:`DIMENSIONS`:
``joint`` for ``q``, ``rate`` for ``qd`` / ``v``, ``input`` for ``tau``, ``task`` for ``X``,
``X_dot`` and ``X_d``, ``task_force`` for the terms of eq. 34, ...) and carries their labels
as its coordinate, so ``ds.q.sel(joint="th1")`` works. The units of each column are the
variable's attribute ``column_units`` (a list, one per column); ``units`` holds the unit
too when every column has the same one (CF), and ``long_name`` says what the array is. The
run's status, message, scenario, controller, library hash and config are global attributes,
and the whole ``meta`` is one more (JSON), so nothing is lost and :func:`from_dataset` gives
back the same arrays bit for bit. Files written before 0.6 (one variable per column, with
``array`` and ``column`` attributes) are still read. xarray writes the Dataset as netCDF-4
(``.nc``) with the netCDF4 library.
"""

from __future__ import annotations

import json
import re
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the heavy imports happen only when a format is asked for
    import pandas
    import xarray

#: A :class:`~capture_ctrl.results.SimResult` (which imports this module, not the reverse).
SimResult = Any

__all__ = ["CONVENTIONS", "DIMENSIONS", "from_dataset", "netcdf_safe", "to_dataframe", "to_dataset"]

CONVENTIONS = "CF-1.10"
#: Units of this package that are not UDUNITS spellings, in CF's spelling.
_CF_UNITS = {"-": "1", "m, rad": "1"}
#: The attributes that name the run (the rest of ``meta`` is in ``capture_ctrl_meta``).
_RUN_ATTRS = ("status", "message", "scenario", "controller", "library_hash", "package_version", "structure")
#: The dimension of each array's columns. Arrays that share one share its labels: those
#: of the first of them (``X``'s for ``X_dot`` and ``X_d``; each array's own column names
#: stay in its ``columns`` attribute).
DIMENSIONS = {"q": "joint", "qd": "rate", "v": "rate", "tau": "input", "X": "task", "X_dot": "task", "X_d": "task",
              "invariants": "invariant", "u_model": "task_force", "u_rfnn": "task_force", "u_mu": "task_force",
              "rfnn_err_bound": "task_force", "target_q": "pose", "target_twist": "twist"}  # fmt: skip


def netcdf_safe(name: str) -> str:
    """``name`` as a netCDF variable name: each character other than A-Z, a-z, 0-9 and _
    becomes _ (a robot's joint names must stay distinct after it: checked when read).

    Parameters
    ----------
    name : str
    """
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


def _labels(array: str, columns: list[str]) -> list[str]:
    """The coordinate labels of ``array``'s columns: its names, without the array's own
    prefix or suffix where the names carry it (``u_model_0`` -> ``0``, ``base_x_model`` ->
    ``base_x``), so that the arrays of a shared dimension label it alike."""
    stem = array.removeprefix("u_")
    out = []
    for c in columns:
        for affix in (f"{array}_", f"{stem}_"):
            c = c.removeprefix(affix)
        out.append(c.removesuffix(f"_{stem}").removesuffix("_bound"))
    return out


def to_dataset(result: SimResult) -> xarray.Dataset:
    """The result as an xarray Dataset (module docstring).

    Parameters
    ----------
    result : SimResult

    Returns
    -------
    xarray.Dataset
    """
    import xarray as xr

    cols = result.meta["columns"]
    data: dict[str, Any] = {}
    coords: dict[str, Any] = {"t": ("t", np.asarray(result.t), {"units": "s", "long_name": "time since the capture "
                                                                 "(impact at t = 0)"})}  # fmt: skip
    for array, a in result.arrays().items():
        if array == "t" or array not in cols:
            continue
        info = cols[array]
        units = [_CF_UNITS.get(u, u) for u in info["units"]]
        attrs: dict[str, Any] = {"long_name": info["doc"]}
        if len(set(units)) == 1:
            attrs["units"] = units[0]
        if a.ndim == 1:
            if info["units"][0] in _CF_UNITS and info["units"][0] != "-":
                attrs["comment"] = f"mixed units ({info['units'][0]}): a norm over residuals of both"
            data[array] = (("t",), a, attrs)
            continue
        dim = DIMENSIONS.get(array, f"{array}_column")
        if dim not in coords:
            coords[dim] = (dim, _labels(array, info["columns"]))
        elif len(coords[dim][1]) != a.shape[1]:  # a shared dimension of another size: a dimension of its own
            dim = f"{array}_column"
            coords[dim] = (dim, _labels(array, info["columns"]))
        attrs.update(column_units=units, columns=list(info["columns"]))
        data[array] = (("t", dim), a, attrs)
    meta = result.meta
    attrs = {k: str(meta.get(k, "")) for k in _RUN_ATTRS}
    attrs.update(
        Conventions=CONVENTIONS,
        title=f"capture_ctrl run: {meta.get('scenario')}, controller {meta.get('controller')}",
        source=f"capture_ctrl {meta.get('package_version', '')} (Cheng & Chen, IEEE/CAA JAS 2020)",
        config=json.dumps(meta.get("config"), sort_keys=True),
        capture_ctrl_meta=json.dumps(meta, sort_keys=True),
    )
    return xr.Dataset(data, coords=coords, attrs=attrs)


def from_dataset(ds: xarray.Dataset) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays and ``meta`` of the result a Dataset of :func:`to_dataset` holds
    (``SimResult(**arrays, meta=meta)`` is that result); also of a file written before 0.6,
    one variable per column.

    Parameters
    ----------
    ds : xarray.Dataset

    Returns
    -------
    tuple of (dict, dict)

    Raises
    ------
    ValueError
        The Dataset was not written by :func:`to_dataset`.
    """
    if "capture_ctrl_meta" not in ds.attrs or "t" not in ds.coords:
        raise ValueError("it has no capture_ctrl_meta attribute or no t coordinate")
    meta = json.loads(ds.attrs["capture_ctrl_meta"])
    if not isinstance(meta, dict):
        raise ValueError(f"its capture_ctrl_meta is a JSON {type(meta).__name__}, not an object")
    arrays: dict[str, np.ndarray] = {"t": ds["t"].values}
    parts: dict[str, dict[int, np.ndarray]] = {}
    owner: dict[tuple[str, int], str] = {}
    flat = set()  # 1-D arrays of the old layout are stored under their own name
    for name, v in ds.data_vars.items():
        if "array" not in v.attrs:  # this version's layout: the variable is the array
            if v.dims[:1] != ("t",) or v.ndim > 2:
                raise ValueError(f"variable {name!r} has dimensions {v.dims}, not (t,) or (t, columns)")
            arrays[str(name)] = v.values
            continue
        key = (str(v.attrs["array"]), int(v.attrs["column"]))
        if key in owner:
            raise ValueError(f"variables {owner[key]!r} and {name!r} both claim column {key[1]} of array {key[0]!r}")
        owner[key] = str(name)
        parts.setdefault(key[0], {})[key[1]] = v.values
        if name == v.attrs["array"]:
            flat.add(name)
    for array, columns in parts.items():
        if array in arrays:
            raise ValueError(f"array {array!r} is stored both whole and by column")
        if sorted(columns) != list(range(len(columns))):
            raise ValueError(f"array {array!r} has columns {sorted(columns)}, not 0 to {len(columns) - 1}")
        stacked = np.column_stack([columns[i] for i in sorted(columns)])
        arrays[array] = stacked[:, 0] if array in flat else stacked
    return arrays, meta


def to_dataframe(result: SimResult) -> pandas.DataFrame:
    """The result as a pandas DataFrame: index ``t`` [s], columns a ``(array, column)``
    MultiIndex with the names of ``meta["columns"]`` (``df["q"]["th1"]``, ``df[("tau",
    "tau1")]``; a 1-D array's column is its own name), each column's unit in
    ``df.attrs["units"]`` under the same pair.

    Parameters
    ----------
    result : SimResult

    Returns
    -------
    pandas.DataFrame
    """
    import pandas as pd

    cols = result.meta["columns"]
    blocks, keys, units = [], [], {}
    for array, a in result.arrays().items():
        if array == "t" or array not in cols:
            continue
        info = cols[array]
        blocks.append(np.asarray(a).reshape(len(result.t), -1))
        for c, u in zip(info["columns"], info["units"]):
            keys.append((array, c))
            units[(array, c)] = u
    df = pd.DataFrame(np.hstack(blocks), index=pd.Index(result.t, name="t"),
                      columns=pd.MultiIndex.from_tuples(keys, names=["array", "column"]))  # fmt: skip
    df.attrs = {"units": units, **{k: result.meta.get(k) for k in _RUN_ATTRS}}
    return df
