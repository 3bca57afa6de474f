"""Symbolic derivation (SymPy) of the planar dual-arm space robot, paper section II.

Conventions are those of ``shared/docs/model.md``: relative joint angles, link mass
centres at the midpoints, touch points on the load's x-axis, welds that fix both the
position and the orientation of each hand relative to the load.

Everything here is a *primitive*: a closed-form expression in the robot coordinates
``q`` (9), their rates ``qd`` (9) and the physical parameters ``p`` (all symbols).
Composites that would swell in closed form (``G_R^-1``, ``J_lL^-1``, pseudo-inverses,
M-bar, H-bar, ...) are assembled from these primitives in :mod:`emit` with CasADi,
which solves the small linear systems inside the generated code.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp

from .layout import PARAM_NAMES, Q_NAMES

__all__ = ["PARAM_NAMES", "Primitives", "Q_NAMES", "derive"]


def _e(angle: sp.Expr) -> sp.Matrix:
    """Unit vector at ``angle`` in the plane."""
    return sp.Matrix([sp.cos(angle), sp.sin(angle)])


def _wrap(angle: sp.Expr) -> sp.Expr:
    """The angle in (-pi, pi], so that angle residuals are compared modulo 2 pi."""
    return sp.atan2(sp.sin(angle), sp.cos(angle))


def _rot(angle: sp.Expr) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.Matrix([[c, -s], [s, c]])


@dataclass(frozen=True)
class Primitives:
    """Symbols and closed-form expressions of the open-chain robot and its welds."""

    q: sp.Matrix  # (9, 1) robot coordinates
    qd: sp.Matrix  # (9, 1) robot rates
    ql: sp.Matrix  # (3, 1) load pose, input of ``weld`` only
    p: sp.Matrix  # (len(PARAM_NAMES), 1) physical parameters
    expr: dict[str, sp.Matrix]  # name -> expression, functions of (q, qd, p)


def _arm(shoulder, phis, lengths):
    """Joint points, link mass centres and tip of a three-link arm."""
    joints, centres = [shoulder], []
    for phi, length in zip(phis, lengths):
        centres.append(joints[-1] + length / 2 * _e(phi))
        joints.append(joints[-1] + length * _e(phi))
    return joints, centres, joints[-1]


def _rate(matrix: sp.Matrix, q: sp.Matrix, qd: sp.Matrix) -> sp.Matrix:
    """Exact time derivative ``sum_i d(matrix)/dq_i * qd_i`` (chain rule)."""
    out = sp.zeros(*matrix.shape)
    for qi, qdi in zip(q, qd):
        out += matrix.diff(qi) * qdi
    return out


@functools.lru_cache(maxsize=1)
def derive() -> Primitives:
    """Derive every primitive expression of the model.

    Returns
    -------
    Primitives
        ``expr`` holds, as SymPy matrices:

        - ``M`` (9, 9) mass matrix and ``H`` (9, 9) Christoffel Coriolis matrix (eq. 1);
        - ``J`` (6, 9) Jacobian of ``[b_L; b_R]`` (x, y, absolute angle each) (eq. 2);
        - ``J_l`` (6, 3) touch-point Jacobian of the load (eq. 4), ``J_lL`` its first
          three rows, ``J_L`` (3, 6) Jacobian of ``[b_L; phi3]`` in ``q_f`` (eq. 10);
        - ``G_L``, ``G_R`` (3, 3) of eq. 11 in base axes, with G_R's point the cut point
          b_L carried through link 6 and the welded load;
        - ``X`` (6, 1) output of eq. 28 and ``J_0`` (6, 6) its Jacobian in ``q_f``
          (eq. 29); ``q_l`` (3, 1) load pose implied by the left weld;
        - the exact rates ``G_L_dot``, ``G_R_dot``, ``J_L_dot``, ``J_lL_dot``,
          ``J_0_dot`` (functions of ``q`` and ``qd``);
        - ``weld`` (6, 1) the six weld constraints for a load pose ``ql`` (a function
          of ``q`` and ``ql``);
        - ``weld_R`` (3, 1) right-weld residual for the left-implied load pose, and
          ``Jw_R`` (3, 3) its Jacobian in the right joint angles (for projection);
        - ``points`` (2, k) every joint, hand and centre point, for plots;
        - ``momentum`` (3, 1) linear momentum and angular momentum about the origin of
          the robot alone, and ``T`` (1, 1) its kinetic energy.
    """
    q = sp.Matrix(sp.symbols(" ".join(Q_NAMES), real=True))
    qd = sp.Matrix(sp.symbols(" ".join(n + "_dot" for n in Q_NAMES), real=True))
    p = sp.Matrix(sp.symbols(" ".join(PARAM_NAMES), real=True))
    P = dict(zip(PARAM_NAMES, p))
    x0, y0, th0, *th = q

    p0 = sp.Matrix([x0, y0])
    phi_L = [th0 + th[0], th0 + th[0] + th[1], th0 + th[0] + th[1] + th[2]]
    phi_R = [th0 + th[3], th0 + th[3] + th[4], th0 + th[3] + th[4] + th[5]]
    shoulder_L = p0 + P["d0"] * _e(th0 + P["psi1"])
    shoulder_R = p0 + P["d0"] * _e(th0 + P["psi2"])
    joints_L, centres_L, b_L = _arm(shoulder_L, phi_L, [P["l1"], P["l2"], P["l3"]])
    joints_R, centres_R, b_R = _arm(shoulder_R, phi_R, [P["l4"], P["l5"], P["l6"]])

    # Bodies (mass, central inertia, mass centre, absolute angle).
    bodies = [(P["m0"], P["I0"], p0, th0)]
    bodies += [(P[f"m{i + 1}"], P[f"I{i + 1}"], c, a) for i, (c, a) in enumerate(zip(centres_L, phi_L))]
    bodies += [(P[f"m{i + 4}"], P[f"I{i + 4}"], c, a) for i, (c, a) in enumerate(zip(centres_R, phi_R))]

    # Mass matrix from the kinetic energy T = 1/2 qd^T M qd (eq. 1).
    M = sp.zeros(9, 9)
    momentum = sp.zeros(3, 1)
    for m, inertia, c, a in bodies:
        Jv = c.jacobian(q)
        Jw = sp.Matrix([a]).jacobian(q)
        M += m * Jv.T * Jv + inertia * Jw.T * Jw
        v = Jv * qd
        w = (Jw * qd)[0]
        momentum += sp.Matrix([m * v[0], m * v[1], m * (c[0] * v[1] - c[1] * v[0]) + inertia * w])
    M = M.applyfunc(sp.expand)

    # Christoffel symbols of the first kind: H_kj = sum_i Gamma_kji qd_i makes M_dot - 2H skew.
    dM = [M.diff(qi) for qi in q]
    H = sp.zeros(9, 9)
    for k in range(9):
        for j in range(9):
            H[k, j] = sum((dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * qd[i] / 2 for i in range(9))
    H = H.applyfunc(sp.expand)

    # End-effector Jacobian J of s_b = [x, y, angle] of b_L and b_R (eq. 2).
    s_b = sp.Matrix([b_L[0], b_L[1], phi_L[2], b_R[0], b_R[1], phi_R[2]])
    J = s_b.jacobian(q)

    # Load pose implied by the left weld: th_l = phi3 - alpha_L, b_L = p_l + R(th_l)[-d_L, 0].
    th_l = phi_L[2] - P["alpha_L"]
    p_l = b_L - _rot(th_l) * sp.Matrix([-P["d_L"], 0])
    q_l = sp.Matrix([p_l[0], p_l[1], th_l])

    # Touch-point Jacobian J_l (eq. 4) of s_b' = [b'_L, th_l, b'_R, th_l] in q_l.
    ql_sym = sp.Matrix(sp.symbols("x_l y_l th_l", real=True))
    R_l = _rot(ql_sym[2])
    bp_L = ql_sym[:2, 0] + R_l * sp.Matrix([-P["d_L"], 0])
    bp_R = ql_sym[:2, 0] + R_l * sp.Matrix([P["d_R"], 0])
    s_bp = sp.Matrix([bp_L[0], bp_L[1], ql_sym[2], bp_R[0], bp_R[1], ql_sym[2]])
    J_l = s_bp.jacobian(ql_sym).subs(dict(zip(ql_sym, q_l)))
    J_lL = J_l[:3, :]

    # Left-arm Jacobian of [b_L; phi3] in q_f = q[:6] (eq. 10).
    J_L = J[:3, :6]

    # Eq. 11, cut at b_L, in base axes. The right chain reaches the cut point through
    # link 6 and the welded load: c_R = b_R + R(phi6 - alpha_R) [-(d_L + d_R), 0].
    c_R = b_R + _rot(phi_R[2] - P["alpha_R"]) * sp.Matrix([-(P["d_L"] + P["d_R"]), 0])
    R0T = _rot(th0).T
    ones = sp.ones(1, 3)
    G_L = (R0T * b_L.jacobian(q[3:6, 0])).col_join(ones)
    G_R = (R0T * c_R.jacobian(q[6:9, 0])).col_join(ones)

    # The six weld constraints for a given load pose (model.md, "Bodies and coordinates").
    # Angle residuals are wrapped: a grip angle and the same plus 2 pi are one weld.
    weld = (b_L - bp_L).col_join(sp.Matrix([_wrap(phi_L[2] - ql_sym[2] - P["alpha_L"])]))
    weld = weld.col_join(b_R - bp_R).col_join(sp.Matrix([_wrap(phi_R[2] - ql_sym[2] - P["alpha_R"])]))

    # Right weld residual for the load pose implied by the left weld, and its Jacobian
    # (of the unwrapped residual: the wrap has slope 1).
    weld_R_raw = (c_R - b_L).col_join(sp.Matrix([(phi_R[2] - P["alpha_R"]) - th_l]))
    weld_R = weld_R_raw[:2, 0].col_join(sp.Matrix([_wrap(weld_R_raw[2])]))
    Jw_R = weld_R_raw.jacobian(q[6:9, 0])

    # Output X (eq. 28) and J_0 (eq. 29), both in q_f.
    X = sp.Matrix([x0, y0, th0, q_l[0], q_l[1], q_l[2]])
    J_0 = X.jacobian(q[:6, 0])

    points = sp.Matrix.hstack(
        p0, *joints_L, *joints_R, *centres_L, *centres_R, p_l
    )  # base centre, left joints + b_L, right joints + b_R, centres, load centre

    expr = {
        "M": M,
        "H": H,
        "J": J,
        "J_l": J_l,
        "J_lL": J_lL,
        "J_L": J_L,
        "G_L": G_L,
        "G_R": G_R,
        "q_l": q_l,
        "X": X,
        "J_0": J_0,
        "weld": weld,
        "weld_R": weld_R,
        "Jw_R": Jw_R,
        "points": points,
        "momentum": momentum,
        "T": (qd.T * M * qd) / 2,
    }
    for name in ("G_L", "G_R", "J_L", "J_lL", "J_0"):
        expr[name + "_dot"] = _rate(expr[name], q, qd)
    return Primitives(q=q, qd=qd, ql=ql_sym, p=p, expr=expr)
