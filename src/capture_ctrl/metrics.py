"""Closed-loop metrics of a run and the comparison table of several."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from .io import atomic_path
from .names import TAU_LABELS as _TAU
from .names import X_LABELS as _X

X_LABELS = [n for n, _ in _X]
TAU_LABELS = [n for n, _ in _TAU]

__all__ = ["format_cell", "metrics", "summary_columns", "write_table"]

SETTLING_BAND = 0.02  # fraction of the output's largest error during control
RESTORED_ERROR = 1e-3  # [m, rad] the largest final error of a run that restored the capture pose


def _settling_time(t: np.ndarray, err: np.ndarray, band: float) -> float:
    """Time from t[0] after which |err| stays within ``band`` (inf if it never does; a
    non-finite error is outside any band)."""
    outside = np.flatnonzero(~(np.abs(err) <= band))
    if len(outside) == 0:
        return 0.0
    k = outside[-1]
    return float(t[k + 1] - t[0]) if k + 1 < len(t) else float("inf")


def _x_labels(r) -> list[str]:
    """The output's column names: the planar six, or a spatial robot's twelve (from ``meta``)."""
    return list(r.meta.get("columns", {}).get("X", {}).get("columns", X_LABELS))


def metrics(r) -> dict[str, Any]:
    """RMS and final error per output, settling time, peak ``|tau|`` per actuator, effort,
    largest closure residual; over the control phase ``t >= controller.t_on``.

    Settling time: the latest time, counted from ``t_on``, at which an output's error is
    still outside 2 % of its own largest error in the control phase. ``rms_base`` and
    ``rms_load``: the largest RMS of the base's and of the target's outputs; ``final_max``
    the largest final error (of a spatial run: of :meth:`SimResult.final_errors`, in m
    and rad, which are also columns). ``restored``: the run finished, ``final_max`` is at
    most :data:`RESTORED_ERROR` and every output settled within the run.

    Parameters
    ----------
    r : SimResult
        A run (complete or partial, past t_on).
    """
    t_on = float(r.meta["config"]["controller"]["t_on"])
    sel = r.t >= t_on - 1e-12
    if not sel.any():  # stopped before the control phase: judge its last sample
        sel = np.arange(len(r.t)) == len(r.t) - 1
    t, X, tau = r.t[sel], r.X[sel], r.tau[sel]
    e = r.X_d[sel] - X
    labels = _x_labels(r)
    out: dict[str, Any] = {"scenario": r.meta["scenario"], "controller": r.meta["controller"],
                                   "status": r.meta["status"]}  # fmt: skip
    rms = np.sqrt(np.mean(e**2, axis=0))
    half = len(labels) // 2  # [base pose; target pose]
    out["rms_base"], out["rms_load"] = float(rms[:half].max()), float(rms[half:].max())
    for i, name in enumerate(labels):
        out[f"rms_{name}"] = float(rms[i])
    for i, name in enumerate(labels):
        out[f"final_{name}"] = float(abs(e[-1, i]))
    poses = r.final_errors() if r.meta.get("dimension") == 3 else {}
    out.update({f"final_{k}": v for k, v in poses.items()})
    out["final_max"] = max(poses.values()) if poses else max(out[f"final_{n}"] for n in labels)
    settle = [_settling_time(t, e[:, i], SETTLING_BAND * np.abs(e[:, i]).max()) for i in range(len(labels))]
    out["settling_time_s"] = max(settle)
    tau_labels = r.meta.get("columns", {}).get("tau", {}).get("columns", TAU_LABELS)  # follows the robot
    for i, name in enumerate(tau_labels):
        out[f"peak_{name}"] = float(np.abs(tau[:, i]).max())
    base_torque = [3, 4, 5] if r.meta.get("dimension") == 3 else [2]  # the base's torque: spatial | planar
    out["peak_base_torque"] = float(np.abs(tau[:, base_torque]).max())
    dts = np.diff(t, append=t[-1])
    out["effort"] = float(np.sum(np.sum(tau**2, axis=1) * dts))
    out["closure_max"] = float(
        r.closure[r.t >= 0.0].max(initial=0.0)
    )  # the captured chain's (a planned approach: t < 0)
    # Restored: the run finished, every output ends within RESTORED_ERROR, and every output
    # settled in its 2 % band before the end of the run.
    out["restored"] = bool(r.meta.get("status") == "complete" and out["final_max"] <= RESTORED_ERROR
                           and np.isfinite(out["settling_time_s"]))  # fmt: skip
    return out


def summary_columns(row: dict) -> list[str]:
    """The Markdown summary's columns for a row of :func:`metrics` (planar: :data:`SUMMARY`;
    spatial: the pose errors instead of the twelve outputs).

    Parameters
    ----------
    row : dict
    """
    if "final_base_position" not in row:
        return SUMMARY
    poses = [f"final_{b}_{k}" for b in ("base", "target") for k in ("position", "attitude")]
    return ["scenario", "controller", "status", "rms_base", "rms_load", "settling_time_s", *poses,
            "effort", "closure_max", "restored"]  # fmt: skip


def format_cell(v) -> str:
    """A table cell: 4 significant digits (lists element by element).

    Parameters
    ----------
    v : str, number or list
    """
    if isinstance(v, str):
        return v
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(format_cell(x) for x in v) + "]"
    if not np.isfinite(v):
        return str(v)
    return f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"


def write_table(rows: list[dict], csv_path: Path, md_path: Path, columns: list[str] | None = None) -> None:
    """The metrics of several runs as CSV (all columns) and Markdown (``columns``).

    Parameters
    ----------
    rows : list of dict
        One row per run (:func:`metrics`).
    csv_path, md_path : path
        The two files.
    columns : list of str, optional
        Columns of the Markdown table (default: all).
    """
    keys = list(rows[0])
    with atomic_path(csv_path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    cols = columns or keys
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(("yes" if row.get(c) else "no") if c == "restored" else format_cell(row.get(c, ""))
                                for c in cols) + " |" for row in rows]  # the report's words  # fmt: skip
    with atomic_path(md_path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")


#: Columns of the Markdown summary.
SUMMARY = (
    ["scenario", "controller", "status"] + [f"rms_{n}" for n in X_LABELS] + ["settling_time_s"]
    + [f"final_{n}" for n in X_LABELS] + ["peak_T_B", "peak_tau1", "peak_tau4", "effort", "closure_max", "restored"]
)  # fmt: skip
