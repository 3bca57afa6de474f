"""Open formats of a result: an xarray Dataset (netCDF, CF conventions) and a pandas table.

A :class:`~capture_ctrl.results.SimResult` becomes a Dataset with one dimension, ``t``
(the sample time, in s), and one variable per column of each array, since the columns
of an array carry different units (``q`` holds metres and radians). Every variable has
``units`` and ``long_name``; ``array`` and ``column`` attributes say where it came from,
so that :func:`from_dataset` rebuilds the same result. The run's status, message,
scenario, controller, library hash and config are global attributes, and the whole
``meta`` is one more (JSON), so nothing is lost. xarray writes the Dataset as netCDF-4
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

__all__ = ["CONVENTIONS", "from_dataset", "netcdf_safe", "to_dataframe", "to_dataset"]

CONVENTIONS = "CF-1.10"
#: Units of this package that are not UDUNITS spellings, in CF's spelling.
_CF_UNITS = {"-": "1", "m, rad": "1"}
#: The attributes that name the run (the rest of ``meta`` is in ``capture_ctrl_meta``).
_RUN_ATTRS = ("status", "message", "scenario", "controller", "library_hash", "package_version", "structure")


def netcdf_safe(name: str) -> str:
    """``name`` as a netCDF variable name: each character other than A-Z, a-z, 0-9 and _
    becomes _ (a robot's joint names must stay distinct after it: checked when read).

    Parameters
    ----------
    name : str
    """
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


def _variable_name(array: str, column: str) -> str:
    return netcdf_safe(column if column.startswith(array + "_") else f"{array}_{column}")


def _signals(result: SimResult):
    """``(array, column index, column name, unit, doc, values, flat)`` of every column of
    every array but ``t``, in file order (``flat``: a 1-D array)."""
    cols = result.meta["columns"]
    for array, a in result.arrays().items():
        if array == "t" or array not in cols or a is None:
            continue
        info, values = cols[array], a.reshape(len(result.t), -1)
        for i, (column, unit) in enumerate(zip(info["columns"], info["units"])):
            yield array, i, column, unit, info["doc"], values[:, i], a.ndim == 1


def to_dataset(result: SimResult) -> xarray.Dataset:
    """The result as an xarray Dataset: dimension ``t``, one variable per column.

    Parameters
    ----------
    result : SimResult

    Returns
    -------
    xarray.Dataset
    """
    import xarray as xr

    data: dict[str, Any] = {}
    for array, i, column, unit, doc, values, flat in _signals(result):
        name = array if flat else _variable_name(array, column)
        if name in data:
            raise ValueError(f"two columns map to the netCDF variable {name!r}")
        attrs = {"units": _CF_UNITS.get(unit, unit), "long_name": doc if flat else f"{doc}: {column}",
                 "array": array, "column": i}  # fmt: skip
        if unit in _CF_UNITS and unit != "-":
            attrs["comment"] = f"mixed units ({unit}): a norm over residuals of both"
        data[name] = ("t", values, attrs)
    meta = result.meta
    attrs = {k: str(meta.get(k, "")) for k in _RUN_ATTRS}
    attrs.update(
        Conventions=CONVENTIONS,
        title=f"capture_ctrl run: {meta.get('scenario')}, controller {meta.get('controller')}",
        source=f"capture_ctrl {meta.get('package_version', '')} (Cheng & Chen, IEEE/CAA JAS 2020)",
        config=json.dumps(meta.get("config"), sort_keys=True),
        capture_ctrl_meta=json.dumps(meta, sort_keys=True),
    )
    t_attrs = {"units": "s", "long_name": "time since the capture (impact at t = 0)"}
    return xr.Dataset(data, coords={"t": ("t", np.asarray(result.t), t_attrs)}, attrs=attrs)


def from_dataset(ds: xarray.Dataset) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays and ``meta`` of the result a Dataset of :func:`to_dataset` holds
    (``SimResult(**arrays, meta=meta)`` is that result).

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
    flat = set()  # 1-D arrays are stored under their own name
    for name, v in ds.data_vars.items():
        key = (str(v.attrs["array"]), int(v.attrs["column"]))
        if key in owner:
            raise ValueError(f"variables {owner[key]!r} and {name!r} both claim column {key[1]} of array {key[0]!r}")
        owner[key] = str(name)
        parts.setdefault(key[0], {})[key[1]] = v.values
        if name == v.attrs["array"]:
            flat.add(name)
    for array, columns in parts.items():
        if sorted(columns) != list(range(len(columns))):
            raise ValueError(f"array {array!r} has columns {sorted(columns)}, not 0 to {len(columns) - 1}")
        stacked = np.column_stack([columns[i] for i in sorted(columns)])
        arrays[array] = stacked[:, 0] if array in flat else stacked
    return arrays, meta


def to_dataframe(result: SimResult) -> pandas.DataFrame:
    """The result as a pandas DataFrame: index ``t`` [s], a column per signal named
    ``array.column`` (as the CSV header), its unit in ``df.attrs["units"]``.

    Parameters
    ----------
    result : SimResult

    Returns
    -------
    pandas.DataFrame
    """
    import pandas as pd

    columns, units = {}, {}
    for array, _, column, unit, _, values, flat in _signals(result):
        name = array if flat else f"{array}.{column}"
        columns[name], units[name] = values, unit
    df = pd.DataFrame(columns, index=pd.Index(result.t, name="t"))
    df.attrs = {"units": units, **{k: result.meta.get(k) for k in _RUN_ATTRS}}
    return df
