"""SymPy primitives -> CasADi SX functions -> C source.

Every function takes the physical parameters ``p`` as its last input, so one compiled
library serves every parameter set. Outputs are dense and column-major (CasADi's layout).
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import casadi as ca
import sympy as sp

from . import composites as cx
from .derive import PARAM_NAMES, Primitives, derive
from .errors import CodegenError
from .layout import LAW_SETTINGS, N_DIST, N_LAW_SETTINGS

N_P = len(PARAM_NAMES)
N_STATE = 15  # x = [q (9); qf_dot (6)]

NEWTON_ITERATIONS = 3  # right-arm projection onto the weld manifold, quadratic convergence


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
        self.q = ca.SX.sym("q", 9)
        self.qd = ca.SX.sym("qd", 9)
        self.ql = ca.SX.sym("ql", 3)
        self.qfd = ca.SX.sym("qfd", 6)
        self.tau = ca.SX.sym("tau", 9)
        self.p = ca.SX.sym("p", N_P)
        self.h = ca.SX.sym("h")
        self.x = ca.SX.sym("x", N_STATE)
        self.d = ca.SX.sym("d", N_DIST)
        self.qd_pre = ca.SX.sym("qd_pre", 9)
        self.qld_pre = ca.SX.sym("ql_dot_pre", 3)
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

    def prim(self, name, q, qd=None, ql=None):
        zero9, zero3 = ca.SX.zeros(9), ca.SX.zeros(3)
        return self.fun[name](q, zero9 if qd is None else qd, zero3 if ql is None else ql, self.p)

    @property
    def mass_l(self):
        i_m, i_I = PARAM_NAMES.index("m_l"), PARAM_NAMES.index("I_l")
        return [self.p[i_m], self.p[i_m], self.p[i_I]]

    def chain(self, q, qfd) -> cx.Chain:
        return cx.chain(self.o, self.prim, q, qfd, self.mass_l)

    def invariants(self, q, qd, v_l):
        """Kinetic energy, linear momentum (x, y) and angular momentum about the origin of
        robot (rates ``qd``) and load (rates ``v_l``, at its left-implied pose)."""
        m_l, I_l = self.mass_l[0], self.mass_l[2]
        q_l = self.prim("q_l", q)
        T = self.prim("T", q, qd) + (m_l * (v_l[0] ** 2 + v_l[1] ** 2) + I_l * v_l[2] ** 2) / 2
        mom = self.prim("momentum", q, qd)
        L_l = m_l * (q_l[0] * v_l[1] - q_l[1] * v_l[0]) + I_l * v_l[2]
        return ca.vertcat(T, mom[0] + m_l * v_l[0], mom[1] + m_l * v_l[1], mom[2] + L_l)

    def project(self, q):
        """Newton on the right joint angles so that the right weld closes (drift control)."""
        q_f, th_R = q[:6], q[6:]
        for _ in range(NEWTON_ITERATIONS):
            qq = ca.vertcat(q_f, th_R)
            th_R = th_R - ca.solve(self.prim("Jw_R", qq), self.prim("weld_R", qq))
        return ca.vertcat(q_f, th_R)

    def disturbance(self, qd, d):
        """Plant-only generalized forces (9,): a constant base thruster bias and smoothed
        viscous + Coulomb friction ``-b w - F_c tanh(w / v_s)`` at the six joint rates w."""
        w = qd[3:]
        friction = -d[3:9] * w - d[9:15] * ca.tanh(w / d[15])
        return ca.vertcat(d[:3], friction)

    def rhs(self, x, tau, d):
        q, qfd = x[:9], x[9:]
        c = self.chain(q, qfd)
        return ca.vertcat(c.qd, cx.forward_dynamics(self.o, c, qfd, tau + self.disturbance(c.qd, d)))

    def rk4(self, x, tau, h, d):
        k1 = self.rhs(x, tau, d)
        k2 = self.rhs(x + h / 2 * k1, tau, d)
        k3 = self.rhs(x + h / 2 * k2, tau, d)
        k4 = self.rhs(x + h * k3, tau, d)
        x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.vertcat(self.project(x_next[:9]), x_next[9:])


def _condition_bound(A):
    """Cheap upper bound of the 2-norm condition number of a square A.

    With row norms r_i and the Hadamard ratio ``h = |det A| / prod r_i``, the row-scaled
    matrix has condition number below ``2 / h`` (Guggenheimer, Edelman & Johnson 1995),
    so ``cond(A) <= 2 (max r_i / min r_i) / h``. Infinite for a singular A.
    """
    norms = [ca.norm_2(A[i, :]) for i in range(A.shape[0])]
    prod, hi, lo = norms[0], norms[0], norms[0]
    for n in norms[1:]:
        prod, hi, lo = prod * n, ca.fmax(hi, n), ca.fmin(lo, n)
    return 2 * hi * prod / (lo * ca.fabs(ca.det(A)))


#: Matrices whose condition bounds ``ctrl_model`` and ``guards`` return, in order.
GUARD_NAMES = ("G_R", "J_lL", "J_0", "M_bar")


def build_functions(prims: Primitives | None = None, prefix: str = "") -> list[ca.Function]:
    """All CasADi functions of the library, inputs and outputs named, C names ``prefix + name``."""
    b = _Builder(prims or derive())
    q, qd, qfd, p, o = b.q, b.qd, b.qfd, b.p, b.o
    funcs: list[ca.Function] = []

    def add(name, ins, outs):
        in_names = [n for n, _ in ins]
        out_names = [n for n, _ in outs]
        out_sx = [ca.densify(e) for _, e in outs]
        outs_cse = ca.cse(out_sx)
        funcs.append(ca.Function(prefix + name, [s for _, s in ins], outs_cse, in_names, out_names))

    # Primitives.
    for name in ("M", "J", "J_l", "J_lL", "J_L", "G_L", "G_R", "q_l", "X", "J_0", "points"):
        add(name, [("q", q), ("p", p)], [(name, b.prim(name, q))])
    add("H", [("q", q), ("qd", qd), ("p", p)], [("H", b.prim("H", q, qd))])
    add("weld", [("q", q), ("ql", b.ql), ("p", p)], [("weld", b.prim("weld", q, ql=b.ql))])

    # Closed chain.
    c = b.chain(q, qfd)
    U, _ = cx.U_matrix(o, b.prim("G_L", q), b.prim("G_R", q))
    add("U", [("q", q), ("p", p)], [("U", U)])
    add("U_dot", [("q", q), ("qfd", qfd), ("p", p)], [("U_dot", c.U_dot)])
    add("M_bar", [("q", q), ("p", p)], [("M_bar", c.M_bar)])
    add("H_bar", [("q", q), ("qfd", qfd), ("p", p)], [("H_bar", c.H_bar)])
    add("qd_full", [("q", q), ("qfd", qfd), ("p", p)], [("qd", c.qd), ("ql_dot", c.ql_dot)])
    J_0, J_0_dot, M_bar_X, H_bar_X = cx.task_space(o, b.prim, c, q)
    add("J_0_dot", [("q", q), ("qfd", qfd), ("p", p)], [("J_0_dot", J_0_dot)])
    add("M_bar_X", [("q", q), ("p", p)], [("M_bar_X", M_bar_X)])
    add("H_bar_X", [("q", q), ("qfd", qfd), ("p", p)], [("H_bar_X", H_bar_X)])
    Omega = cx.distribution_matrix(o, b.prim("G_L", q), b.prim("G_R", q))
    add("Omega", [("q", q), ("p", p)], [("Omega", Omega)])
    qfdd = cx.forward_dynamics(o, c, qfd, b.tau)
    add("fdyn", [("q", q), ("qfd", qfd), ("tau", b.tau), ("p", p)], [("qfdd", qfdd)])
    tau_d = b.disturbance(c.qd, b.d)
    add("disturbance", [("q", q), ("qfd", qfd), ("p", p), ("d", b.d)], [("tau_d", tau_d)])
    qfd_post = cx.impact(o, b.prim, q, b.qd_pre, b.qld_pre, b.mass_l)
    add("impact", [("q", q), ("qd_pre", b.qd_pre), ("ql_dot_pre", b.qld_pre), ("p", p)],
        [("qfd", qfd_post)])  # fmt: skip
    inv = b.invariants(q, c.qd, c.ql_dot)
    add("invariants", [("q", q), ("qfd", qfd), ("p", p)], [("invariants", inv)])
    add("open_invariants", [("q", q), ("qd", qd), ("ql_dot", b.qld_pre), ("p", p)],
        [("invariants", b.invariants(q, qd, b.qld_pre))])  # fmt: skip
    add("project", [("q", q), ("p", p)], [("q_proj", b.project(q))])

    # Hot path: one call per plant step, one per control sample, one per recorded sample.
    add("step", [("x", b.x), ("tau", b.tau), ("p", p), ("h", b.h), ("d", b.d)],
        [("x_next", b.rk4(b.x, b.tau, b.h, b.d))])  # fmt: skip
    X = b.prim("X", q)
    X_dot = J_0 @ qfd
    weld = b.prim("weld", q, ql=b.prim("q_l", q))
    guards = ca.vertcat(*[_condition_bound(A) for A in (b.prim("G_R", q), b.prim("J_lL", q), J_0, c.M_bar)])
    add("outputs", [("q", q), ("qfd", qfd), ("p", p)],
        [("X", X), ("X_dot", X_dot), ("weld", weld), ("invariants", inv)])  # fmt: skip
    add("ctrl_model", [("q", q), ("qfd", qfd), ("p", p)],
        [("X", X), ("X_dot", X_dot), ("M_bar_X", M_bar_X), ("H_bar_X", H_bar_X),
         ("Omega", Omega), ("guards", guards)])  # fmt: skip
    add("guards", [("q", q), ("qfd", qfd), ("p", p)], [("guards", guards)])
    add(*_control_law())
    return funcs


def _control_law():
    """Eq. 34, 38, 40's factor, 25 and 47 as one function of the sampled quantities.

    ``tau_bar = M_hat (X_d_ddot + K_v e_dot + K_p e) + H_hat X_dot + W^T Phi + mu`` with
    ``M_hat = scale M_X``, ``H_hat = scale H_X``, ``mu = use_mu M_hat mu_gain y``; then
    ``tau_B = tau_bar_a``, ``[tau_L; tau_R] = E Omega^T (Omega E Omega^T)^-1 tau_bar_b``;
    and ``g = M_hat^-T B^T P y``, the factor of the adaptive law. Matrices come in
    column-major, gains in ``settings`` (:data:`LAW_SETTINGS`).
    """
    sym = ca.SX.sym
    M_v, H_v, O_v = sym("M_X", 36), sym("H_X", 36), sym("Omega", 18)
    X_dot, y, X_dd, w_phi, st = (
        sym("X_dot", 6),
        sym("y", 12),
        sym("X_d_ddot", 6),
        sym("w_phi", 6),
        sym("settings", N_LAW_SETTINGS),
    )

    def part(name):
        off, n = LAW_SETTINGS[name]
        return st[off : off + n]

    scale, use_mu = part("scale"), part("use_mu")
    M_hat, H_hat = scale * ca.reshape(M_v, 6, 6), scale * ca.reshape(H_v, 6, 6)
    Omega = ca.reshape(O_v, 3, 6)
    e, e_dot = y[:6], y[6:]
    v = X_dd + part("K_v") * e_dot + part("K_p") * e
    u_model = M_hat @ v + H_hat @ X_dot  # eq. 34, model part
    u_mu = use_mu * (M_hat @ (ca.reshape(part("mu_gain"), 6, 12) @ y))  # eq. 38
    tau_bar = u_model + u_mu + w_phi  # eq. 34
    g = ca.solve(M_hat.T, ca.reshape(part("BtP"), 6, 12) @ y)  # eq. 40: M_X_hat^-T B^T P y
    EOt = ca.diag(part("E")) @ Omega.T  # eq. 47
    tau = ca.vertcat(tau_bar[:3], EOt @ ca.solve(Omega @ EOt, tau_bar[3:]))  # eq. 25 (base), eq. 47 (arms)
    ins = [("M_X", M_v), ("H_X", H_v), ("Omega", O_v), ("X_dot", X_dot), ("y", y), ("X_d_ddot", X_dd),
           ("w_phi", w_phi), ("settings", st)]  # fmt: skip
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
