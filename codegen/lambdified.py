"""The same derivation evaluated by SymPy ``lambdify`` + NumPy, without code generation.

A second backend for the primitives and the closed-chain composites: the tests compare
the compiled library against it, and the benchmarks time it as the baseline.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from . import composites as cx
from .derive import PARAM_NAMES, derive


@functools.cache
def _lambdified(name: str):
    prims = derive()
    args = [*prims.q, *prims.qd, *prims.ql, *prims.p]
    return sp.lambdify(args, prims.expr[name], modules="numpy", cse=True)


class LambdifiedModel:
    """Primitives and composites at parameter vector ``p`` (order :data:`PARAM_NAMES`)."""

    def __init__(self, p: np.ndarray):
        self.p = np.asarray(p, dtype=float)
        self.o = cx.numpy_ops()
        self._mass_l = [self.p[PARAM_NAMES.index("m_l")]] * 2 + [self.p[PARAM_NAMES.index("I_l")]]

    def prim(self, name: str, q, qd=None, ql=None) -> np.ndarray:
        qd = np.zeros(9) if qd is None else np.ravel(qd)
        ql = np.zeros(3) if ql is None else np.ravel(ql)
        return np.asarray(_lambdified(name)(*np.ravel(q), *qd, *ql, *self.p), dtype=float)

    def chain(self, q, qfd) -> cx.Chain:
        return cx.chain(self.o, self.prim, q, np.reshape(qfd, (6, 1)), self._mass_l)

    def fdyn(self, q, qfd, tau) -> np.ndarray:
        c = self.chain(q, qfd)
        return cx.forward_dynamics(self.o, c, np.reshape(qfd, (6, 1)), np.reshape(tau, (9, 1))).ravel()

    def task_space(self, q, qfd):
        return cx.task_space(self.o, self.prim, self.chain(q, qfd), q)

    def impact(self, q, qd_pre, ql_dot_pre) -> np.ndarray:
        out = cx.impact(self.o, self.prim, q, np.reshape(qd_pre, (9, 1)), np.reshape(ql_dot_pre, (3, 1)), self._mass_l)
        return out.ravel()
