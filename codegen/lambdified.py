"""The same derivation evaluated by SymPy ``lambdify`` + NumPy, without code generation.

A second backend for the primitives and the closed-chain composites: the tests compare
the compiled library against it, and the benchmarks time it as the baseline.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from capture_ctrl_core.structure import PAPER, Structure

from . import composites as cx
from .derive import derive


@functools.cache
def _lambdified(st: Structure, name: str):
    prims = derive(st)
    args = [*prims.q, *prims.qd, *prims.ql, *prims.p]
    return sp.lambdify(args, prims.expr[name], modules="numpy", cse=True)


class LambdifiedModel:
    """Primitives and composites at parameter vector ``p`` (order ``st.param_names()``).

    Parameters
    ----------
    p : array
        The parameter vector.
    st : Structure
        The robot's structure (default: the paper's).
    """

    def __init__(self, p: np.ndarray, st: Structure = PAPER):
        self.p = np.asarray(p, dtype=float)
        self.st = st
        self.o = cx.numpy_ops()
        names = st.param_names()
        self._mass_l = [self.p[names.index("target.mass")]] * 2 + [self.p[names.index("target.inertia")]]

    def prim(self, name: str, q, qd=None, ql=None) -> np.ndarray:
        qd = np.zeros(self.st.n) if qd is None else np.ravel(qd)
        ql = np.zeros(3) if ql is None else np.ravel(ql)
        return np.asarray(_lambdified(self.st, name)(*np.ravel(q), *qd, *ql, *self.p), dtype=float)

    def chain(self, q, qfd, partition=None) -> cx.Chain:
        part = self.st.partition() if partition is None else partition
        return cx.chain(self.o, self.st, self.prim, _col(q), _col(qfd), self._mass_l, part)

    def fdyn(self, q, qfd, tau) -> np.ndarray:
        c = self.chain(q, qfd)
        return cx.forward_dynamics(self.o, c, _col(qfd), _col(tau)).ravel()

    def accel(self, q, qd, tau) -> np.ndarray:
        return cx.accel_free(self.o, self.st, self.prim, _col(q), _col(qd), _col(tau), self._mass_l).ravel()

    def task_space(self, q, qfd, partition=None):
        return cx.task_space(self.o, self.prim, self.chain(q, qfd, partition), _col(q))

    def impact_full(self, q, qd_pre, ql_dot_pre) -> tuple[np.ndarray, np.ndarray]:
        qd, ql = cx.impact_free(self.o, self.st, self.prim, _col(q), _col(qd_pre), _col(ql_dot_pre), self._mass_l)
        return qd.ravel(), ql.ravel()


def _col(x) -> np.ndarray:
    return np.reshape(np.asarray(x, dtype=float), (-1, 1))
