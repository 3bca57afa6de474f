"""A second derivation of the spatial mass matrix, in SymPy (nothing of codegen/).

The transforms are built from the description as URDF composes them
(``T_i = T_{i-1} T(origin_i) Rot(axis_i, q_i)``, Rodrigues' formula); the velocity of each
body's mass centre and its angular velocity come from SymPy's derivatives of its position
and rotation along each joint angle (``omega = vee(dR/dq R^T) qd``), not from joint axes
and cross products; then ``M = sum_b m J_c^T J_c + J_w^T I_b J_w`` in the free-flyer rates
``v = [v_b; w_b; qd]`` (base frame). One joint angle is symbolic at a time, so the
expressions stay small for any number of links.
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from capture_ctrl.robot3d import SpatialRobot


def _rpy(rpy) -> sp.Matrix:
    r, p, y = (float(a) for a in rpy)
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return sp.Matrix(Rz @ Ry @ Rx)


def _rodrigues(axis, angle) -> sp.Matrix:
    u = sp.Matrix([float(a) for a in axis]) / float(np.linalg.norm(axis))
    K = sp.Matrix([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    return sp.eye(3) + sp.sin(angle) * K + (1 - sp.cos(angle)) * K * K


def _quat(qt) -> np.ndarray:
    x, y, z, w = qt
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])  # fmt: skip


def _tensor(v) -> np.ndarray:
    return np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])


def _skew(a) -> np.ndarray:
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def mass_matrix(robot: SpatialRobot, q: np.ndarray) -> np.ndarray:
    """``M(q)`` (nv, nv) of the robot alone, by the derivation above."""
    st = robot.structure
    nv = st.nv
    s = sp.Symbol("s")
    p0, R0 = np.asarray(q[:3], dtype=float), _quat(q[3:7])
    M = np.zeros((nv, nv))

    def add_body(m, c, R, I_body, derivatives):
        """A body at ``c`` with axes ``R`` (world); ``derivatives``: v index -> (dc/dq_i, dR/dq_i)."""
        J_c, J_w = np.zeros((3, nv)), np.zeros((3, nv))
        J_c[:, 0:3], J_c[:, 3:6] = R0, -_skew(c - p0) @ R0
        J_w[:, 3:6] = R0
        for i, (dci, dRi) in derivatives.items():
            J_c[:, i] = dci
            W = dRi @ R.T
            J_w[:, i] = [W[2, 1], W[0, 2], W[1, 0]]
        nonlocal M
        M += m * J_c.T @ J_c + J_w.T @ (R @ I_body @ R.T) @ J_w

    add_body(robot.base_mass, p0, R0, _tensor(robot.base_inertia), {})
    for k, arm in enumerate(robot.arms):
        idx = [i - 1 for i in st.joints(k)]  # v index of each joint
        angles = [float(q[i]) for i in st.joints(k)]

        def chain(symbolic: int | None):
            """Per link: (mass centre, rotation) as SymPy matrices, joint ``symbolic`` at q + s."""
            x, R, out = sp.Matrix(p0), sp.Matrix(R0), []
            for j, link in enumerate(arm.links):
                angle = angles[j] + (s if j == symbolic else 0)
                x = (x + R * sp.Matrix(link.origin.xyz)).expand()  # a + b cos s + c sin s: like terms merge
                R = (R * _rpy(link.origin.rpy) * _rodrigues(link.axis, angle)).expand()
                out.append(((x + R * sp.Matrix(link.com)).expand(), R))
            return out

        def value(e):
            return np.array(sp.lambdify(s, e, "numpy")(0.0), dtype=float).squeeze()

        frames = [(value(c), value(R)) for c, R in chain(None)]
        derivatives = [[(value(c.diff(s)), value(R.diff(s))) for c, R in chain(j)] for j in range(len(arm.links))]
        for b, link in enumerate(arm.links):
            c, R = frames[b]
            add_body(link.mass, c, R, _tensor(link.inertia), {idx[j]: derivatives[j][b] for j in range(b + 1)})
    return M
