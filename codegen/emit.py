"""SymPy primitives -> CasADi SX functions -> C source.

Every function takes the physical parameters ``p`` as its last input, so one compiled
library serves every parameter set. Outputs are dense and column-major (CasADi's layout).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import casadi as ca
import sympy as sp

from capture_ctrl_core.errors import CodegenError
from capture_ctrl_core.layout import N_TASK, law_settings_layout
from capture_ctrl_core.structure import PAPER

from . import composites as cx
from .derive import Primitives, derive
from .integrators import plant_steps

NEWTON_ITERATIONS = 2  # weld projection after a step: residuals start at rounding level


def sympy_to_sx(matrix: sp.Matrix, env: dict[sp.Symbol, ca.SX], memo: dict) -> ca.SX:
    """Convert a SymPy matrix to CasADi SX, sharing every repeated subexpression."""

    def conv(e):
        hit = memo.get(e)
        if hit is not None:
            return hit
        if e.is_Symbol:
            out = env[e]
        elif e.is_Number:
            out = ca.SX(float(e))
        elif e.is_Add:
            args = [conv(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = out + a
        elif e.is_Mul:
            args = [conv(a) for a in e.args]
            out = args[0]
            for a in args[1:]:
                out = out * a
        elif e.is_Pow:
            base, exp = e.args
            b = conv(base)
            if exp == 2:
                out = b * b
            elif exp == -1:
                out = 1 / b
            elif exp.is_Integer:
                out = ca.constpow(b, int(exp))
            else:
                out = ca.power(b, conv(exp))
        elif isinstance(e, sp.sin):
            out = ca.sin(conv(e.args[0]))
        elif isinstance(e, sp.cos):
            out = ca.cos(conv(e.args[0]))
        elif isinstance(e, sp.atan2):
            out = ca.atan2(conv(e.args[0]), conv(e.args[1]))
        else:
            raise CodegenError(f"no CasADi translation for SymPy node {type(e).__name__}: {e}")
        memo[e] = out
        return out

    out = ca.SX(*matrix.shape)
    for i in range(matrix.rows):
        for j in range(matrix.cols):
            out[i, j] = conv(matrix[i, j])
    return out


@dataclass(frozen=True)
class Spec:
    """One generated function: its C name, and the names and shapes of its ports."""

    name: str
    inputs: tuple[tuple[str, tuple[int, int]], ...]
    outputs: tuple[tuple[str, tuple[int, int]], ...]

    def as_dict(self) -> dict:
        return {
            "inputs": [[n, list(s)] for n, s in self.inputs],
            "outputs": [[n, list(s)] for n, s in self.outputs],
        }


class _Builder:
    """Symbolic inputs and primitive evaluation at arbitrary SX states."""

    def __init__(self, prims: Primitives):
        self.prims = prims
        st = self.st = prims.structure
        n, nf = st.n, st.n_f
        self.q = ca.SX.sym("q", n)
        self.qd = ca.SX.sym("qd", n)
        self.ql = ca.SX.sym("ql", 3)
        self.qfd = ca.SX.sym("qfd", nf)
        self.tau = ca.SX.sym("tau", n)
        self.p = ca.SX.sym("p", len(st.param_names()))
        self.d = ca.SX.sym("d", st.n_dist)
        self.qd_pre = ca.SX.sym("qd_pre", n)
        self.qld_pre = ca.SX.sym("ql_dot_pre", 3)
        self.partition = ca.SX.sym("partition", n - 3, n - 3)
        # Primitives as SX functions of (q, qd, ql, p), so they can be called at any state.
        env = {}
        for s_sym, s_sx in [(prims.q, self.q), (prims.qd, self.qd), (prims.ql, self.ql), (prims.p, self.p)]:
            env.update({a: s_sx[i] for i, a in enumerate(s_sym)})
        memo: dict = {}
        self.fun = {
            name: ca.Function(name, [self.q, self.qd, self.ql, self.p], [sympy_to_sx(m, env, memo)])
            for name, m in prims.expr.items()
        }
        self.o = cx.casadi_ops()
        self.default_partition = self.o.const(st.partition())

    def prim(self, name, q, qd=None, ql=None):
        zn, z3 = ca.SX.zeros(self.st.n), ca.SX.zeros(3)
        return self.fun[name](q, zn if qd is None else qd, z3 if ql is None else ql, self.p)

    @property
    def mass_l(self):
        names = self.st.param_names()
        i_m, i_I = names.index("target.mass"), names.index("target.inertia")
        return [self.p[i_m], self.p[i_m], self.p[i_I]]

    def chain(self, q, qfd, partition=None) -> cx.Chain:
        """Eq. 12-17 in ``partition`` (default: the structure's, :attr:`Structure.dependent`)."""
        part = self.default_partition if partition is None else partition
        return cx.chain(self.o, self.st, self.prim, q, qfd, self.mass_l, part)

    def invariants(self, q, qd, v_l):
        """Kinetic energy, linear momentum (x, y) and angular momentum about the origin of
        robot (rates ``qd``) and load (rates ``v_l``, at its implied pose)."""
        m_l, I_l = self.mass_l[0], self.mass_l[2]
        q_l = self.prim("q_l", q)
        T = self.prim("T", q, qd) + (m_l * (v_l[0] ** 2 + v_l[1] ** 2) + I_l * v_l[2] ** 2) / 2
        mom = self.prim("momentum", q, qd)
        L_l = m_l * (q_l[0] * v_l[1] - q_l[1] * v_l[0]) + I_l * v_l[2]
        return ca.vertcat(T, mom[0] + m_l * v_l[0], mom[1] + m_l * v_l[1], mom[2] + L_l)

    def disturbance(self, qd, d):
        """Plant-only generalized forces (n,): a constant base thruster bias and smoothed
        viscous + Coulomb friction ``-b w - F_c tanh(w / v_s)`` at the joint rates w."""
        nj = self.st.n - 3
        w = qd[3:]
        friction = -d[3 : 3 + nj] * w - d[3 + nj : 3 + 2 * nj] * ca.tanh(w / d[3 + 2 * nj])
        return ca.vertcat(d[:3], friction)

    def accel(self, q, qd, tau):
        return cx.accel_free(self.o, self.st, self.prim, q, qd, tau, self.mass_l)

    def project(self, q, qd):
        """Both welds closed again after a step: the pose (Gauss-Newton), then the rates
        (kinetic-metric projection at the new pose)."""
        q = cx.project_pose(self.o, self.st, self.prim, q, NEWTON_ITERATIONS)
        return q, cx.project_rates(self.o, self.st, self.prim, q, qd, self.mass_l)


def plant_step(b: _Builder, prefix: str) -> list[ca.Function]:
    """The plant's right-hand side (SX) and its steps (:func:`~capture_ctrl_codegen.
    integrators.plant_steps`: RK4, the error-controlled pair and its dense output) + weld
    projection (MX), which call it once per stage, so the dynamics are compiled once, not
    inlined per stage.

    The state is ``x = [q; qd]`` (2n) in all robot coordinates: no coordinate is singled
    out as dependent, so the step is regular wherever the weld Jacobian has full rank.
    """
    n = b.st.n
    q, qd, tau, p, d = b.q, b.qd, b.tau, b.p, b.d
    qdd = b.accel(q, qd, tau + b.disturbance(qd, d))
    rhs = ca.Function(prefix + "rhs", [q, qd, tau, p, d], ca.cse([ca.vertcat(qd, qdd)]),
                      ["q", "qd", "tau", "p", "d"], ["x_dot"])  # fmt: skip
    q_p, qd_p = b.project(q, qd)
    proj = ca.Function(prefix + "project_state", [q, qd, p], ca.cse([ca.vertcat(q_p, qd_p)]),
                       ["q", "qd", "p"], ["x"])  # fmt: skip
    x, T, P = ca.MX.sym("x", 2 * n), ca.MX.sym("tau", n), ca.MX.sym("p", p.numel())
    h, D = ca.MX.sym("h"), ca.MX.sym("d", d.numel())

    def f(y):
        return rhs(y[:n], y[n:], T, P, D)

    def project(y):
        return proj(y[:n], y[n:], P)

    return [rhs, *plant_steps(prefix, f, project, [x, T, P, h, D], ["x", "tau", "p", "h", "d"])]


def _abs_det(A):
    """``|det A|``: the cofactor expansion up to 6 x 6, beyond it the product of the
    diagonal of the Cholesky factor of ``A A^T`` (O(n^3) instead of O(n!); NaN when
    ``A A^T`` is not numerically positive definite, i.e. A is singular)."""
    n = A.shape[0]
    if n <= 6:
        return ca.fabs(ca.det(A))
    S = A @ A.T
    L = [[None] * n for _ in range(n)]
    out = 1
    for j in range(n):
        d = ca.sqrt(S[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), 0))
        L[j][j] = d
        out = out * d
        for i in range(j + 1, n):
            L[i][j] = (S[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), 0)) / d
    return out


def _condition_bound(A):
    """Cheap upper bound of the 2-norm condition number of a square A.

    With row norms r_i and the Hadamard ratio ``h = |det A| / prod r_i``, the row-scaled
    matrix has condition number below ``2 / h`` (Guggenheimer, Edelman & Johnson 1995),
    so ``cond(A) <= 2 (max r_i / min r_i) / h``. Infinite (or NaN) for a singular A.
    """
    norms = [ca.norm_2(A[i, :]) for i in range(A.shape[0])]
    prod, hi, lo = norms[0], norms[0], norms[0]
    for n in norms[1:]:
        prod, hi, lo = prod * n, ca.fmax(hi, n), ca.fmin(lo, n)
    return 2 * hi * prod / (lo * _abs_det(A))


def _triangular_condition_bound(o, R):
    """``||R||_F ||R^-1||_F >= cond_2(R)`` for a square triangular R (upper), over by at
    most its size; infinite or NaN for a singular R."""
    R_inv = o.solve_upper(R, o.eye(R.shape[0]))
    return ca.norm_fro(R) * ca.norm_fro(R_inv)


def _spd_condition_bound(o, S):
    """``||S||_F ||L^-1||_F^2 >= cond_2(S)`` for a symmetric positive definite S = L L^T,
    over by at most n^1.5 (the Hadamard bound is over by orders of magnitude where the
    diagonal spans decades); NaN when the Cholesky factorisation fails (not definite)."""
    L = o.cholesky(S)
    L_inv = o.solve_lower(L, o.eye(S.shape[0]))
    return ca.norm_fro(S) * ca.sumsqr(L_inv)


def guard_names(st) -> list[str]:
    """Matrices whose condition bounds the controller's ``ctrl_model`` and ``guards``
    return, in order: the partition's dependent block (``G_R``, the paper's name, or
    ``A_d``), ``J_0`` and ``M_bar``."""
    names = (["G_R"] if st == PAPER else ["A_d"]) if st.n_constraints else []
    return names + (["J_0"] if st.n_f >= N_TASK else []) + ["M_bar"]


def chain_guard_names(st) -> list[str]:
    """Matrices whose condition bounds ``chain_guards`` returns: the weld Jacobian
    ``A_w`` and the projected mass matrix ``M_N = N^T M_t N`` (partition-free)."""
    return (["A_w"] if st.n_constraints else []) + ["M_N"]


#: Degrees of freedom of the task X (eq. 28): base pose and target pose.


def build_functions(prims: Primitives | None = None, prefix: str = "") -> list[ca.Function]:
    """All CasADi functions of the library, inputs and outputs named, C names ``prefix + name``."""
    b = _Builder(prims or derive())
    st = b.st
    nf, c_n = st.n_f, st.n_constraints
    q, qd, qfd, p, o = b.q, b.qd, b.qfd, b.p, b.o
    funcs: list[ca.Function] = []

    def add(name, ins, outs):
        in_names = [n_ for n_, _ in ins]
        out_names = [n_ for n_, _ in outs]
        out_sx = [ca.densify(e) for _, e in outs]
        outs_cse = ca.cse(out_sx)
        funcs.append(ca.Function(prefix + name, [s for _, s in ins], outs_cse, in_names, out_names))

    # Primitives.
    for name in ("M", "J", "J_l", "J_lL", "q_l", "J_ql", "X", "J_X", "points"):
        add(name, [("q", q), ("p", p)], [(name, b.prim(name, q))])
    if c_n:
        A_w = b.prim("A_w", q)
        part = st.partition()
        add("A_w", [("q", q), ("p", p)], [("A_w", A_w)])
        add("G_f", [("q", q), ("p", p)], [("G_f", -A_w @ o.const(part[: st.n - 3 - c_n]).T)])  # eq. 11, G_L
        add("G_d", [("q", q), ("p", p)], [("G_d", A_w @ o.const(part[st.n - 3 - c_n :]).T)])  # eq. 11, G_R
    add("H", [("q", q), ("qd", qd), ("p", p)], [("H", b.prim("H", q, qd))])
    add("weld", [("q", q), ("ql", b.ql), ("p", p)], [("weld", b.prim("weld", q, ql=b.ql))])
    M_t = cx.closed_inertia(o, b.prim, q, b.mass_l)
    add("M_t", [("q", q), ("p", p)], [("M_t", M_t)])

    # Closed chain, partition-free: the plant, its conditioning, accel and the impact (eq. 15).
    funcs += plant_step(b, prefix)
    add("accel", [("q", q), ("qd", qd), ("tau", b.tau), ("p", p)], [("qdd", b.accel(q, qd, b.tau))])
    qd_post, ql_post = cx.impact_free(o, st, b.prim, q, b.qd_pre, b.qld_pre, b.mass_l)
    add("impact_full", [("q", q), ("qd_pre", b.qd_pre), ("ql_dot_pre", b.qld_pre), ("p", p)],
        [("qd_post", qd_post), ("ql_dot_post", ql_post)])  # fmt: skip
    independent = list(st.independent)
    add("impact", [("q", q), ("qd_pre", b.qd_pre), ("ql_dot_pre", b.qld_pre), ("p", p)],
        [("qfd", qd_post[independent])])  # fmt: skip
    q_proj = cx.project_pose(o, st, b.prim, q, 2 * NEWTON_ITERATIONS, refactor=True)
    add("project", [("q", q), ("p", p)], [("q_proj", q_proj)])
    W = cx.weld_basis(o, st, b.prim, q)
    M_N = W.N.T @ M_t @ W.N
    add("chain_guards", [("q", q), ("p", p)],
        [("guards", ca.vertcat(*([_triangular_condition_bound(o, W.R1)] if c_n else []),
                               _spd_condition_bound(o, M_N)))])  # fmt: skip
    add("null_basis", [("q", q), ("p", p)], [("N", W.N), ("M_N", M_N)])
    ql_dot = b.prim("J_ql", q) @ qd
    X = b.prim("X", q)
    weld = b.prim("weld", q, ql=b.prim("q_l", q))
    inv = b.invariants(q, qd, ql_dot)
    add("outputs", [("q", q), ("qd", qd), ("p", p)],
        [("X", X), ("X_dot", b.prim("J_X", q) @ qd), ("weld", weld), ("invariants", inv)])  # fmt: skip
    add("open_invariants", [("q", q), ("qd", qd), ("ql_dot", b.qld_pre), ("p", p)],
        [("invariants", b.invariants(q, qd, b.qld_pre))])  # fmt: skip
    add("disturbance", [("qd", qd), ("p", p), ("d", b.d)], [("tau_d", b.disturbance(qd, b.d))])
    add("id_regressor", [("q", q), ("qd", qd), ("p", p)], [("Y", b.prim("id_Y", q, qd)), ("b", b.prim("id_b", q, qd))])

    # Closed chain in the structure's partition (the paper's eq. 12-17 for its robot).
    c = b.chain(q, qfd)
    add("U", [("q", q), ("p", p)], [("U", c.U)])
    add("J_L", [("q", q), ("p", p)], [("J_L", c.J_L)])
    add("U_dot", [("q", q), ("qfd", qfd), ("p", p)], [("U_dot", c.U_dot)])
    add("M_bar", [("q", q), ("p", p)], [("M_bar", c.M_bar)])
    add("H_bar", [("q", q), ("qfd", qfd), ("p", p)], [("H_bar", c.H_bar)])
    add("qd_full", [("q", q), ("qfd", qfd), ("p", p)], [("qd", c.qd), ("ql_dot", c.ql_dot)])
    J_0, J_0_dot = cx.output_jacobian(o, b.prim, c, q)
    add("J_0", [("q", q), ("p", p)], [("J_0", J_0)])
    add("J_0_dot", [("q", q), ("qfd", qfd), ("p", p)], [("J_0_dot", J_0_dot)])
    add("Omega", [("q", q), ("p", p)], [("Omega", cx.distribution_matrix(c))])
    add("fdyn", [("q", q), ("qfd", qfd), ("tau", b.tau), ("p", p)], [("qfdd", cx.forward_dynamics(o, c, qfd, b.tau))])
    add("invariants", [("q", q), ("qfd", qfd), ("p", p)], [("invariants", b.invariants(q, c.qd, c.ql_dot))])

    # The controller's model in a partition given at run time (eq. 29-31, 25).
    cp = b.chain(q, qfd, b.partition)
    J_0, J_0_dot = cx.output_jacobian(o, b.prim, cp, q)
    X_dot = J_0 @ qfd  # eq. 29
    J0_sq = J_0 if nf == N_TASK else J_0 @ J_0.T  # cond(J_0 J_0^T) = cond(J_0)^2 when redundant
    bounds = [_condition_bound(cp.A_d)] if c_n else []
    if nf >= N_TASK:  # with fewer degrees of freedom X is not a coordinate of the chain
        bounds += [_condition_bound(J0_sq) if nf == N_TASK else ca.sqrt(_condition_bound(J0_sq))]
    bounds += [_spd_condition_bound(o, cp.M_bar)]
    guards = ca.vertcat(*bounds)
    ins = [("q", q), ("qfd", qfd), ("partition", b.partition), ("p", p)]
    add("guards", ins, [("guards", guards)])
    Omega = cx.distribution_matrix(cp)
    if nf == N_TASK:  # eq. 31 as printed
        _, _, M_bar_X, H_bar_X = cx.task_space(o, b.prim, cp, q)
        _, _, M_bar_X0, H_bar_X0 = cx.task_space(o, b.prim, c, q)
        add("M_bar_X", [("q", q), ("p", p)], [("M_bar_X", M_bar_X0)])
        add("H_bar_X", [("q", q), ("qfd", qfd), ("p", p)], [("H_bar_X", H_bar_X0)])
        add("ctrl_model", ins, [("X", X), ("X_dot", X_dot), ("M_bar_X", M_bar_X), ("H_bar_X", H_bar_X),
                                ("Omega", Omega), ("guards", guards)])  # fmt: skip
        add(*_control_law(st))
    elif nf > N_TASK:  # redundant: eq. 31 through the dynamically consistent inverse of J_0
        inv_M = cx.spd_solver(o, cp.M_bar)
        Minv_J0T = inv_M(J_0.T)
        Lam = cx.spd_solver(o, J_0 @ Minv_J0T)(o.eye(N_TASK))  # task inertia (J_0 M_bar^-1 J_0^T)^-1
        M_X = J_0.T @ Lam  # (n_f, 6); M_bar J_0^-1 when J_0 is square
        h_X = cp.H_bar @ qfd - M_X @ (J_0_dot @ qfd)  # H_bar_X X_dot when J_0 is square
        MXp = Minv_J0T.T  # J_0 M_bar^-1 (6, n_f), a left inverse of M_X
        Nt = cp.M_bar - J_0.T @ Lam @ J_0  # N^T M_bar, N = I - J_0^# J_0: moves nothing of X
        add("ctrl_model", ins, [("X", X), ("X_dot", X_dot), ("M_X", M_X), ("h_X", h_X), ("M_X_pinv", MXp),
                                ("N_M", Nt), ("Omega", Omega), ("guards", guards)])  # fmt: skip
        add(*_control_law_redundant(st))
    return funcs


def _control_law(st):
    """Eq. 34, 38, 40's factor, 25 and 47 as one function of the sampled quantities.

    ``tau_bar = M_hat (X_d_ddot + K_v e_dot + K_p e) + H_hat X_dot + W^T Phi + mu`` with
    ``M_hat = scale M_X``, ``H_hat = scale H_X``, ``mu = use_mu M_hat mu_gain y``; then
    ``tau_B = tau_bar_a``, ``tau_joints = E Omega^T (Omega E Omega^T)^-1 tau_bar_b``;
    and ``g = M_hat^-T B^T P y``, the factor of the adaptive law. Matrices come in
    column-major, gains in ``settings`` (:func:`layout.law_settings_layout`).
    """
    nj = st.n - 3
    layout, n_set = law_settings_layout(nj, redundant=False)
    sym, nx = ca.SX.sym, N_TASK
    M_v, H_v, O_v = sym("M_X", nx * nx), sym("H_X", nx * nx), sym("Omega", (nx - 3) * nj)
    X_dot, y, X_dd, w_phi, s_ = (
        sym("X_dot", nx),
        sym("y", 2 * nx),
        sym("X_d_ddot", nx),
        sym("w_phi", nx),
        sym("settings", n_set),
    )

    def part(name):
        off, size = layout[name]
        return s_[off : off + size]

    scale, use_mu = part("scale"), part("use_mu")
    M_hat, H_hat = scale * ca.reshape(M_v, nx, nx), scale * ca.reshape(H_v, nx, nx)
    Omega = ca.reshape(O_v, nx - 3, nj)
    e, e_dot = y[:nx], y[nx:]
    v = X_dd + part("K_v") * e_dot + part("K_p") * e
    u_model = M_hat @ v + H_hat @ X_dot  # eq. 34, model part
    u_mu = use_mu * (M_hat @ (ca.reshape(part("mu_gain"), nx, 2 * nx) @ y))  # eq. 38
    tau_bar = u_model + u_mu + w_phi  # eq. 34
    g = ca.solve(M_hat.T, ca.reshape(part("BtP"), nx, 2 * nx) @ y)  # eq. 40: M_X_hat^-T B^T P y
    EOt = ca.diag(part("E")) @ Omega.T  # eq. 47
    tau = ca.vertcat(tau_bar[:3], EOt @ ca.solve(Omega @ EOt, tau_bar[3:]))  # eq. 25 (base), eq. 47 (arms)
    ins = [("M_X", M_v), ("H_X", H_v), ("Omega", O_v), ("X_dot", X_dot), ("y", y), ("X_d_ddot", X_dd),
           ("w_phi", w_phi), ("settings", s_)]  # fmt: skip
    return "control_law", ins, [("tau", tau), ("u_model", u_model), ("u_mu", u_mu), ("g", g)]


def _control_law_redundant(st):
    """The law of :func:`_control_law` for ``n_f > 6`` degrees of freedom.

    ``tau_bar = M_hat (v + mu_gain y) + scale h_X + M_X M_X^# W^T Phi + scale N_M a_null``
    with ``M_hat = scale M_X`` (n_f, 6) and ``h_X = H_bar qf_dot - M_X J_0_dot qf_dot``;
    the network's output is taken to the task (``M_X M_X^#``, the identity when n_f = 6),
    so that only the null-space term ``a_null = -K_null_p e_null - K_null_v qf_dot``
    moves the internal motion, toward the capture posture (``e_null = q_f -
    q_f(capture)``), and it moves nothing of X; ``g = M_hat^#T B^T P y`` with the left
    inverse ``M_hat^# = M_X_pinv / scale``. Both reduce to :func:`_control_law` when
    ``n_f = 6`` and the null space is empty.
    """
    nj, nf = st.n - 3, st.n_f
    layout, n_set = law_settings_layout(nj, redundant=True)
    sym, nx = ca.SX.sym, N_TASK
    M_v, h_X, P_v, N_v = sym("M_X", nf * nx), sym("h_X", nf), sym("M_X_pinv", nx * nf), sym("N_M", nf * nf)
    O_v, y, X_dd, w_phi = sym("Omega", (nf - 3) * nj), sym("y", 2 * nx), sym("X_d_ddot", nx), sym("w_phi", nf)
    e_null, qfd, s_ = sym("e_null", nf), sym("qfd", nf), sym("settings", n_set)

    def part(name):
        off, size = layout[name]
        return s_[off : off + size]

    scale, use_mu = part("scale"), part("use_mu")
    M_hat = scale * ca.reshape(M_v, nf, nx)
    Omega = ca.reshape(O_v, nf - 3, nj)
    e, e_dot = y[:nx], y[nx:]
    v = X_dd + part("K_v") * e_dot + part("K_p") * e
    a_null = -part("K_null")[0] * e_null - part("K_null")[1] * qfd
    u_model = M_hat @ v + scale * h_X + scale * (ca.reshape(N_v, nf, nf) @ a_null)  # eq. 34, model part
    u_mu = use_mu * (M_hat @ (ca.reshape(part("mu_gain"), nx, 2 * nx) @ y))  # eq. 38
    M_pinv = ca.reshape(P_v, nx, nf)
    tau_bar = u_model + u_mu + ca.reshape(M_v, nf, nx) @ (M_pinv @ w_phi)  # eq. 34, W^T Phi on the task only
    g = M_pinv.T @ (ca.reshape(part("BtP"), nx, 2 * nx) @ y) / scale  # eq. 40
    EOt = ca.diag(part("E")) @ Omega.T  # eq. 47
    tau = ca.vertcat(tau_bar[:3], EOt @ ca.solve(Omega @ EOt, tau_bar[3:]))  # eq. 25 (base), eq. 47 (arms)
    ins = [("M_X", M_v), ("h_X", h_X), ("M_X_pinv", P_v), ("N_M", N_v), ("Omega", O_v), ("y", y),
           ("X_d_ddot", X_dd), ("w_phi", w_phi), ("e_null", e_null), ("qfd", qfd), ("settings", s_)]  # fmt: skip
    return "control_law", ins, [("tau", tau), ("u_model", u_model), ("u_mu", u_mu), ("g", g)]


def spec_of(f: ca.Function, prefix: str = "") -> Spec:
    ins = tuple((f.name_in(i), tuple(f.size_in(i))) for i in range(f.n_in()))
    outs = tuple((f.name_out(i), tuple(f.size_out(i))) for i in range(f.n_out()))
    return Spec(name=f.name().removeprefix(prefix), inputs=ins, outputs=outs)


def c_source(funcs: list[ca.Function], header_line: str, unit: str = "model") -> str:
    """One C translation unit ``unit`` holding ``funcs``, preceded by ``header_line``."""
    cg = ca.CodeGenerator(unit + ".c", {"with_header": False, "verbose": False})
    for f in funcs:
        cg.add(f)
    return f"/* {header_line} */\n" + cg.dump()


def describe_source(description: dict, header_line: str) -> str:
    """C unit defining ``<prefix>describe()``, which returns ``description`` as JSON.

    The loader compares it with the manifest (:mod:`manifest`), so the library itself
    vouches for its parameter order, its functions and their shapes.
    """
    blob = json.dumps(description, sort_keys=True, separators=(",", ":"))
    if not blob.isascii():
        raise CodegenError("the library description must be ASCII")
    chunks = [json.dumps(blob[i : i + 200]) for i in range(0, len(blob), 200)]  # C-compatible escapes for ASCII
    body = "\n    ".join(chunks)
    return (f"/* {header_line} */\n"
            f"const char *{description['symbol_prefix']}describe(void) {{\n  return\n    {body};\n}}\n")  # fmt: skip
