"""Closed-chain composites (paper eq. 12-17, 29-31, 15), written once for two backends.

The same formulas run on CasADi SX (to generate C) and on NumPy (the lambdified
reference path of tests and benchmarks), through a tiny :class:`Ops` interface.
Every inverse is a solve through an orthogonal (Householder QR) or Cholesky
factorisation; nothing forms normal equations or an explicit inverse.

Two forms of the same physics live here:

- **Partition-free** (the plant, ``accel``, ``impact_full``): the admissible rates are
  ``qd = N z`` with ``N`` an orthonormal basis of the null space of the weld Jacobian
  ``A_w`` (Householder QR of ``A_w^T``), and the robot's acceleration solves the
  constrained equations of motion by the null-space method. It is regular wherever
  ``A_w`` has full row rank, whatever arm is straight.
- **Partitioned** (the paper's eq. 12-17, the controller): the welds solved for chosen
  dependent joint angles (a *partition*, given as a permutation of the joints, a runtime
  input), giving ``U``, ``M_bar``, ``H_bar``, ``J_0``. Regular where the dependent
  block ``A_d`` of ``A_w`` is; a partition is chosen where it is (see docs/model.md).

Both eliminate the target by the primary weld: its pose ``q_l(q)`` and Jacobian
``J_ql = J_lL^-1 J_p``, so that robot + target have the inertia ``M_t = M + J_ql^T M_l
J_ql``. Eq. 17's load term is the same thing: internal weld forces do no work on
admissible motions, so ``U J^T (J_l^T)^+ = U J_ql^T`` and ``C_l J_L = U J_ql^T M_l J_ql U^T``.

``prim(name, q, qd)`` returns the primitive ``name`` of :mod:`derive` at a state; ``p``
is bound inside it. ``st`` is the robot's :class:`~capture_ctrl_core.structure.Structure`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from capture_ctrl_core.structure import Structure

Prim = Callable[..., Any]


@dataclass(frozen=True)
class Ops:
    """Matrix operations of one backend."""

    zeros: Callable[[int, int], Any]
    eye: Callable[[int], Any]
    hcat: Callable[[list], Any]
    vcat: Callable[[list], Any]
    diag: Callable[[list], Any]
    const: Callable[[np.ndarray], Any]  # a numeric matrix in this backend
    qr: Callable[[Any], tuple[Any, Any]]  # A (m, k), m >= k -> Q (m, m) orthogonal, R (m, k): A = Q R
    solve_upper: Callable[[Any, Any], Any]  # U X = B, U square upper triangular
    solve_lower: Callable[[Any, Any], Any]  # L X = B, L square lower triangular
    cholesky: Callable[[Any], Any]  # S = L L^T, S symmetric positive definite


def numpy_ops() -> Ops:
    """The NumPy backend (LAPACK factorisations)."""
    from scipy.linalg import solve_triangular

    return Ops(
        zeros=lambda r, c: np.zeros((r, c)),
        eye=np.eye,
        hcat=np.hstack,
        vcat=np.vstack,
        diag=lambda v: np.diag(np.asarray(v, dtype=float)),
        const=lambda a: np.asarray(a, dtype=float),
        qr=lambda A: np.linalg.qr(A, mode="complete"),
        solve_upper=lambda U, B: solve_triangular(U, B, lower=False),
        solve_lower=lambda L, B: solve_triangular(L, B, lower=True),
        cholesky=np.linalg.cholesky,
    )


def _sx_qr(A):
    """Householder QR of an SX matrix, unrolled (the sign of each reflector follows its
    pivot, so no cancellation)."""
    import casadi as ca

    m, k = A.shape
    R, Q = ca.SX(A), ca.SX.eye(m)
    for j in range(min(k, m - 1)):
        x = R[j:, j]
        nx = ca.sqrt(ca.sumsqr(x))
        v = ca.vertcat(x[0] + ca.if_else(x[0] >= 0, 1, -1) * nx, x[1:])
        vv = ca.sumsqr(v)
        beta = ca.if_else(vv > 0, 2 / vv, 0)
        R[j:, j:] = R[j:, j:] - beta * v @ (v.T @ R[j:, j:])
        Q[:, j:] = Q[:, j:] - beta * (Q[:, j:] @ v) @ v.T
        for i in range(j + 1, m):
            R[i, j] = 0
    return Q, R


def _sx_solve_triangular(T, B, lower: bool):
    import casadi as ca

    k = T.shape[0]
    if k == 0:
        return ca.SX(0, B.shape[1])
    X = [None] * k
    for i in range(k) if lower else reversed(range(k)):
        acc = B[i, :]
        for m in range(i) if lower else range(i + 1, k):
            acc = acc - T[i, m] * X[m]
        X[i] = acc / T[i, i]
    return ca.vertcat(*X)


def _sx_cholesky(S):
    import casadi as ca

    k = S.shape[0]
    L = ca.SX.zeros(k, k)
    for j in range(k):
        L[j, j] = ca.sqrt(S[j, j] - sum((L[j, m] * L[j, m] for m in range(j)), 0))
        for i in range(j + 1, k):
            L[i, j] = (S[i, j] - sum((L[i, m] * L[j, m] for m in range(j)), 0)) / L[j, j]
    return L


def casadi_ops() -> Ops:
    """The CasADi SX backend (factorisations unrolled into the expression graph)."""
    import casadi as ca

    return Ops(
        zeros=ca.SX.zeros,
        eye=ca.SX.eye,
        hcat=lambda xs: ca.horzcat(*xs),
        vcat=lambda xs: ca.vertcat(*xs),
        diag=lambda v: ca.diag(ca.vertcat(*v)),
        const=lambda a: ca.SX(ca.DM(np.asarray(a, dtype=float))),
        qr=_sx_qr,
        solve_upper=lambda U, B: _sx_solve_triangular(U, B, lower=False),
        solve_lower=lambda L, B: _sx_solve_triangular(L, B, lower=True),
        cholesky=_sx_cholesky,
    )


# --- factorisations ----------------------------------------------------------------------


def qr_solver(o: Ops, A) -> Callable[[Any], Any]:
    """``B -> A^-1 B`` for a square A, through one Householder QR of A."""
    Q, R = o.qr(A)
    return lambda B: o.solve_upper(R, Q.T @ B)


def spd_solver(o: Ops, S) -> Callable[[Any], Any]:
    """``B -> S^-1 B`` for a symmetric positive definite S, through one Cholesky factor."""
    L = o.cholesky(S)
    return lambda B: o.solve_upper(L.T, o.solve_lower(L, B))


def _blockdiag_base(o: Ops, B, identity: bool = True):
    """``[[I_3 (or 0), 0], [0, B]]``: the base coordinates never enter a weld equation."""
    r, c = B.shape
    top = o.hcat([o.eye(3) if identity else o.zeros(3, 3), o.zeros(3, c)])
    return o.vcat([top, o.hcat([o.zeros(r, 3), B])])


@dataclass(frozen=True)
class WeldBasis:
    """The weld Jacobian ``A_w`` (c, n - 3) factored: ``A_w^T = Q1 R1``, and ``N`` (n, n_f)
    an orthonormal basis of the admissible rates (``A_w qd[3:] = 0``)."""

    Q1: Any  # (n - 3, c)
    R1: Any  # (c, c) upper triangular; cond(R1) = cond(A_w)
    N: Any  # (n, n_f)

    def min_norm(self, o: Ops, b):
        """The least-norm joint rates x (n - 3) with ``A_w x = b``: ``Q1 R1^-T b``."""
        return self.Q1 @ o.solve_lower(self.R1.T, b)


def weld_basis(o: Ops, st: Structure, prim: Prim, q) -> WeldBasis:
    """Householder QR of ``A_w^T`` at ``q`` (``N`` the identity when only one arm grips)."""
    c = st.n_constraints
    if c == 0:
        return WeldBasis(None, None, o.eye(st.n))
    Q, R = o.qr(prim("A_w", q).T)
    return WeldBasis(Q[:, :c], R[:c, :], _blockdiag_base(o, Q[:, c:]))


def closed_inertia(o: Ops, prim: Prim, q, mass_l):
    """``M_t = M + J_ql^T M_l J_ql`` (n, n): robot + welded target (eq. 17's ``M_bar`` is
    ``U M_t U^T``)."""
    J_ql = prim("J_ql", q)
    return prim("M", q) + J_ql.T @ o.diag(mass_l) @ J_ql


def closed_coriolis(o: Ops, prim: Prim, q, qd, mass_l):
    """``H_t`` (n, n) with ``H_t qd`` the velocity terms of robot + welded target:
    ``H + J_ql^T M_l J_ql_dot``."""
    return prim("H", q, qd) + prim("J_ql", q).T @ o.diag(mass_l) @ prim("J_ql_dot", q, qd)


# --- partition-free: the plant -----------------------------------------------------------


def accel_free(o: Ops, st: Structure, prim: Prim, q, qd, tau, mass_l):
    """The robot's acceleration (n, 1) with the target welded, by the null-space method.

    ``qdd = a_p + N z``: ``a_p`` the least-norm joint acceleration meeting the weld's
    drift ``A_w qdd[3:] = -A_w_dot qd[3:]``, and ``(N^T M_t N) z = N^T (tau - H_t qd -
    M_t a_p)``. The same as the KKT system ``[M_t A^T; A 0]``, factored by QR and
    Cholesky instead of eliminating a fixed set of coordinates.
    """
    W = weld_basis(o, st, prim, q)
    M_t = closed_inertia(o, prim, q, mass_l)
    rhs = tau - closed_coriolis(o, prim, q, qd, mass_l) @ qd
    if st.n_constraints:
        a_p = o.vcat([o.zeros(3, 1), -W.min_norm(o, prim("A_w_dot", q, qd) @ qd[3:, :])])
        rhs = rhs - M_t @ a_p
    else:
        a_p = o.zeros(st.n, 1)
    return a_p + W.N @ spd_solver(o, W.N.T @ M_t @ W.N)(W.N.T @ rhs)


def impact_free(o: Ops, st: Structure, prim: Prim, q, qd_pre, ql_dot_pre, mass_l):
    """Eq. 15, plastic capture, without a partition: the admissible rates ``qd(+) = N z``
    whose momentum equals the pre-impact momentum on every admissible motion,
    ``N^T M_t N z = N^T (M qd(-) + J_ql^T M_l ql_dot(-))``. Returns ``(qd(+), ql_dot(+))``.
    """
    W = weld_basis(o, st, prim, q)
    J_ql = prim("J_ql", q)
    M_t = closed_inertia(o, prim, q, mass_l)
    momentum = prim("M", q) @ qd_pre + J_ql.T @ (o.diag(mass_l) @ ql_dot_pre)
    qd = W.N @ spd_solver(o, W.N.T @ M_t @ W.N)(W.N.T @ momentum)
    return qd, J_ql @ qd


def project_rates(o: Ops, st: Structure, prim: Prim, q, qd, mass_l):
    """The admissible rates nearest to ``qd`` in the kinetic metric (an internal impulse:
    momenta are kept): ``N (N^T M_t N)^-1 N^T M_t qd``."""
    if not st.n_constraints:
        return qd
    W = weld_basis(o, st, prim, q)
    M_t = closed_inertia(o, prim, q, mass_l)
    return W.N @ spd_solver(o, W.N.T @ M_t @ W.N)(W.N.T @ (M_t @ qd))


def project_pose(o: Ops, st: Structure, prim: Prim, q, iterations: int, refactor: bool = False):
    """Gauss-Newton with least-norm joint steps on the other arms' welds. For drift control
    after a step (residuals at rounding level) one factorisation serves every iteration;
    ``refactor`` factors at each iterate (quadratic convergence from farther away)."""
    if not st.n_constraints:
        return q
    W = weld_basis(o, st, prim, q)
    for k in range(iterations):
        if refactor and k:
            W = weld_basis(o, st, prim, q)
        q = q - o.vcat([o.zeros(3, 1), W.min_norm(o, prim("weld_sec", q))])
    return q


# --- partitioned: the paper's eq. 12-17 ----------------------------------------------------


@dataclass(frozen=True)
class Chain:
    """Closed-chain quantities at one state ``(q, qf_dot)`` in one partition."""

    U: Any  # (n_f, n) eq. 12
    U_dot: Any  # (n_f, n)
    qd: Any  # (n, 1) all robot rates, eq. 14
    ql_dot: Any  # (3, 1) load rates, eq. 10
    M_bar: Any  # (n_f, n_f) eq. 17
    H_bar: Any  # (n_f, n_f) eq. 17, last factor J_L (model.md)
    J_L: Any  # (3, n_f) primary hand Jacobian in q_f (eq. 10)
    A_d: Any  # (c, c) the weld Jacobian's dependent block (G_R for the paper), or None


def chain(o: Ops, st: Structure, prim: Prim, q, qf_dot, mass_l, partition) -> Chain:
    """Evaluate eq. 12-17 at ``(q, qf_dot)`` with the dependent joints of ``partition``.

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
        Independent rates: the base's, then the independent joints' in q order.
    mass_l : sequence of 3
        ``(m_l, m_l, I_l)``, the load's inertia matrix ``M_l`` (eq. 3).
    partition : (n - 3, n - 3)
        Permutation of the joints (:meth:`Structure.partition`): ``n_f - 3`` rows selecting
        the independent joints ``F``, then ``c`` rows selecting the dependent ones ``D``.

    Notes
    -----
    With ``A_d = A_w D^T`` and ``A_f = A_w F^T``: ``U^T = diag(I_3, F^T - D^T A_d^-1 A_f)``
    (eq. 12-13; the paper's ``G_R^-1 G_L``) and ``U_dot^T = -diag(0, D^T A_d^-1 A_w_dot
    U_j^T)`` (the dependent rates follow from the independent ones). Eq. 17 becomes
    ``M_bar = U M_t U^T`` and ``H_bar = U (H_t U^T + M_t U_dot^T)``, equal to the printed
    form with ``C_l = U J^T (J_l^T)^+ M_l J_lL^-1`` (model.md).
    """
    c, nj = st.n_constraints, st.n - 3
    if c:
        A = prim("A_w", q)
        F, D = partition[: nj - c, :], partition[nj - c :, :]
        A_d = A @ D.T
        inv_A_d = qr_solver(o, A_d)
        U_j_T = F.T - D.T @ inv_A_d(A @ F.T)
        Ut = _blockdiag_base(o, U_j_T)
        qd = Ut @ qf_dot  # eq. 14
        Ut_dot = _blockdiag_base(o, -D.T @ inv_A_d(prim("A_w_dot", q, qd) @ U_j_T), identity=False)
    else:
        A_d, Ut, Ut_dot = None, o.eye(st.n), o.zeros(st.n, st.n)
        qd = qf_dot
    M_t = closed_inertia(o, prim, q, mass_l)
    M_bar = Ut.T @ M_t @ Ut  # eq. 17
    H_bar = Ut.T @ (closed_coriolis(o, prim, q, qd, mass_l) @ Ut + M_t @ Ut_dot)  # eq. 17
    return Chain(U=Ut.T, U_dot=Ut_dot.T, qd=qd, ql_dot=prim("J_ql", q) @ qd, M_bar=M_bar, H_bar=H_bar,
                 J_L=prim("J_p", q) @ Ut, A_d=A_d)  # fmt: skip


def forward_dynamics(o: Ops, c: Chain, qf_dot, tau):
    """Eq. 17/27 solved for ``qf_ddot``, driven by the n inputs through ``U tau``."""
    return spd_solver(o, c.M_bar)(c.U @ tau - c.H_bar @ qf_dot)  # eq. 17


def output_jacobian(o: Ops, prim: Prim, c: Chain, q):
    """Eq. 29: ``J_0`` (6, n_f) with ``X_dot = J_0 qf_dot``, and its rate."""
    J_X = prim("J_X", q)
    return J_X @ c.U.T, prim("J_X_dot", q, c.qd) @ c.U.T + J_X @ c.U_dot.T


def task_space(o: Ops, prim: Prim, c: Chain, q):
    """Eq. 29-31 for a square J_0: ``J_0``, ``J_0_dot``, ``M_bar_X = M_bar J_0^-1`` and
    ``H_bar_X = H_bar J_0^-1 - M_bar J_0^-1 J_0_dot J_0^-1``."""
    J_0, J_0_dot = output_jacobian(o, prim, c, q)
    right_inv = qr_solver(o, J_0.T)  # A J_0^-1 = (J_0^-T A^T)^T
    M_bar_X = right_inv(c.M_bar.T).T  # eq. 31
    H_bar_X = right_inv(c.H_bar.T).T - M_bar_X @ right_inv(J_0_dot.T).T  # eq. 31
    return J_0, J_0_dot, M_bar_X, H_bar_X


def distribution_matrix(c: Chain):
    """Eq. 26: ``Omega`` (n_f - 3, n - 3), the joint block of U, so that
    ``Omega tau_joints = tau_bar_b``; for the paper ``[I_3  (G_R^-1 G_L)^T]``."""
    return c.U[3:, 3:]  # eq. 26
