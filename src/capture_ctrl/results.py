"""Simulation results: a :class:`SimResult` and its files (NPZ, CSV), written atomically."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ConfigError

__all__ = ["SimResult", "atomic_path"]

Q_LABELS = ["x0", "y0", "th0", "th1", "th2", "th3", "th4", "th5", "th6"]
X_LABELS = ["x0", "y0", "th0", "x_l", "y_l", "th_l"]
TAU_LABELS = ["F_Bx", "F_By", "T_B", "tau1", "tau2", "tau3", "tau4", "tau5", "tau6"]
INV_LABELS = ["T", "P_x", "P_y", "L_z"]

#: Arrays of a result, their column labels, in file order.
ARRAYS: dict[str, list[str] | None] = {
    "t": None,
    "q": Q_LABELS,
    "qd": [n + "_dot" for n in Q_LABELS],
    "X": X_LABELS,
    "X_dot": [n + "_dot" for n in X_LABELS],
    "X_d": [n + "_d" for n in X_LABELS],
    "tau": TAU_LABELS,
    "closure": None,
    "invariants": INV_LABELS,
    "u_model": [f"u_model_{n}" for n in range(6)],
    "u_rfnn": [f"u_rfnn_{n}" for n in range(6)],
    "u_mu": [f"u_mu_{n}" for n in range(6)],
    "w_norm": None,
}


@dataclass
class SimResult:
    """Sampled trajectory of one run.

    Attributes
    ----------
    t : (N,) [s]; q, qd : (N, 9); X, X_dot : (N, 6) eq. 28 (angles in rad); X_d : (N, 6);
    tau : (N, 9) input held from each sample on; closure : (N,) weld residual norm;
    invariants : (N, 4) ``[T, P_x, P_y, L_z]``; u_model, u_rfnn, u_mu : (N, 6) the
    terms of eq. 34; w_norm : (N,) Frobenius norm of the RFNN weights;
    meta : dict (parameters, settings, version, library hash, status).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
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
    meta: dict = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.meta.get("status") == "complete"

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ARRAYS}

    def save(self, path: str | Path, force: bool = False) -> Path:
        """Write ``.npz`` (arrays + ``meta`` as a JSON string) or ``.csv`` atomically.

        Raises
        ------
        ConfigError
            If ``path`` exists and ``force`` is False.
        """
        path = Path(path)
        if path.exists() and not force:
            raise ConfigError(f"output file {path} exists; pass --force to overwrite it")
        with atomic_path(path) as tmp:
            if path.suffix == ".csv":
                self._write_csv(tmp)
            else:
                with open(tmp, "wb") as f:
                    np.savez(f, **self.arrays(), meta=np.array(json.dumps(self.meta, sort_keys=True)))
        return path

    def _write_csv(self, path: Path) -> None:
        cols, names = [], []
        for k, labels in ARRAYS.items():
            a = getattr(self, k)
            cols.append(a.reshape(len(self.t), -1))
            names += labels or [k]
        with open(path, "w") as f:
            f.write("# meta: " + json.dumps(self.meta, sort_keys=True) + "\n")
            np.savetxt(f, np.hstack(cols), delimiter=",", header=",".join(names), comments="", fmt="%.17g")

    @classmethod
    def load(cls, path: str | Path) -> SimResult:
        """Read a file written by :meth:`save` (no pickle)."""
        path = Path(path)
        if path.suffix == ".csv":
            with open(path) as f:
                meta = json.loads(f.readline().removeprefix("# meta: "))
                header = f.readline().strip().split(",")
                data = np.loadtxt(f, delimiter=",", ndmin=2)
            out, j = {}, 0
            for k, labels in ARRAYS.items():
                w = len(labels) if labels else 1
                out[k] = data[:, j : j + w] if labels else data[:, j]
                j += w
            assert header[0] == "t"
            return cls(**out, meta=meta)
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in ARRAYS}
            meta = json.loads(str(z["meta"]))
        return cls(**arrays, meta=meta)


class atomic_path:
    """Context manager yielding a temporary path beside ``path``, renamed onto it on success."""

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __enter__(self) -> Path:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.", suffix=self.path.suffix + ".tmp")
        os.close(fd)
        self.tmp = Path(tmp)
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            os.chmod(self.tmp, 0o644)
            os.replace(self.tmp, self.path)
        else:
            self.tmp.unlink(missing_ok=True)
