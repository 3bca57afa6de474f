"""Symbolic derivation (SymPy) of a planar multi-arm space robot, paper section II.

Conventions are those of ``shared/docs/model.md``, generalised to any
:class:`~capture_ctrl_codegen.structure.Structure`: relative joint angles (the first of
an arm measured from the base x-axis), each link a bar with its mass centre at a
fraction ``com`` of its length, arms mounted at ``d (cos psi, sin psi)`` in the base
frame, and welds that fix the position and the orientation of each gripping hand on the
target (tip at grip point ``(x, y)`` of the target frame, last link at angle ``alpha``
to the target's x-axis).

Everything here is a *primitive*: a closed-form expression in the robot coordinates
``q`` (n), their rates ``qd`` (n) and the physical parameters ``p`` (all symbols,
order :meth:`Structure.param_names`). Composites that would swell in closed form
(inverses, M-bar, H-bar, ...) are assembled from these in :mod:`composites` with CasADi,
which solves the small linear systems inside the generated code.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp

from capture_ctrl_core.structure import PAPER, Structure

__all__ = ["Primitives", "derive", "q_names"]


def _e(angle: sp.Expr) -> sp.Matrix:
    """Unit vector at ``angle`` in the plane."""
    return sp.Matrix([sp.cos(angle), sp.sin(angle)])


def _wrap(angle: sp.Expr) -> sp.Expr:
    """The angle in (-pi, pi], so that angle residuals are compared modulo 2 pi."""
    return sp.atan2(sp.sin(angle), sp.cos(angle))


def _rot(angle: sp.Expr) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[c, -s], [s, c]])


def q_names(st: Structure) -> tuple[str, ...]:
    """Names of the robot coordinates: ``x0, y0, th0`` and ``th1, th2, ...`` over all joints.

    Parameters
    ----------
    st : Structure
        The robot's structure.
    """
    return ("x0", "y0", "th0", *(f"th{i}" for i in range(1, st.n - 2)))


@dataclass(frozen=True)
class Primitives:
    """Symbols and closed-form expressions of the open-chain robot and its welds."""

    structure: Structure
    q: sp.Matrix  # (n, 1) robot coordinates
    qd: sp.Matrix  # (n, 1) robot rates
    ql: sp.Matrix  # (3, 1) load pose, input of ``weld`` only
    p: sp.Matrix  # (n_p, 1) physical parameters
    expr: dict[str, sp.Matrix]  # name -> expression, functions of (q, qd, p)


def _rate(matrix: sp.Matrix, q: sp.Matrix, qd: sp.Matrix) -> sp.Matrix:
    """Exact time derivative ``sum_i d(matrix)/dq_i * qd_i`` (chain rule)."""
    out = sp.zeros(*matrix.shape)
    for qi, qdi in zip(q, qd):
        out += matrix.diff(qi) * qdi
    return out


@functools.lru_cache(maxsize=8)
def derive(st: Structure = PAPER) -> Primitives:
    """Derive every primitive expression of the model of structure ``st``.

    Parameters
    ----------
    st : Structure
        Arms, links and grips (default: the paper's robot).

    Returns
    -------
    Primitives
        ``expr`` holds, as SymPy matrices (g gripping arms, c = 3 (g - 1) weld equations
        beyond the primary arm's):

        - ``M`` (n, n) mass matrix and ``H`` (n, n) Christoffel Coriolis matrix (eq. 1);
        - ``J`` (3g, n) Jacobian of every gripping hand's ``[x, y, absolute angle]`` (eq. 2),
          ``J_p`` its primary rows;
        - ``J_l`` (3g, 3) touch-point Jacobian of the load (eq. 4), ``J_lL`` its primary
          rows (eq. 10);
        - ``A_w`` (c, n - 3): the weld equations of the other gripping arms differentiated
          in the joint angles, in base axes, ``A_w dq_joints = 0`` (eq. 11: for the paper's
          partition ``G_R = A_w[:, right]`` and ``G_L = -A_w[:, left]``), each arm's cut
          point being the primary grip point carried rigidly through the arm and the target;
        - ``X`` (6,) output of eq. 28, ``J_X`` (6, n) its Jacobian in q, ``q_l`` (3,)
          the load pose implied by the primary weld and ``J_ql`` (3, n) its Jacobian
          (``J_lL^-1 J_p``, eq. 10);
        - the exact rates ``A_w_dot``, ``J_ql_dot``, ``J_X_dot``;
        - ``weld`` (3g,) every weld residual for a load pose ``ql`` (angles wrapped);
        - ``weld_sec`` (c,) the other arms' residuals at the implied pose, in base axes
          (their Jacobian is ``A_w``);
        - ``points`` (2, k): the base centre, each arm's shoulder, joints and tip, every
          link's mass centre, the load centre (for plots);
        - ``momentum`` (3,) linear momentum and angular momentum about the origin of the
          robot alone, and ``T`` (1, 1) its kinetic energy.
    """
    n, G = st.n, st.gripping
    q = sp.Matrix(sp.symbols(" ".join(q_names(st)), real=True))
    qd = sp.Matrix(sp.symbols(" ".join(f"{v}_dot" for v in q_names(st)), real=True))
    names = st.param_names()
    p = sp.Matrix(sp.symbols(" ".join(v.replace(".", "_") for v in names), real=True))
    P = dict(zip(names, p))
    x0, y0, th0 = q[0], q[1], q[2]
    p0 = sp.Matrix([x0, y0])

    bodies = [(P["base.mass"], P["base.inertia"], p0, th0)]
    joint_pts, centres, tips, tip_angle = [], [], [], []
    for k in range(len(st.arms)):
        phi, pts, cs = th0, [p0 + P[f"arm{k}.mount.d"] * _e(th0 + P[f"arm{k}.mount.psi"])], []
        for j, qi in enumerate(st.joints(k)):
            phi = phi + q[qi]
            length, com = P[f"arm{k}.link{j}.length"], P[f"arm{k}.link{j}.com"]
            cs.append(pts[-1] + com * length * _e(phi))
            pts.append(pts[-1] + length * _e(phi))
            bodies.append((P[f"arm{k}.link{j}.mass"], P[f"arm{k}.link{j}.inertia"], cs[-1], phi))
        joint_pts.append(pts)
        centres.append(cs)
        tips.append(pts[-1])
        tip_angle.append(phi)

    # Mass matrix from the kinetic energy T = 1/2 qd^T M qd (eq. 1), and the Christoffel
    # Coriolis matrix H_kj = sum_i Gamma_kji qd_i (M_dot - 2H skew). With M = sum_b m Jv^T Jv +
    # I Jw^T Jw, Gamma_kji = sum_b m dc/dq_k . d2c/dq_i dq_j (Jw is constant in the plane), so
    # H = sum_b m Jv^T Jv_dot + I Jw^T Jw_dot: the same entries, from each body's small
    # Jacobian instead of the derivatives of the expanded M. Both are kept as these sums of
    # products, not expanded: for two 6-link arms expanding took 25 of the derivation's 30 s
    # and made 80 % more C instructions (CasADi finds the shared factors).
    M, H = sp.zeros(n, n), sp.zeros(n, n)
    momentum = sp.zeros(3, 1)
    for m, inertia, c, a in bodies:
        Jv = c.jacobian(q)
        Jw = sp.Matrix([a]).jacobian(q)
        M += m * Jv.T * Jv + inertia * Jw.T * Jw
        H += m * Jv.T * _rate(Jv, q, qd) + inertia * Jw.T * _rate(Jw, q, qd)
        v = Jv * qd
        w = (Jw * qd)[0]
        momentum += sp.Matrix([m * v[0], m * v[1], m * (c[0] * v[1] - c[1] * v[0]) + inertia * w])

    # Hands of the gripping arms, [x, y, absolute angle] each (eq. 2).
    s_b = sp.Matrix([v for a in G for v in (tips[a][0], tips[a][1], tip_angle[a])])
    J = s_b.jacobian(q)
    grip = {a: sp.Matrix([P[f"arm{a}.grip.x"], P[f"arm{a}.grip.y"]]) for a in G}
    alpha = {a: P[f"arm{a}.grip.alpha"] for a in G}

    # Load pose implied by the primary weld: th_l = phi_p - alpha_p, b_p = p_l + R(th_l) g_p.
    pa = st.primary
    th_l = tip_angle[pa] - alpha[pa]
    p_l = tips[pa] - _rot(th_l) * grip[pa]
    q_l = sp.Matrix([p_l[0], p_l[1], th_l])

    # Touch-point Jacobian J_l (eq. 4) of [b'_a, th_l] for each grip, in q_l.
    ql_sym = sp.Matrix(sp.symbols("x_l y_l th_l", real=True))
    R_l = _rot(ql_sym[2])
    touch = {a: ql_sym[:2, 0] + R_l * grip[a] for a in G}
    s_bp = sp.Matrix([v for a in G for v in (touch[a][0], touch[a][1], ql_sym[2])])
    J_l = s_bp.jacobian(ql_sym).subs(dict(zip(ql_sym, q_l)))

    # The weld residuals for a given load pose; angle residuals wrapped (a grip angle and
    # the same plus 2 pi are one weld).
    weld = sp.Matrix.vstack(*[(tips[a] - touch[a]).col_join(sp.Matrix([_wrap(tip_angle[a] - ql_sym[2] - alpha[a])]))
                              for a in G])  # fmt: skip

    # Eq. 11 for every other gripping arm, cut at the primary hand, in base axes: arm a
    # reaches the primary grip point through its tip and the welded target,
    # c_a = b_a + R(phi_a - alpha_a) (g_p - g_a). In base axes the residual does not
    # depend on the base pose, so its Jacobian A_w is in the joint angles alone.
    joints = q[3:, 0]
    at_origin = {x0: 0, y0: 0, th0: 0}  # the base frame: R(th0)^T (c_a - b_p) is c_a - b_p with the base at rest
    sec_raw = []
    for a in G[1:]:
        c_a = tips[a] + _rot(tip_angle[a] - alpha[a]) * (grip[pa] - grip[a])
        sec_raw.append((c_a - tips[pa]).subs(at_origin).col_join(sp.Matrix([(tip_angle[a] - alpha[a]) - th_l])))
    c = st.n_constraints
    weld_raw = sp.Matrix.vstack(*sec_raw) if sec_raw else sp.zeros(0, 1)
    weld_sec = sp.Matrix([_wrap(weld_raw[i]) if i % 3 == 2 else weld_raw[i] for i in range(c)])
    A_w = weld_raw.jacobian(joints) if c else sp.zeros(0, n - 3)
    A_w = A_w.applyfunc(sp.expand)

    # Output X (eq. 28) and its Jacobian in q.
    X = sp.Matrix([x0, y0, th0, q_l[0], q_l[1], q_l[2]])
    J_X = X.jacobian(q)

    points = sp.Matrix.hstack(p0, *[pt for pts in joint_pts for pt in pts], *[c_ for cs in centres for c_ in cs], p_l)

    # Identification regressor: momentum [P_x, P_y, L_z] and kinetic energy T of robot +
    # target, Y theta + b, linear in theta = [m_l, m_l c_x, m_l c_y, I_l + m_l |c|^2], c the
    # target's mass centre from the primary grip point in the target frame (c = -g_p).
    theta = sp.Matrix(sp.symbols("id_m id_mcx id_mcy id_Ic", real=True))
    Jp = J[:3, :]
    v_b, w = Jp[:2, :] * qd, (Jp[2, :] * qd)[0]
    cvec = _rot(th_l) * theta[1:3, 0]  # m_l R c
    Jc = sp.Matrix([-cvec[1], cvec[0]])

    def cross(a, b_):
        return a[0] * b_[1] - a[1] * b_[0]

    tip = tips[pa]
    # the target's part of [P, L, T], linear in theta; the robot's part is b = [momentum, T]
    P_id = theta[0] * v_b + w * Jc
    L_id = theta[0] * cross(tip, v_b) + w * cross(tip, Jc) + cross(cvec, v_b) + w * theta[3]
    T_id = theta[0] * (v_b.T * v_b)[0] / 2 + w * (v_b.T * Jc)[0] + w**2 * theta[3] / 2
    id_Y = sp.Matrix([P_id[0], P_id[1], L_id, T_id]).jacobian(theta)
    T_robot = (qd.T * M * qd) / 2
    id_b = momentum.col_join(T_robot)

    expr = {
        "M": M,
        "H": H,
        "J": J,
        "J_p": J[:3, :],
        "J_l": J_l,
        "J_lL": J_l[:3, :],
        "A_w": A_w,
        "q_l": q_l,
        "J_ql": q_l.jacobian(q),
        "X": X,
        "J_X": J_X,
        "weld": weld,
        "weld_sec": weld_sec,
        "points": points,
        "momentum": momentum,
        "id_Y": id_Y,
        "id_b": id_b,
        "T": T_robot,
    }
    for name in ("A_w", "J_ql", "J_X"):
        expr[name + "_dot"] = _rate(expr[name], q, qd)
    return Primitives(structure=st, q=q, qd=qd, ql=ql_sym, p=p, expr=expr)
