"""Closed-chain composites (paper eq. 12-17, 29-31, 15), written once for two backends.

The same formulas run on CasADi SX (to generate C) and on NumPy (the lambdified
reference path of tests and benchmarks), through a tiny :class:`Ops` interface. The
small inverses (``G_R^-1``, ``J_lL^-1``, ``J_0^-1``, ``(J_l^T)^+``) stay linear solves.

``prim(name, q, qd)`` returns the primitive ``name`` of :mod:`derive` at a state; ``p``
is bound inside it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

Prim = Callable[..., Any]


@dataclass(frozen=True)
class Ops:
    """Matrix operations of one backend."""

    solve: Callable[[Any, Any], Any]
    zeros: Callable[[int, int], Any]
    eye: Callable[[int], Any]
    hcat: Callable[[list], Any]
    vcat: Callable[[list], Any]
    diag: Callable[[list], Any]


def numpy_ops() -> Ops:
    import numpy as np

    return Ops(
        solve=np.linalg.solve,
        zeros=lambda r, c: np.zeros((r, c)),
        eye=np.eye,
        hcat=np.hstack,
        vcat=np.vstack,
        diag=lambda v: np.diag(np.asarray(v, dtype=float)),
    )


def casadi_ops() -> Ops:
    import casadi as ca

    return Ops(
        solve=ca.solve,
        zeros=ca.SX.zeros,
        eye=ca.SX.eye,
        hcat=lambda xs: ca.horzcat(*xs),
        vcat=lambda xs: ca.vertcat(*xs),
        diag=lambda v: ca.diag(ca.vertcat(*v)),
    )


@dataclass(frozen=True)
class Chain:
    """Closed-chain quantities at one state ``(q, qf_dot)``."""

    U: Any  # (6, 9) eq. 12
    U_dot: Any  # (6, 9)
    qd: Any  # (9, 1) all nine rates, eq. 14
    ql_dot: Any  # (3, 1) load rates, eq. 10
    M_bar: Any  # (6, 6) eq. 17
    H_bar: Any  # (6, 6) eq. 17, last factor J_L (model.md)
    C_l: Any  # (6, 3) U J^T (J_l^T)^+ M_l J_lL^-1, the load's share
    M: Any  # (9, 9)


def U_matrix(o: Ops, G_L, G_R):
    """Eq. 12-13: ``U = [I_6  U_1^T]``, ``U_1 = [O_3  G_R^-1 G_L]``; also ``G_R^-1 G_L``."""
    S = o.solve(G_R, G_L)
    U1 = o.hcat([o.zeros(3, 3), S])  # eq. 13
    return o.hcat([o.eye(6), U1.T]), S


def chain(o: Ops, prim: Prim, q, qf_dot, mass_l) -> Chain:
    """Evaluate eq. 12-17 at ``(q, qf_dot)``.

    Parameters
    ----------
    o : Ops
        Backend.
    prim : callable
        ``prim(name, q, qd)`` evaluating a primitive of :mod:`derive`.
    q : (9, 1)
        Robot coordinates on the weld manifold.
    qf_dot : (6, 1)
        Independent rates ``[x0, y0, th0, th1, th2, th3]_dot``.
    mass_l : sequence of 3
        ``(m_l, m_l, I_l)``, the load's inertia matrix ``M_l`` (eq. 3).
    """
    G_L, G_R = prim("G_L", q), prim("G_R", q)
    U, S = U_matrix(o, G_L, G_R)
    qd = U.T @ qf_dot  # eq. 14
    # d/dt (G_R^-1 G_L) = G_R^-1 (G_L_dot - G_R_dot G_R^-1 G_L), with the true right rates.
    S_dot = o.solve(G_R, prim("G_L_dot", q, qd) - prim("G_R_dot", q, qd) @ S)
    U_dot = o.hcat([o.zeros(6, 6), o.vcat([o.zeros(3, 3), S_dot.T])])

    M, H, J = prim("M", q), prim("H", q, qd), prim("J", q)
    J_l, J_lL, J_L = prim("J_l", q), prim("J_lL", q), prim("J_L", q)
    M_l = o.diag(mass_l)
    # (J_l^T)^+ = J_l (J_l^T J_l)^-1, since J_l^T (3 x 6) has full row rank (eq. 6).
    Jlt_pinv = o.solve(J_l.T @ J_l, J_l.T).T
    C_l = U @ J.T @ Jlt_pinv @ M_l @ o.solve(J_lL, o.eye(3))  # eq. 17, load term
    M_bar = U @ M @ U.T + C_l @ J_L  # eq. 17
    J_L_dot, J_lL_dot = prim("J_L_dot", q, qd), prim("J_lL_dot", q, qd)
    H_bar = U @ (H @ U.T + M @ U_dot.T) + C_l @ (J_L_dot - J_lL_dot @ o.solve(J_lL, J_L))  # eq. 17 (last factor J_L)
    ql_dot = o.solve(J_lL, J_L @ qf_dot)  # eq. 10
    return Chain(U=U, U_dot=U_dot, qd=qd, ql_dot=ql_dot, M_bar=M_bar, H_bar=H_bar, C_l=C_l, M=M)


def forward_dynamics(o: Ops, c: Chain, qf_dot, tau):
    """Eq. 17/27 solved for ``qf_ddot``, driven by the nine inputs through ``U tau``."""
    return o.solve(c.M_bar, c.U @ tau - c.H_bar @ qf_dot)  # eq. 17


def task_space(o: Ops, prim: Prim, c: Chain, q):
    """Eq. 29-31: ``J_0``, ``J_0_dot``, ``M_bar_X = M_bar J_0^-1`` and
    ``H_bar_X = H_bar J_0^-1 - M_bar J_0^-1 J_0_dot J_0^-1``."""
    J_0, J_0_dot = prim("J_0", q), prim("J_0_dot", q, c.qd)
    M_bar_X = o.solve(J_0.T, c.M_bar.T).T  # eq. 31
    H_bar_X = o.solve(J_0.T, c.H_bar.T).T - M_bar_X @ o.solve(J_0.T, J_0_dot.T).T  # eq. 31
    return J_0, J_0_dot, M_bar_X, H_bar_X


def impact(o: Ops, prim: Prim, q, qd_pre, ql_dot_pre, mass_l):
    """Eq. 15, plastic capture: post-impact ``qf_dot`` from the pre-impact rates.

    ``qf_dot(+) = M_bar^-1 [U M qd(-) + U J^T (J_l^T)^+ M_l ql_dot(-)]``. The paper's
    ``R qf_dot(t0)`` is ``U M qd(t0)`` for a robot whose pre-impact rates do not satisfy
    eq. 14 (model.md); the two agree for a robot at rest.
    """
    G_L, G_R = prim("G_L", q), prim("G_R", q)
    U, _ = U_matrix(o, G_L, G_R)
    M, J, J_l, J_lL, J_L = (prim(n, q) for n in ("M", "J", "J_l", "J_lL", "J_L"))
    M_l = o.diag(mass_l)
    Jlt_pinv = o.solve(J_l.T @ J_l, J_l.T).T
    B = U @ J.T @ Jlt_pinv @ M_l
    L = U @ M @ U.T + B @ o.solve(J_lL, J_L)  # eq. 15
    return o.solve(L, U @ M @ qd_pre + B @ ql_dot_pre)  # eq. 15 (U M qd, model.md)


def distribution_matrix(o: Ops, G_L, G_R):
    """Eq. 26: ``Omega = [I_3  (G_R^-1 G_L)^T]`` so that ``Omega [tau_L; tau_R] = tau_bar_b``."""
    _, S = U_matrix(o, G_L, G_R)
    return o.hcat([o.eye(3), S.T])  # eq. 26
