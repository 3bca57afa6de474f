"""Closed-chain composites (paper eq. 12-17, 29-31, 15), written once for two backends.

The same formulas run on CasADi SX (to generate C) and on NumPy (the lambdified
reference path of tests and benchmarks), through a tiny :class:`Ops` interface. The
small inverses (``G_d^-1``, ``J_lL^-1``, ``J_0^-1``, ``(J_l^T)^+``) stay linear solves.

``prim(name, q, qd)`` returns the primitive ``name`` of :mod:`derive` at a state; ``p``
is bound inside it. ``st`` is the robot's :class:`~capture_ctrl_codegen.structure.Structure`;
``f`` and ``d`` below are its independent and dependent coordinates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .structure import Structure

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
    cols: Callable[[Any, list], Any]  # the columns ``idx`` of a matrix
    rows: Callable[[Any, list], Any]  # the rows ``idx`` of a matrix


def numpy_ops() -> Ops:
    """The NumPy backend."""
    import numpy as np

    return Ops(
        solve=np.linalg.solve,
        zeros=lambda r, c: np.zeros((r, c)),
        eye=np.eye,
        hcat=np.hstack,
        vcat=np.vstack,
        diag=lambda v: np.diag(np.asarray(v, dtype=float)),
        cols=lambda A, idx: A[:, list(idx)],
        rows=lambda A, idx: A[list(idx), :],
    )


def casadi_ops() -> Ops:
    """The CasADi SX backend."""
    import casadi as ca

    return Ops(
        solve=ca.solve,
        zeros=ca.SX.zeros,
        eye=ca.SX.eye,
        hcat=lambda xs: ca.horzcat(*xs),
        vcat=lambda xs: ca.vertcat(*xs),
        diag=lambda v: ca.diag(ca.vertcat(*v)),
        cols=lambda A, idx: A[:, list(idx)],
        rows=lambda A, idx: A[list(idx), :],
    )


@dataclass(frozen=True)
class Chain:
    """Closed-chain quantities at one state ``(q, qf_dot)``."""

    U: Any  # (n_f, n) eq. 12
    U_dot: Any  # (n_f, n)
    qd: Any  # (n, 1) all robot rates, eq. 14
    ql_dot: Any  # (3, 1) load rates, eq. 10
    M_bar: Any  # (n_f, n_f) eq. 17
    H_bar: Any  # (n_f, n_f) eq. 17, last factor J_L (model.md)
    C_l: Any  # (n_f, 3) U J^T (J_l^T)^+ M_l J_lL^-1, the load's share
    J_L: Any  # (3, n_f) primary hand Jacobian in q_f (eq. 10)
    M: Any  # (n, n)


def _assemble_Ut(o: Ops, st: Structure, S, identity: bool = True):
    """``U^T`` (n, n_f): identity rows (zero rows if not ``identity``) at the independent
    coordinates, the rows of ``[0_base, S]`` at the dependent ones (eq. 12-13 for any
    partition)."""
    dep, nf = st.dependent, st.n_f
    S_full = o.hcat([o.zeros(len(dep), 3), S])  # the base never enters a weld equation
    eye = o.eye(nf) if identity else o.zeros(nf, nf)
    rows = []
    for i in range(st.n):
        rows.append(o.rows(eye, [st.independent.index(i)]) if i in st.independent else o.rows(S_full, [dep.index(i)]))
    return o.vcat(rows)


def U_matrix(o: Ops, st: Structure, G_f, G_d):
    """Eq. 12-13: ``U`` (n_f, n) with ``qd = U^T qf_dot``, and ``S = G_d^-1 G_f`` (c, n_f - 3)."""
    if not st.dependent:
        return o.eye(st.n), None
    S = o.solve(G_d, G_f)
    if st.dependent == tuple(range(st.n_f, st.n)):  # the paper's layout: U = [I  U_1^T], U_1 = [O  S]
        U1 = o.hcat([o.zeros(len(st.dependent), 3), S])  # eq. 13
        return o.hcat([o.eye(st.n_f), U1.T]), S
    return _assemble_Ut(o, st, S).T, S


def _in_qf(o: Ops, st: Structure, A, A_dot, Ut, Ut_dot):
    """A Jacobian in q (rows, n) and its rate, taken to q_f: ``A U^T`` and its derivative."""
    if not st.primary_has_dependent:  # A has no column at a dependent coordinate
        return o.cols(A, st.independent), o.cols(A_dot, st.independent)
    return A @ Ut, A_dot @ Ut + A @ Ut_dot


def chain(o: Ops, st: Structure, prim: Prim, q, qf_dot, mass_l) -> Chain:
    """Evaluate eq. 12-17 at ``(q, qf_dot)``.

    Parameters
    ----------
    o : Ops
        Backend.
    st : Structure
        The robot's structure.
    prim : callable
        ``prim(name, q, qd)`` evaluating a primitive of :mod:`derive`.
    q : (n, 1)
        Robot coordinates on the weld manifold.
    qf_dot : (n_f, 1)
        Independent rates.
    mass_l : sequence of 3
        ``(m_l, m_l, I_l)``, the load's inertia matrix ``M_l`` (eq. 3).
    """
    G_f, G_d = (prim("G_f", q), prim("G_d", q)) if st.dependent else (None, None)
    U, S = U_matrix(o, st, G_f, G_d)
    qd = U.T @ qf_dot  # eq. 14
    if st.dependent:
        # d/dt (G_d^-1 G_f) = G_d^-1 (G_f_dot - G_d_dot G_d^-1 G_f), with the true dependent rates.
        S_dot = o.solve(G_d, prim("G_f_dot", q, qd) - prim("G_d_dot", q, qd) @ S)
        if st.dependent == tuple(range(st.n_f, st.n)):
            U_dot = o.hcat([o.zeros(st.n_f, st.n_f), o.vcat([o.zeros(3, len(st.dependent)), S_dot.T])])
        else:
            U_dot = _assemble_Ut(o, st, S_dot, identity=False).T
    else:
        U_dot = o.zeros(st.n, st.n)
    M, H, J = prim("M", q), prim("H", q, qd), prim("J", q)
    J_l, J_lL = prim("J_l", q), prim("J_lL", q)
    J_L, J_L_dot = _in_qf(o, st, prim("J_p", q), prim("J_p_dot", q, qd), U.T, U_dot.T)
    M_l = o.diag(mass_l)
    # (J_l^T)^+ = J_l (J_l^T J_l)^-1, since J_l^T (3 x 3g) has full row rank (eq. 6).
    Jlt_pinv = o.solve(J_l.T @ J_l, J_l.T).T
    C_l = U @ J.T @ Jlt_pinv @ M_l @ o.solve(J_lL, o.eye(3))  # eq. 17, load term
    M_bar = U @ M @ U.T + C_l @ J_L  # eq. 17
    J_lL_dot = prim("J_lL_dot", q, qd)
    H_bar = U @ (H @ U.T + M @ U_dot.T) + C_l @ (J_L_dot - J_lL_dot @ o.solve(J_lL, J_L))  # eq. 17 (last factor J_L)
    ql_dot = o.solve(J_lL, J_L @ qf_dot)  # eq. 10
    return Chain(U=U, U_dot=U_dot, qd=qd, ql_dot=ql_dot, M_bar=M_bar, H_bar=H_bar, C_l=C_l, J_L=J_L, M=M)


def forward_dynamics(o: Ops, c: Chain, qf_dot, tau):
    """Eq. 17/27 solved for ``qf_ddot``, driven by the n inputs through ``U tau``."""
    return o.solve(c.M_bar, c.U @ tau - c.H_bar @ qf_dot)  # eq. 17


def accel(o: Ops, c: Chain, qf_dot, qf_ddot):
    """All robot accelerations from the independent ones (eq. 16): ``U^T qf_ddot + U_dot^T qf_dot``."""
    return c.U.T @ qf_ddot + c.U_dot.T @ qf_dot  # eq. 16


def output_jacobian(o: Ops, st: Structure, prim: Prim, c: Chain, q):
    """Eq. 29: ``J_0`` (6, n_f) with ``X_dot = J_0 qf_dot``, and its rate."""
    return _in_qf(o, st, prim("J_X", q), prim("J_X_dot", q, c.qd), c.U.T, c.U_dot.T)


def task_space(o: Ops, st: Structure, prim: Prim, c: Chain, q):
    """Eq. 29-31 for a square J_0: ``J_0``, ``J_0_dot``, ``M_bar_X = M_bar J_0^-1`` and
    ``H_bar_X = H_bar J_0^-1 - M_bar J_0^-1 J_0_dot J_0^-1``."""
    J_0, J_0_dot = output_jacobian(o, st, prim, c, q)
    M_bar_X = o.solve(J_0.T, c.M_bar.T).T  # eq. 31
    H_bar_X = o.solve(J_0.T, c.H_bar.T).T - M_bar_X @ o.solve(J_0.T, J_0_dot.T).T  # eq. 31
    return J_0, J_0_dot, M_bar_X, H_bar_X


def impact(o: Ops, st: Structure, prim: Prim, q, qd_pre, ql_dot_pre, mass_l):
    """Eq. 15, plastic capture: post-impact ``qf_dot`` from the pre-impact rates.

    ``qf_dot(+) = M_bar^-1 [U M qd(-) + U J^T (J_l^T)^+ M_l ql_dot(-)]``. The paper's
    ``R qf_dot(t0)`` is ``U M qd(t0)`` for a robot whose pre-impact rates do not satisfy
    eq. 14 (model.md); the two agree for a robot at rest.
    """
    G_f, G_d = (prim("G_f", q), prim("G_d", q)) if st.dependent else (None, None)
    U, _ = U_matrix(o, st, G_f, G_d)
    M, J, J_l, J_lL = (prim(n, q) for n in ("M", "J", "J_l", "J_lL"))
    J_p = prim("J_p", q)
    J_L = o.cols(J_p, st.independent) if not st.primary_has_dependent else J_p @ U.T
    M_l = o.diag(mass_l)
    Jlt_pinv = o.solve(J_l.T @ J_l, J_l.T).T
    B = U @ J.T @ Jlt_pinv @ M_l
    L = U @ M @ U.T + B @ o.solve(J_lL, J_L)  # eq. 15
    return o.solve(L, U @ M @ qd_pre + B @ ql_dot_pre)  # eq. 15 (U M qd, model.md)


def distribution_matrix(o: Ops, st: Structure, U):
    """Eq. 26: ``Omega`` (n_f - 3, n - 3), the joint block of U, so that
    ``Omega tau_joints = tau_bar_b``; for the paper ``[I_3  (G_R^-1 G_L)^T]``."""
    return U[3:, 3:]  # eq. 26
