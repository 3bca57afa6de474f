"""The same derivation evaluated by SymPy ``lambdify`` + NumPy, without code generation.

A second backend for the primitives and the closed-chain composites: the tests compare
the compiled library against it, and the benchmarks time it as the baseline.
"""

from __future__ import annotations

import functools

import numpy as np
import sympy as sp

from . import composites as cx
from .derive import derive
from .structure import PAPER, Structure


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

    def chain(self, q, qfd) -> cx.Chain:
        return cx.chain(self.o, self.st, self.prim, q, np.reshape(qfd, (-1, 1)), self._mass_l)

    def fdyn(self, q, qfd, tau) -> np.ndarray:
        c = self.chain(q, qfd)
        return cx.forward_dynamics(self.o, c, np.reshape(qfd, (-1, 1)), np.reshape(tau, (-1, 1))).ravel()

    def task_space(self, q, qfd):
        return cx.task_space(self.o, self.st, self.prim, self.chain(q, qfd), q)

    def impact(self, q, qd_pre, ql_dot_pre) -> np.ndarray:
        out = cx.impact(self.o, self.st, self.prim, q, np.reshape(qd_pre, (-1, 1)), np.reshape(ql_dot_pre, (3, 1)),
                        self._mass_l)  # fmt: skip
        return out.ravel()
