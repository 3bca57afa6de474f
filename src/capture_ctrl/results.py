"""Simulation results: a :class:`SimResult` and its files (NPZ, netCDF, CSV), written atomically.

Every array's columns are named, with units, in :data:`ARRAYS`; the same names and units
are written into ``meta["columns"]`` of every file and into the CSV header.
"""

from __future__ import annotations

import json
import math
import warnings
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from capture_ctrl_core.fsutil import atomic_path

from .errors import ConfigError

__all__ = ["ARRAYS", "FORMATS", "SPATIAL_ARRAYS", "SimResult", "SpatialResult", "array_columns", "atomic_path",
           "columns", "load_result", "planned_run", "result_format", "save_result", "spatial_columns"]  # fmt: skip

from .names import INV_LABELS as INV_LABELS_U
from .names import Q_LABELS
from .names import TAU_LABELS as TAU_LABELS_U
from .names import X_LABELS as X_LABELS_U

X_LABELS = [n for n, _ in X_LABELS_U]
TAU_LABELS = [n for n, _ in TAU_LABELS_U]


def _rate(unit: str) -> str:
    return unit + "/s"


def array_columns(q_labels: list[tuple[str, str]] | None = None, n_f: int = 6) -> dict[str, list | None]:
    """Arrays of a result: name -> column labels with units (None for a 1-D array), in
    file order, for a robot with coordinates ``q_labels`` and ``n_f`` degrees of freedom.

    Parameters
    ----------
    q_labels : list of (name, unit), optional
        The robot coordinates (default: the paper's nine).
    n_f : int
        Degrees of freedom (the width of the terms of eq. 34).
    """
    q_labels = q_labels or Q_LABELS
    n_j = len(q_labels) - 3
    force = ["N", "N", "N m"] + ["N m"] * (n_f - 3)  # tau_bar components along q_f
    tau = TAU_LABELS_U[:3] + [(f"tau{i}", "N m") for i in range(1, n_j + 1)]
    return {
        "t": None,
        "q": q_labels,
        "qd": [(n + "_dot", _rate(u)) for n, u in q_labels],
        "X": X_LABELS_U,
        "X_dot": [(n + "_dot", _rate(u)) for n, u in X_LABELS_U],
        "X_d": [(n + "_d", u) for n, u in X_LABELS_U],
        "tau": tau,
        "closure": None,
        "invariants": INV_LABELS_U,
        "u_model": [(f"u_model_{i}", u) for i, u in enumerate(force)],
        "u_rfnn": [(f"u_rfnn_{i}", u) for i, u in enumerate(force)],
        "u_mu": [(f"u_mu_{i}", u) for i, u in enumerate(force)],
        "w_norm": None,
        "rfnn_err_bound": [(f"rfnn_err_bound_{i}", u) for i, u in enumerate(force)],
    }


#: The arrays of the paper's robot (their names are the same for every robot).
ARRAYS: dict[str, list[tuple[str, str]] | None] = array_columns()
_SCALAR_UNITS = {"t": "s", "closure": "m, rad", "w_norm": "-"}
_DOCS = {
    "t": "sample time", "q": "robot coordinates", "qd": "robot rates (eq. 14)", "X": "output (eq. 28)",
    "X_dot": "output rate (eq. 29)", "X_d": "desired output", "tau": "input held from the sample on (eq. 25, 47)",
    "closure": "norm of the weld residuals", "invariants": "kinetic energy and momenta of robot + load",
    "u_model": "M_X_hat v + H_X_hat X_dot of eq. 34", "u_rfnn": "W^T Phi of eq. 34", "u_mu": "mu of eq. 34, 38",
    "w_norm": "||W||_F of the RFNN",
    "rfnn_err_bound": "certified bound on |W^T Phi - exact network| (low-rank network; 0 otherwise)",
}  # fmt: skip


def columns(q_labels: list[tuple[str, str]] | None = None, n_f: int = 6) -> dict[str, dict]:
    """``{array: {"doc", "columns": [names], "units": [units]}}``, as stored in ``meta``.

    Parameters
    ----------
    q_labels : list of (name, unit), optional
        The robot coordinates (default: the paper's nine).
    n_f : int
        Degrees of freedom.
    """
    out = {}
    for k, labels in array_columns(q_labels, n_f).items():
        names, units = ([k], [_SCALAR_UNITS[k]]) if labels is None else ([n for n, _ in labels], [u for _, u in labels])
        out[k] = {"doc": _DOCS[k], "columns": names, "units": units}
    return out


class SimResult:
    """The sampled trajectory of one run, planar or spatial, with its status (as scipy's
    ``OdeResult``). The arrays are attributes; ``meta["dimension"]`` (3 for a spatial run)
    says which there are (docs/results.md).

    Attributes
    ----------
    t : (N,) [s]
        Sample times.
    q : (N, nq)
        Robot coordinates (planar: ``x0, y0, th0`` and the joints; spatial: base position,
        base quaternion (x, y, z, w), joint angles).
    v : (N, nv)
        Robot rates (planar: the same array as ``qd``; spatial: base twist in the base frame,
        joint rates).
    qd : (N, n)
        Planar runs: the rates of eq. 14.
    tau : (N, nv)
        The input held from each sample on (in both dimensions).
    X, X_dot, X_d : (N, 6) planar, (N, 12) spatial
        The task output (eq. 28 in the plane), its rate and its desired value.
    closure : (N,)
        Norm of the weld residuals [m, rad].
    invariants : (N, 4) planar ``[T, P_x, P_y, L_z]``, (N, 7) spatial ``[T, P, L]``
    u_model, u_rfnn, u_mu, rfnn_err_bound : (N, n_f) planar, (N, 12) spatial
        The terms of eq. 34 and the low-rank network's certified bound (zeros otherwise).
    w_norm : (N,)
        Frobenius norm of the network weights.
    target_q, target_twist : (N, 7), (N, 6)
        Spatial runs: the target's pose and twist.
    meta : dict
        Status, message, parameters, settings, version, library hash and ``columns``
        (every array's column names and units).

    Parameters
    ----------
    meta : dict, optional
        As the attribute; ``meta["dimension"] = 3`` for a spatial run.
    **arrays : ndarray
        The arrays by name (missing control arrays of a spatial free motion are zeros).

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> r = cc.simulate(cc.load_config().with_changes({"simulation": {"t_end": 2.2}}))
    >>> r.success, r.dimension, r.q.shape == (len(r.t), 9), bool((r.v == r.qd).all())
    (True, 2, True, True)
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    v: np.ndarray
    X: np.ndarray
    X_dot: np.ndarray
    X_d: np.ndarray
    tau: np.ndarray
    closure: np.ndarray
    invariants: np.ndarray
    u_model: np.ndarray
    u_rfnn: np.ndarray
    u_mu: np.ndarray
    w_norm: np.ndarray
    rfnn_err_bound: np.ndarray
    target_q: np.ndarray
    target_twist: np.ndarray
    meta: dict

    def __init__(self, meta: dict | None = None, **arrays: np.ndarray) -> None:
        self.meta = {} if meta is None else meta
        names = _array_names(self.meta)
        unknown = sorted(set(arrays) - set(names))
        if unknown:
            raise TypeError(f"SimResult() got arrays {unknown} that a {self.dimension}-D run does not have")
        for k in names:
            if k in arrays and arrays[k] is not None:
                setattr(self, k, arrays[k])
        missing = [k for k in _REQUIRED[self.dimension] if k not in self.__dict__]
        if missing:
            raise TypeError(f"SimResult() is missing the arrays {missing}")
        n = len(self.t)
        if self.dimension == 3:
            nv = self.v.shape[1] if self.v.ndim == 2 else 0
            for k in SPATIAL_CONTROL:  # a free motion, or a file written before the controller in 3D
                if k not in self.__dict__:
                    setattr(self, k, np.zeros(n) if k == "w_norm" else np.zeros((n, nv if k == "tau" else 12)))
            return
        if "rfnn_err_bound" not in self.__dict__:  # files written before issue 15
            self.rfnn_err_bound = np.zeros_like(self.u_rfnn)
            cols = self.meta.get("columns")
            if cols and "u_rfnn" in cols and "rfnn_err_bound" not in cols:
                units = cols["u_rfnn"]["units"]
                cols["rfnn_err_bound"] = {"doc": _DOCS["rfnn_err_bound"], "units": units,
                                          "columns": [f"rfnn_err_bound_{i}" for i in range(len(units))]}  # fmt: skip
        if "columns" not in self.meta:
            n, n_f = self.q.shape[1] if self.q.ndim == 2 else 9, self.u_model.shape[1] if self.u_model.ndim == 2 else 6
            q = Q_LABELS if n == 9 else Q_LABELS[:3] + [(f"th{i}", "rad") for i in range(1, n - 2)]
            self.meta["columns"] = columns(q, n_f)

    def __getattr__(self, name: str):
        if name == "v" and "qd" in self.__dict__:  # planar: the rates are the state's second half, as in 3D
            return self.__dict__["qd"]
        raise AttributeError(f"a {self.dimension}-D run has no array {name!r}" if name in _ALL_ARRAYS else name)

    @property
    def dimension(self) -> int:
        """2 (planar) or 3 (spatial)."""
        return 3 if self.meta.get("dimension") == 3 else 2

    @property
    def status(self) -> str:
        """``"complete"``, or ``"incomplete"`` for a run that stopped early."""
        return self.meta.get("status", "unknown")

    @property
    def message(self) -> str:
        """Why the run stopped (empty when complete)."""
        return self.meta.get("message", "")

    @property
    def success(self) -> bool:
        """True when the run reached ``t_end``."""
        return self.status == "complete"

    complete = success

    def __repr__(self) -> str:
        end = f"{self.t[-1]:g} s" if len(self.t) else "no samples"
        msg = f", message={self.message!r}" if self.message else ""
        what = (f"structure={self.meta.get('structure')!r}" if self.dimension == 3 else
                f"scenario={self.meta.get('scenario')!r}")  # fmt: skip
        return (f"SimResult(status={self.status!r}, {what}, controller={self.meta.get('controller')!r}, "
                f"samples={len(self.t)}, t_end={end}{msg})")  # fmt: skip

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, SimResult):
            return NotImplemented
        return self.meta == other.meta and self.arrays().keys() == other.arrays().keys() and all(
            np.array_equal(a, getattr(other, k)) for k, a in self.arrays().items())  # fmt: skip

    __hash__ = None  # type: ignore[assignment]  # mutable

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array by name, in file order (no copies)."""
        return {k: self.__dict__[k] for k in _array_names(self.meta) if k in self.__dict__}

    def final_errors(self) -> dict[str, float]:
        """The final errors by name, in m or rad: planar, ``|X_d - X|`` of each output of
        eq. 28 at the last sample (``x0, y0, th0, x_l, y_l, th_l``); spatial, the position and
        attitude errors of the base and the target from their desired poses
        (``base_position``, ``base_attitude``, ``target_position``, ``target_attitude``).

        Returns
        -------
        dict

        Examples
        --------
        >>> import capture_ctrl as cc
        >>> r = cc.simulate(cc.load_config().with_changes({"controller": {"name": "none"},
        ...                                                "simulation": {"t_end": 1.0}}))
        >>> sorted(r.final_errors())
        ['th0', 'th_l', 'x0', 'x_l', 'y0', 'y_l']
        """
        return _final_errors_spatial(self) if self.dimension == 3 else _final_errors_planar(self)

    def view(self, model=None):
        """This run in 3D in the browser (:mod:`capture_ctrl.view`): shown inline in a
        notebook, or ``.save("run.html")``; ``capture-ctrl view RUN --out run.html``.

        Parameters
        ----------
        model : Model, optional
            The run's compiled model (loaded from its robot if omitted).

        Returns
        -------
        View
        """
        from .view import view

        return view(self, model)

    def summary(self) -> str:
        """A few lines: status, scenario, final errors, settling, peak inputs (planar), the
        drift of the invariants over the free motion and the networks' bound (spatial).

        Returns
        -------
        str
        """
        return _summary_spatial(self) if self.dimension == 3 else _summary_planar(self)

    def to_xarray(self):
        """The run as an xarray Dataset (dimension ``t``, a variable per signal with
        ``units`` and ``long_name``, the run's status and config as attributes;
        :mod:`capture_ctrl.formats`).

        Returns
        -------
        xarray.Dataset
        """
        from .formats import to_dataset

        return to_dataset(self)

    def to_pandas(self):
        """The run as a pandas DataFrame indexed by ``t``, a column per signal
        (``q.x0``, ``tau.tau1``, ...), units in ``df.attrs["units"]``.

        Returns
        -------
        pandas.DataFrame
        """
        from .formats import to_dataframe

        return to_dataframe(self)

    def save(self, path: str | Path, force: bool = False) -> Path:
        """Write the run to ``path`` atomically, in the format of its suffix: ``.npz`` (arrays +
        ``meta`` as JSON; needs only NumPy, each array whole, the fastest), ``.nc`` (netCDF-4,
        CF conventions, :meth:`to_xarray`; for xarray, netCDF and HDF5 tools) or ``.csv``
        (text, a column per signal, ``meta`` on the first line).

        Parameters
        ----------
        path : path
            Its folder must exist.
        force : bool
            Overwrite an existing file.

        Returns
        -------
        Path

        Raises
        ------
        ConfigError
            Another suffix, ``path`` exists and ``force`` is False, or it cannot be written
            (a full disk): nothing is left behind.
        """
        return save_result(self, path, force)

    @classmethod
    def load(cls, path: str | Path) -> SimResult:
        """Read a file written by :meth:`save` (no pickle): a planar or a spatial run.

        Parameters
        ----------
        path : path
            A ``.npz``, ``.nc`` or ``.csv`` file.

        Raises
        ------
        ConfigError
            The file is missing or is not a result file (saying why).
        """
        return load_result(path)


#: Before 0.6 a spatial run had a class of its own; it is the one :class:`SimResult` now.
SpatialResult = SimResult


def _final_errors_planar(r: SimResult) -> dict[str, float]:
    """The final error of each output of eq. 28, ``|X_d - X|`` at the last sample, by name
    (``x0, y0, th0`` of the base, ``x_l, y_l, th_l`` of the target), in m or rad.

    Returns
    -------
    dict
    """
    if not len(r.t):
        return {}
    return {n: float(abs(r.X_d[-1, i] - r.X[-1, i])) for i, n in enumerate(X_LABELS)}


def _limit_lines(r: SimResult) -> list[str]:
    """The summary's line on the joint limits the run crossed (``meta["limits"]``)."""
    crossed, clipped, out = r.meta.get("limits") or [], r.meta.get("saturation") or [], []
    unit = {"lower": "rad", "upper": "rad", "velocity": "rad/s", "effort": "N m"}
    if crossed:
        items = [f"{c['joint']} {c['kind']} {c['limit']:.4g} {unit.get(c['kind'], '')} (from t = {c['first_t']:.3g} "
                 f"s, worst {c['worst']:.4g})" for c in crossed]  # fmt: skip
        out.append(f"limits      CROSSED: {'; '.join(items)}")
    if clipped:
        items = [f"{c['joint']} at {c['limit']:.4g} N m (from t = {c['first_t']:.3g} s, commanded up to "
                 f"{c['worst']:.4g})" for c in clipped]  # fmt: skip
        out.append(f"saturated   {'; '.join(items)}")
    return out


def _approach_line(r: SimResult, ap: dict) -> str:
    """The summary's line on a planned capture's approach (``meta["approach"]``)."""
    gap = ap["planned_contact_gap"]
    if ap.get("snap_rad") is None:  # missed: no contact
        return f"approach    planned, from t = {r.t[0]:.4g} s; no capture (nearest {ap['miss_m']:.3g} m)"
    imp, planned = r.meta.get("impact", {}), ap.get("planned_impact", {})
    return (f"approach    planned, from t = {r.t[0]:.4g} s: contact {ap['miss_m']:.2g} m from the grips, "
            f"{gap['t']:+.3g} s from the plan's, state within {max(gap['q'], gap['qd']):.2g} of its prediction; "
            f"impact lost {imp.get('energy_loss_J', float('nan')):.4g} J (planned "
            f"{planned.get('energy_lost', float('nan')):.4g} J)")  # fmt: skip


def _summary_planar(r: SimResult) -> str:
    """A few lines: status, scenario, final errors, settling time and peak inputs.

    Returns
    -------
    str
    """
    from .metrics import metrics

    lines = [f"status      {r.status}{': ' + r.message if r.message else ''}",
             f"scenario    {r.meta.get('scenario')}, controller {r.meta.get('controller')}, "
             f"{len(r.t)} samples to t = {r.t[-1]:g} s" if len(r.t) else "no samples"]  # fmt: skip
    if len(r.t) > 1 and "config" in r.meta and r.t[-1] >= float(r.meta["config"]["controller"]["t_on"]):
        m = metrics(r)
        finals = ", ".join(f"{n} {e:.3g}" for n, e in r.final_errors().items())
        lines.append(f"final error {finals}  [m, rad]")
        settle = m["settling_time_s"]
        when = f"{settle:.3g} s after t_on" if np.isfinite(settle) else "never within the run"
        lines.append(f"settling    {when} (2 % band)")
        peaks = ", ".join(f"{n} {m[f'peak_{n}']:.3g}" for n in r.meta["columns"]["tau"]["columns"])
        lines.append(f"peak input  {peaks}  [N, N m]")
        lines.append(f"closure     max {m['closure_max']:.3g}")
    ap = r.meta.get("approach")
    if ap:
        lines.append(_approach_line(r, ap))
    net = r.meta.get("rfnn") or {}
    if "err_bound_rel" in net:
        over = "; EXCEEDS the tolerance" if net["err_bound_rel"] > net["tolerance"] else ""
        lines.append(f"network     low-rank, ranks {net['ranks'][0]} + {net['ranks'][1]}, certified bound "
                     f"{net['err_bound_rel']:.2g} of max |W^T Phi| "
                     f"(tolerance {net['tolerance']:g}{over})")  # fmt: skip
    return "\n".join(lines + _limit_lines(r))


#: The arrays of a spatial run (columns and units: :func:`spatial_columns`).
SPATIAL_ARRAYS = ("t", "q", "v", "target_q", "target_twist", "invariants", "closure", "X", "X_d", "X_dot", "tau",
                  "u_model", "u_rfnn", "u_mu", "rfnn_err_bound", "w_norm")  # fmt: skip
#: The arrays of the controller in 3D (zeros in a free motion; absent from files of 0.3).
SPATIAL_CONTROL = SPATIAL_ARRAYS[7:]
#: The arrays a result of each dimension must have.
_REQUIRED = {2: ("t", "q", "qd", "X", "X_dot", "X_d", "tau", "closure", "invariants", "u_model", "u_rfnn", "u_mu",
                 "w_norm"), 3: ("t", "q", "v", "target_q", "target_twist", "invariants", "closure")}  # fmt: skip
_ALL_ARRAYS = {*ARRAYS, *SPATIAL_ARRAYS}


#: The task output of a spatial robot (capture_ctrl.controller3d).
TASK_3D = [f"{b}_{c}" for b in ("base", "target") for c in ("x", "y", "z", "ax", "ay", "az")]


def spatial_columns(robot) -> dict[str, dict]:
    """Column names and units of every array of a spatial result.

    Parameters
    ----------
    robot : SpatialRobot
    """
    joints = robot.joint_names
    pose = ["x", "y", "z", "qx", "qy", "qz", "qw"]
    pose_u = ["m"] * 3 + ["1"] * 4
    twist, twist_u = ["vx", "vy", "vz", "wx", "wy", "wz"], ["m/s"] * 3 + ["rad/s"] * 3
    pos, force = (["m"] * 3 + ["1"] * 3) * 2, (["N"] * 3 + ["N m"] * 3) * 2
    return {
        "t": {"doc": "sample time", "columns": ["t"], "units": ["s"]},
        "q": {"doc": "robot pose: base position (world), base quaternion (x, y, z, w), joint angles",
              "columns": [f"base_{c}" for c in pose] + joints, "units": pose_u + ["rad"] * len(joints)},
        "v": {"doc": "robot rates: base linear and angular velocity (base frame), joint rates",
              "columns": [f"base_{c}" for c in twist] + [f"{j}_dot" for j in joints],
              "units": twist_u + ["rad/s"] * len(joints)},
        "target_q": {"doc": "target pose: position (world), quaternion (x, y, z, w)",
                     "columns": [f"target_{c}" for c in pose], "units": pose_u},
        "target_twist": {"doc": "target twist in the target frame [linear; angular]",
                         "columns": [f"target_{c}" for c in twist], "units": twist_u},
        "invariants": {"doc": "kinetic energy, linear momentum, angular momentum about the world origin (world)",
                       "columns": ["T", "P_x", "P_y", "P_z", "L_x", "L_y", "L_z"],
                       "units": ["J"] + ["kg m/s"] * 3 + ["kg m^2/s"] * 3},
        "closure": {"doc": "norm of the other arms' weld residuals", "columns": ["closure"], "units": ["m, rad"]},
        **{k: {"doc": doc, "columns": [f"{c}{suffix}" for c in TASK_3D], "units": units}
           for k, doc, suffix, units in (
               ("X", "task output: base and target positions (world), attitudes a = 2 eps (docs/controller.md)", "",
                pos), ("X_d", "desired task output", "_d", pos),
               ("X_dot", "task output rate", "_dot", [f"{u}/s" for u in pos]),
               ("u_model", "model term of eq. 34 (task force)", "_model", force),
               ("u_rfnn", "network term W^T Phi of eq. 34 (task force)", "_rfnn", force),
               ("u_mu", "H-infinity term of eq. 38 (task force)", "_mu", force),
               ("rfnn_err_bound", "certified bound of the low-rank networks per output", "_bound", force))},
        "tau": {"doc": "input: base force and torque (base frame), joint torques",
                "columns": [f"base_{c}" for c in ("fx", "fy", "fz", "nx", "ny", "nz")] + joints,
                "units": ["N"] * 3 + ["N m"] * (3 + len(joints))},
        "w_norm": {"doc": "Frobenius norm of both networks' weights", "columns": ["w_norm"], "units": ["1"]},
    }  # fmt: skip


def pose_errors(X_d: np.ndarray, X: np.ndarray) -> dict[str, np.ndarray]:
    """The position errors [m] and attitude errors [rad] (the angle of ``R_d^T R``) of the base
    and the target, from rows of the spatial task's output ``X`` and its desired ``X_d`` (N, 12).

    Parameters
    ----------
    X_d, X : (N, 12) arrays
    """
    out = {}
    for b, body in enumerate(("base", "target")):
        e = X_d[:, 6 * b : 6 * b + 3] - X[:, 6 * b : 6 * b + 3]
        out[f"{body}_position"] = np.linalg.norm(e, axis=1)
        qd, q = (np.c_[A[:, 6 * b + 3 : 6 * b + 6] / 2, np.sqrt(np.maximum(0.0, 1 - np.sum(
            A[:, 6 * b + 3 : 6 * b + 6] ** 2, axis=1) / 4))] for A in (X_d, X))  # fmt: skip
        w = np.sum(qd * q, axis=1)  # the quaternion of R_d^T R: (w, v) as in quaternion_angle
        v = qd[:, 3:4] * q[:, :3] - q[:, 3:4] * qd[:, :3] - np.cross(qd[:, :3], q[:, :3])
        out[f"{body}_attitude"] = 2 * np.arctan2(np.linalg.norm(v, axis=1), np.abs(w))
    return out


def quaternion_angle(a, b) -> float:
    """The angle [rad] of the rotation between unit quaternions ``a`` and ``b`` (x, y, z, w):
    ``2 atan2(|v|, |w|)`` of ``conj(a) b``, accurate at small angles (unlike an arccos of a
    trace) and the same for ``b`` and ``-b``."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    w = a[3] * b[3] + a[:3] @ b[:3]
    v = a[3] * b[:3] - b[3] * a[:3] - np.cross(a[:3], b[:3])
    return float(2 * math.atan2(np.linalg.norm(v), abs(w)))


def _final_errors_spatial(r: SimResult) -> dict[str, float]:
    """The final error of the base's and the target's poses from the desired ones (the
    capture pose, ``[capture]``, or where a tracking reference ends), by name:
    ``base_position``, ``base_attitude``, ``target_position``, ``target_attitude``, in m
    (distance) or rad (the angle of ``R_d^T R``).

    Returns
    -------
    dict
    """
    from .robot3d import quat_from_matrix, rpy_matrix

    capture = r.meta.get("config", {}).get("capture")
    if not len(r.t) or not capture:
        return {}
    out = {}
    if r.X.any():  # against X_d (a moving reference too), from the task's coordinates
        return {k: float(v[0]) for k, v in pose_errors(r.X_d[-1:], r.X[-1:]).items()}
    for body, pose in (("base", r.q[-1, :7]), ("target", r.target_q[-1])):  # a file of 0.3
        d = capture[body]
        out[f"{body}_position"] = float(np.linalg.norm(pose[:3] - np.asarray(d["xyz"], dtype=float)))
        out[f"{body}_attitude"] = quaternion_angle(quat_from_matrix(rpy_matrix(d["rpy"])), pose[3:7])
    return out


def _summary_spatial(r: SimResult) -> str:
    """Status, the controller and its network's bound, the drift of the invariants over
    the free motion, the closure and the final errors."""
    controller = r.meta.get("controller", "none")
    t_on = float(r.meta.get("config", {}).get("controller", {}).get("t_on", np.inf))
    free = r.t <= (t_on if controller != "none" else np.inf) + 1e-12
    inv = r.invariants[free] if free.any() else r.invariants[:1]
    drift = np.abs(inv - inv[0]).max(axis=0) / np.maximum(np.abs(inv[0]), 1e-300)
    finals = ", ".join(f"{n} {e:.3g}" for n, e in r.final_errors().items())
    what = "free motion" if controller == "none" else f"{controller} from t_on = {t_on:g} s"
    net = r.meta.get("rfnn") or {}
    lines = [
        f"status      {r.status}{': ' + r.message if r.message else ''}",
        f"structure   {r.meta.get('structure')}, {len(r.t)} samples to t = {r.t[-1]:g} s ({what})",
    ]
    if "err_bound_rel" in net:
        lines.append(
            f"network     {net['algorithm']} per subsystem ({', '.join(net['subsystems'])}), certified "
            f"bound {net['err_bound_rel']:.3g} of max |W^T Phi| (tolerance {net['tolerance']:g})"
        )
    elif net:
        lines.append(f"network     {net['algorithm']} (exact) per subsystem ({', '.join(net['subsystems'])})")
    momentum = np.abs(inv - inv[0])[:, 1:].max()
    lines += [f"invariants  energy drift {drift[0]:.2g}, largest momentum drift {momentum:.2g} (free motion"
              f"{', to t_on' if controller != 'none' else ''})",
              f"closure     max {r.closure.max():.3g}"]  # fmt: skip
    if finals:
        lines.append(f"final error {finals}  [m, rad] (from the desired pose)")
    return "\n".join(lines + _limit_lines(r))


# --- files: one writer and one reader per suffix, one set of checks -------------------------


def _write_npz(result: SimResult, tmp: Path) -> None:
    arrays: dict[str, Any] = {**result.arrays(), "meta": np.array(json.dumps(result.meta, sort_keys=True))}
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)


def _read_npz(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path, allow_pickle=False) as z:
        if "meta" not in z.files:
            raise ValueError("it has no meta")
        return {k: z[k] for k in z.files if k != "meta"}, json.loads(str(z["meta"]))


def _write_csv(result: SimResult, tmp: Path) -> None:
    cols, names = [], []
    for k, a in result.arrays().items():  # file order; widths and units from meta (they follow the robot)
        info = result.meta["columns"][k]
        cols.append(a.reshape(len(result.t), -1))
        labels = [k if info["columns"] == [k] else f"{k}.{c}" for c in info["columns"]]
        names += [f"{n} [{u}]" for n, u in zip(labels, info["units"])]
    with open(tmp, "w") as f:
        f.write("# meta: " + json.dumps(result.meta, sort_keys=True) + "\n")
        np.savetxt(f, np.hstack(cols), delimiter=",", header=",".join(names), comments="", fmt="%.17g")


def _read_csv(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with open(path) as f, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # an empty table is our error, not numpy's warning
        meta = json.loads(f.readline().removeprefix("# meta: "))
        header = f.readline().strip().split(",")
        data = np.loadtxt(f, delimiter=",", ndmin=2)
    if not isinstance(meta, dict) or not isinstance(meta.get("columns"), dict):
        raise ValueError("its meta line is not a JSON object with columns")
    cols = meta["columns"]
    widths = {k: len(cols[k]["columns"]) for k in _array_names(meta) if isinstance(cols.get(k), dict)}
    if data.shape[0] == 0 or data.shape[1] != sum(widths.values()):
        raise ValueError(f"its table has {data.shape[1]} columns and {data.shape[0]} rows for the "
                         f"{sum(widths.values())} columns its meta names")  # fmt: skip
    if not header[0].startswith("t"):
        raise ValueError("first column is not t")
    out, j = {}, 0
    for k, w in widths.items():  # arrays added since the file was written are missing
        out[k] = data[:, j] if k in _FLAT else data[:, j : j + w]
        j += w
    return out, meta


def _write_nc(result: SimResult, tmp: Path) -> None:
    try:
        result.to_xarray().to_netcdf(tmp, engine="netcdf4", format="NETCDF4")
    except RuntimeError as exc:  # the netCDF library's own error (a full disk, a size limit)
        raise OSError(str(exc)) from None


def _read_nc(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    import xarray as xr

    from .formats import from_dataset

    if not path.is_file():
        raise FileNotFoundError(path)
    with xr.open_dataset(path, engine="netcdf4") as ds:
        return from_dataset(ds.load())


#: The result files by suffix: ``(write, read)``. A new format is one entry.
FORMATS = {".npz": (_write_npz, _read_npz), ".csv": (_write_csv, _read_csv), ".nc": (_write_nc, _read_nc)}
#: The arrays of one column in every result (the rest are one column per name in meta).
_FLAT = ("t", "closure", "w_norm")


def _array_names(meta: dict) -> tuple[str, ...]:
    return SPATIAL_ARRAYS if meta.get("dimension") == 3 else tuple(ARRAYS)


def result_format(path: str | Path, flag: str = "--out") -> str:
    """The suffix of a result file ``path``, refused before any work when no format has it.

    Parameters
    ----------
    path : path
    flag : str
        What gave the path, for the message (``--out`` or ``path``).

    Raises
    ------
    ConfigError
        The suffix is not one of :data:`FORMATS` (case counts).
    """
    suffix = Path(path).suffix
    if suffix not in FORMATS:
        near = [k for k in FORMATS if k == suffix.lower()]
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise ConfigError(f"{flag} {path}: a result file ends in {', '.join(FORMATS)}, not {suffix or 'nothing'!r}"
                          f"{hint}")  # fmt: skip
    return suffix


def save_result(result: SimResult, path: str | Path, force: bool = False) -> Path:
    """Write ``result`` to ``path`` in the format of its suffix (:data:`FORMATS`), atomically:
    on any failure (a full disk, a size limit) nothing is left behind and an existing file
    stays as it was.

    Parameters
    ----------
    result : SimResult
    path : path
    force : bool
        Overwrite an existing file.

    Raises
    ------
    ConfigError
        An unknown suffix, ``path`` exists and ``force`` is False, or it cannot be written.
    """
    path = Path(path)
    write = FORMATS[result_format(path, "path")][0]
    if path.exists() and not force:
        raise ConfigError(f"output file {path} exists; pass force=True to overwrite it")
    try:
        with atomic_path(path) as tmp:
            write(result, tmp)
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc.strerror or exc}; nothing was written") from None
    return path


def load_result(path: str | Path) -> SimResult:
    """The result in a file written by :func:`save_result` (no pickle), planar or spatial
    as its ``meta`` says, after one set of checks (:func:`_check_arrays`).

    Parameters
    ----------
    path : path

    Raises
    ------
    ConfigError
        The file is missing, or is not a result file (saying why).
    """
    path = Path(path)
    try:
        read = FORMATS[result_format(path, "result file")][1]
        arrays, meta = read(path)
        names = _check_arrays(arrays, meta)
        return SimResult(**{k: arrays[k] for k in names if k in arrays}, meta=meta)
    except FileNotFoundError:
        raise ConfigError(f"result file {path} does not exist") from None
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError, EOFError, zipfile.BadZipFile) as exc:
        reason = f"{type(exc).__name__}: {exc}" if "pickle" not in str(exc) else "pickled data, not arrays"
        raise ConfigError(f"{path} is not a capture_ctrl result file ({reason})") from None


def _check_arrays(arrays: dict[str, np.ndarray], meta) -> tuple[str, ...]:
    """A result file's arrays and meta, as this package writes them, for both dimensions:
    a JSON object with a status and tables, a finite increasing 1-D ``t``, one row per
    sample and the columns its meta names in every array, no value that is not finite,
    and a "complete" run that reaches its ``t_end``. Returns the array names of its kind."""
    if not isinstance(meta, dict) or meta.get("status") not in ("complete", "incomplete"):
        raise ValueError("its meta is not a JSON object with a status (complete or incomplete)")
    for key in ("config", "columns", "robot"):
        if key in meta and not isinstance(meta[key], dict):
            raise ValueError(f"its meta.{key} is {type(meta[key]).__name__}, not a table")
    names = _array_names(meta)
    required = ("t", "q", "invariants", "closure") + (("v", "target_q", "target_twist") if names is SPATIAL_ARRAYS
                                                       else ("qd", "X", "X_dot", "X_d", "tau"))  # fmt: skip
    for k in required:
        if k not in arrays:
            raise ValueError(f"it has no array {k!r}")
    t = np.asarray(arrays["t"])
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"its t has shape {t.shape}; it must be one sample time per row")
    cols = meta.get("columns") or {}
    for k in names:
        if k not in arrays:
            continue
        a = np.asarray(arrays[k])
        if a.dtype.kind not in "fiu":
            raise ValueError(f"array {k!r} holds {a.dtype}, not numbers")
        if a.ndim != (1 if k in _FLAT else 2) or a.shape[0] != t.size:
            raise ValueError(f"array {k!r} has shape {a.shape} for {t.size} samples of t")
        width = len((cols.get(k) or {}).get("columns") or []) if k not in _FLAT else 1
        if a.ndim == 2 and width and a.shape[1] != width:
            raise ValueError(f"array {k!r} has {a.shape[1]} columns; its meta names {width}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"array {k!r} holds values that are not finite (first at sample "
                             f"{int(np.flatnonzero(~np.isfinite(a.reshape(t.size, -1)).any(axis=1))[0])})")  # fmt: skip
    if np.any(np.diff(t) < 0):
        raise ValueError("its t is not increasing")
    t_end = ((meta.get("config") or {}).get("simulation") or {}).get("t_end")
    if meta["status"] == "complete" and isinstance(t_end, (int, float)) and abs(t[-1] - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError(f"it says complete but ends at t = {t[-1]:g} s, not at simulation.t_end = {t_end:g} s")
    return names


def load_runs(results_dir: str | Path) -> dict[str, SimResult]:
    """The runs of a ``compare`` folder (``runs/*.npz``), controllers in the usual order.

    Parameters
    ----------
    results_dir : path
        A folder written by ``capture-ctrl compare``.

    Raises
    ------
    ConfigError
        No run, a damaged one, or runs that cannot be compared side by side (another robot,
        scenario, length or control start), naming the two files and what differs.
    """
    from .names import CONTROLLERS

    results_dir = Path(results_dir)
    runs = {p.stem: SimResult.load(p) for p in sorted((results_dir / "runs").glob("*.npz"))}
    if not runs:
        raise ConfigError(
            f"no runs in {results_dir / 'runs'}: run `capture-ctrl compare --out-dir {results_dir}` first"
        )
    first, ref = next(iter(runs.items()))
    for name, r in runs.items():
        for what, get in _COMPARABLE:
            a, b = get(ref.meta), get(r.meta)
            if a != b:
                raise ConfigError(
                    f"{results_dir / 'runs'} mixes runs of different {what}: {first}.npz ({_short(a)}) and {name}.npz "
                    f"({_short(b)}); report and plot them from separate folders"
                )
    return {k: runs[k] for k in sorted(runs, key=lambda k: CONTROLLERS.index(k) if k in CONTROLLERS else 99)}


def planned_run(results_dir: Path) -> SimResult | None:
    """The planned capture of a results folder (``planned/run.npz``, of ``simulate --plan``;
    ``make demo`` writes it), or None.

    Parameters
    ----------
    results_dir : path
    """
    path = Path(results_dir) / "planned" / "run.npz"
    return SimResult.load(path) if path.exists() else None


#: What the runs of one report share: the same robot, scenario, length and control start.
_COMPARABLE = (
    ("robots", lambda m: m.get("robot") or m.get("structure")),
    ("scenarios", lambda m: m.get("scenario")),
    ("lengths (simulation.t_end)", lambda m: (m.get("config") or {}).get("simulation", {}).get("t_end")),
    ("control starts (controller.t_on)", lambda m: (m.get("config") or {}).get("controller", {}).get("t_on")),
)


def _short(value) -> str:
    if isinstance(value, dict):  # a robot: its arms, shortly
        arms = value.get("arms") or []
        return "arms " + ", ".join(f"{a.get('name')} ({len(a.get('links') or [])} links)" for a in arms)
    return f"{value:g} s" if isinstance(value, float) else str(value)
