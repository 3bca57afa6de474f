"""The spatial (3D) floating-base robot: kinematics over the tree, the composite-rigid-body
and recursive Newton-Euler algorithms, the welds, the impact and the step, as CasADi SX
expressions (docs/model.md, "Spatial robots").

Conventions (Pinocchio's free flyer): ``q = [p_0 (world), quaternion (x, y, z, w), joint
angles]``, ``v = [linear velocity of the base frame origin, angular velocity, both in the
base frame, joint rates]``. The base frame sits at the base's mass centre. Joint frame
``T_i = T_{i-1} T(origin_i) Rot(axis_i, q_i)``; a link's mass centre and inertia are in
its joint frame; the hand frame is ``T_last T(hand)``; a gripping arm's weld makes its
hand frame ``T_l T(grip)``, ``T_l`` the target frame (at its mass centre). The first
gripping arm carries the target; each other one adds six weld equations.

How it is cheap to derive and to run:

- No SymPy Lagrangian: the energy of two 6-joint arms on a free base does not expand in
  reasonable time. The kinematics are written once per link and the dynamics by the
  recursive algorithms over the tree, with CasADi's common subexpressions.
- **Everything in the base frame.** With ``v`` in the base frame and no gravity, ``M`` and
  ``h`` depend on the joint angles only; kinematics, inertias and the welds are computed
  relative to the base (positions from its origin, its axes), and the base pose enters
  only the world outputs (hands, target, momentum, drawing points).
- **Joint axes along z.** Each joint frame is re-expressed in an axis frame ``P_i`` with
  ``P_i e_z = axis_i``, so ``Rot(axis, q) = P Rz(q) P^T`` and a link's rotation costs one
  3 x 3 product and a plane rotation; the constant factors are folded by ``prepare(p)``.
- Spatial inertias as ``(m, h = m c, I_O)`` about the base origin (10 numbers), not 6 x 6.

The checks are an independent engine (Pinocchio) built from the same description.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from capture_ctrl_core.structure import Structure

from .composites import casadi_ops, spd_solver
from .integrators import plant_steps

NEWTON_ITERATIONS = 2  # the welds after a step: residuals start at rounding level


def skew(a):
    """``[a]_x`` with ``[a]_x b = a x b``."""
    return ca.vertcat(ca.horzcat(0, -a[2], a[1]), ca.horzcat(a[2], 0, -a[0]), ca.horzcat(-a[1], a[0], 0))


def rpy_matrix(rpy):
    """URDF's ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy[0], rpy[1], rpy[2]
    cr, sr, cp, sp, cy, sy = ca.cos(r), ca.sin(r), ca.cos(p), ca.sin(p), ca.cos(y), ca.sin(y)
    return ca.vertcat(
        ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        ca.horzcat(-sp, cp * sr, cp * cr),
    )


def axis_frame(u):
    """A rotation ``P`` with ``P e_z = u`` (``u`` unit): Rodrigues' rotation of ``e_z`` onto
    ``+-u`` (the sign that keeps its denominator ``1 + |u_z|`` >= 1), then for ``-u`` a
    half turn about the x axis."""
    s = ca.if_else(u[2] >= 0, 1, -1)
    w = s * u
    K = skew(ca.vertcat(-w[1], w[0], 0))  # [e_z x w]_x
    R = ca.SX.eye(3) + K + (K @ K) / (1 + w[2])
    return ca.horzcat(R[:, 0], s * R[:, 1], s * R[:, 2])


def rotate_z(G, angle):
    """``G Rz(angle)``: a plane rotation of the first two columns."""
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.horzcat(c * G[:, 0] + s * G[:, 1], c * G[:, 1] - s * G[:, 0], G[:, 2])


def quat_matrix(qt):
    """The rotation of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = qt[0], qt[1], qt[2], qt[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def quat_rate(qt, w):
    """``d/dt qt = 1/2 qt (x) (w, 0)`` for the body-frame angular velocity ``w``."""
    x, y, z, s = qt[0], qt[1], qt[2], qt[3]
    return 0.5 * ca.vertcat(s * w[0] + y * w[2] - z * w[1], s * w[1] + z * w[0] - x * w[2],
                            s * w[2] + x * w[1] - y * w[0], -(x * w[0] + y * w[1] + z * w[2]))  # fmt: skip


#: The entries of a symmetric 3 x 3 in the order of ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``.
SYM = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))


def inertia_matrix(I6):
    """``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` as a symmetric 3 x 3 tensor."""
    return ca.vertcat(ca.horzcat(I6[0], I6[3], I6[4]), ca.horzcat(I6[3], I6[1], I6[5]),
                      ca.horzcat(I6[4], I6[5], I6[2]))  # fmt: skip


def congruence(R, S):
    """``R S R^T`` of a symmetric ``S``, each distinct entry computed once."""
    T = R @ S
    return inertia_matrix([ca.dot(T[i, :], R[j, :]) for i, j in SYM])


def vee(S):
    """The axial vector of the skew part of ``S``."""
    return 0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])


def blockdiag_rotate(R, J):
    """``diag(R, R, ...) J``: each three rows of ``J`` rotated by ``R``."""
    return ca.vertcat(*[R @ J[r : r + 3, :] for r in range(0, J.shape[0], 3)])


@dataclass
class Inertia:
    """A spatial inertia about the base origin, base axes: the mass ``m``, the first moment
    ``h = m c`` and the rotational inertia ``I`` (3 x 3) about the origin; as a 6 x 6 in
    Plucker coordinates ``[angular; linear]``, ``[[I, [h]x], [-[h]x, m 1]]``."""

    m: object
    h: object
    I: object  # noqa: E741 (the paper's and Featherstone's symbol)

    @classmethod
    def zero(cls) -> Inertia:
        return cls(0, ca.SX.zeros(3, 1), ca.SX.zeros(3, 3))

    @classmethod
    def of_body(cls, m, c, I_c) -> Inertia:
        """Of a body of mass ``m`` centred at ``c`` with the inertia ``I_c`` about ``c``."""
        cc = ca.dot(c, c)
        return cls(m, m * c, inertia_matrix([I_c[i, j] + m * ((cc if i == j else 0) - c[i] * c[j]) for i, j in SYM]))

    def __add__(self, other: Inertia) -> Inertia:
        return Inertia(self.m + other.m, self.h + other.h, self.I + other.I)

    def times(self, V):
        """The momentum ``[n; f]`` of the motion ``V = [w; v]``."""
        w, v = V[:3], V[3:]
        return ca.vertcat(self.I @ w + ca.cross(self.h, v), self.m * v - ca.cross(self.h, w))


@dataclass
class Body:
    """One rigid body at a state, relative to the base: mass, mass centre, inertia about it
    (base axes) and the Jacobians of its mass centre's velocity and of its angular velocity
    (3, nv), both in the base frame."""

    m: object
    c: object
    inertia: object
    J_v: object
    J_w: object
    ancestors: list  # (axis, origin, index in v) of the joints that move it, base frame

    def spatial(self) -> Inertia:
        return Inertia.of_body(self.m, self.c, self.inertia)


def cross_motion(V, U):
    """``V x U`` of motion vectors ``[w; v]`` (Featherstone's ``crm``)."""
    w, v = V[:3], V[3:]
    return ca.vertcat(ca.cross(w, U[:3]), ca.cross(w, U[3:]) + ca.cross(v, U[:3]))


def cross_force(V, F):
    """``V x* F`` of a motion vector and a force ``[n; f]`` (Featherstone's ``crf``)."""
    w, v = V[:3], V[3:]
    return ca.vertcat(ca.cross(w, F[:3]) + ca.cross(v, F[3:]), ca.cross(w, F[3:]))


@dataclass
class Frame:
    """A frame at a state relative to the base: origin, axes and the Jacobians of the
    origin's velocity and of the angular velocity (3, nv), base frame."""

    x: object
    R: object
    J_v: object
    J_w: object
    ancestors: list


class Spatial:
    """The symbolic spatial robot of a structure: ``q`` (nq), ``v`` (nv), ``p`` (parameters,
    :meth:`Structure.param_names`).

    The hot functions take ``c = prepare(p)`` instead of ``p``: what depends on the numbers
    only (the rotations of the rpy angles, the axis frames and what is expressed in them)
    is computed once per model, not at every call. Kinematics are relative to the base
    (see the module's docstring); :meth:`world_point`, :meth:`world_rotation` and
    :meth:`world_jacobian` give world quantities."""

    def __init__(self, st: Structure):
        self.st, self.o = st, casadi_ops()
        self.nq, self.nv = st.nq, st.nv
        self.q, self.v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        names = st.param_names()
        self.p = ca.SX.sym("p", len(names))
        derived = self._derived({n: self.p[i] for i, n in enumerate(names)}, names)
        self.c_expr = ca.vertcat(*derived.values())
        self.c = ca.SX.sym("c", self.c_expr.numel())
        self._at, at = {}, 0
        for name, e in derived.items():
            self._at[name] = (at, e.numel())
            at += e.numel()
        self.p0, self.R0 = self.q[0:3], quat_matrix(self.q[3:7])
        self.bodies, self.hands, self.target, self.target_body = self._kinematics(self.q)

    def _derived(self, raw: dict, names: list[str]) -> dict:
        """The quantities of ``c``: every parameter (vectors whole, rpy as rotations), then
        per link its axis frame ``P`` and, in the axis frames, the constant rotation ``C``
        and offset ``r`` from the parent's axis frame, the mass centre and the inertia;
        per arm the hand frame in the last axis frame."""
        out: dict[str, object] = {}
        for n in names:  # one entry per quantity, in the order of the parameters
            base, _, _ = n.partition("[")
            if base in out or (base.endswith(".rpy") and base[:-4] + ".R" in out):
                continue
            if base.endswith(".rpy"):
                out[base[:-4] + ".R"] = rpy_matrix([raw[f"{base}[{i}]"] for i in range(3)])
            elif base.endswith(".axis"):
                a = ca.vertcat(*[raw[f"{base}[{i}]"] for i in range(3)])
                out[base] = a / ca.norm_2(a)
            elif "[" in n:
                size = sum(1 for m in names if m.startswith(base + "["))
                out[base] = ca.vertcat(*[raw[f"{base}[{i}]"] for i in range(size)])
            else:
                out[base] = raw[n]
        for k in range(len(self.st.arms)):
            P_prev = ca.SX.eye(3)
            for j in range(self.st.arms[k].n_links):
                pre = f"arm{k}.link{j}"
                P = axis_frame(out[f"{pre}.axis"])
                out[f"{pre}.P"] = P
                out[f"{pre}.C"] = P_prev.T @ out[f"{pre}.origin.R"] @ P
                out[f"{pre}.r"] = P_prev.T @ out[f"{pre}.origin.xyz"]
                out[f"{pre}.com_z"] = P.T @ out[f"{pre}.com"]
                I_z = congruence(P.T, inertia_matrix(out[f"{pre}.inertia"]))
                out[f"{pre}.inertia_z"] = ca.vertcat(*[I_z[i, j] for i, j in SYM])
                P_prev = P
            out[f"arm{k}.hand_z.R"] = P_prev.T @ out[f"arm{k}.hand.R"]
            out[f"arm{k}.hand_z.xyz"] = P_prev.T @ out[f"arm{k}.hand.xyz"]
        return {name: ca.reshape(e, e.numel(), 1) for name, e in out.items()}

    def par(self, name: str, size: int = 1):
        """A quantity of ``c``: a scalar, or a vector (``xyz``, ``com``, ``inertia``, the
        unit ``axis``)."""
        at, n = self._at[name]
        return self.c[at] if n == 1 else self.c[at : at + n]

    def mat(self, name: str):
        """A 3 x 3 quantity of ``c``: ``arm0.link1.origin.R`` (of the rpy angles), ``...C``."""
        at, _ = self._at[name]
        return ca.reshape(self.c[at : at + 9], 3, 3)

    # --- kinematics over the tree, relative to the base -----------------------------------
    def _point_jacobian(self, x, ancestors):
        """Velocity of the point ``x`` fixed to a body whose ancestor joints are
        ``ancestors`` (axis, origin, index in v): (3, nv)."""
        J = ca.horzcat(ca.SX.eye(3), -skew(x), ca.SX.zeros(3, self.nv - 6))
        for a, o, i in ancestors:
            J[:, i] = ca.cross(a, x - o)
        return J

    def _angular_jacobian(self, ancestors):
        J = ca.horzcat(ca.SX.zeros(3, 3), ca.SX.eye(3), ca.SX.zeros(3, self.nv - 6))
        for a, _, i in ancestors:
            J[:, i] = a
        return J

    def _frame(self, x, R, ancestors) -> Frame:
        return Frame(x, R, self._point_jacobian(x, ancestors), self._angular_jacobian(ancestors), ancestors)

    def _body(self, m, c, inertia, ancestors) -> Body:
        return Body(m, c, inertia, self._point_jacobian(c, ancestors), self._angular_jacobian(ancestors), ancestors)

    def _kinematics(self, q):
        """The bodies, the hand frames, the target's frame and body, from the axis
        frames ``F_i = F_{i-1} C_i Rz(q_i)`` (``F_0`` the base's axes): a joint's axis is the
        third column of its ``F``."""
        st = self.st
        zero = ca.SX.zeros(3, 1)
        bodies = [self._body(self.par("base.mass"), zero, inertia_matrix(self.par("base.inertia", 6)), [])]
        hands: dict[int, Frame] = {}
        self.joint_origins: dict[int, list] = {}
        for k in range(len(st.arms)):
            F, x, ancestors = ca.SX.eye(3), zero, []
            self.joint_origins[k] = []
            for j, qi in enumerate(st.joints(k)):
                pre = f"arm{k}.link{j}"
                x = x + F @ self.par(f"{pre}.r", 3)
                F = rotate_z(F @ self.mat(f"{pre}.C"), q[qi])
                self.joint_origins[k].append(x)
                ancestors = ancestors + [(F[:, 2], x, qi - 1)]  # v index = q index - 1 (the quaternion's 4 vs 3)
                I_w = congruence(F, inertia_matrix(self.par(f"{pre}.inertia_z", 6)))
                bodies.append(self._body(self.par(f"{pre}.mass"), x + F @ self.par(f"{pre}.com_z", 3), I_w, ancestors))
            hands[k] = self._frame(x + F @ self.par(f"arm{k}.hand_z.xyz", 3), F @ self.mat(f"arm{k}.hand_z.R"),
                                    ancestors)  # fmt: skip
        pa = st.primary
        h = hands[pa]
        R_l = h.R @ self.mat(f"arm{pa}.grip.R").T
        t = self._frame(h.x - R_l @ self.par(f"arm{pa}.grip.xyz", 3), R_l, h.ancestors)
        I_l = congruence(R_l, inertia_matrix(self.par("target.inertia", 6)))
        target = self._body(self.par("target.mass"), t.x, I_l, h.ancestors)
        return bodies, hands, t, target

    def world_point(self, x):
        return self.p0 + self.R0 @ x

    def world_rotation(self, R):
        return self.R0 @ R

    def world_jacobian(self, J):
        """Rows ``[v; w]`` (or any stack of 3-vectors) from the base's axes to the world's."""
        return blockdiag_rotate(self.R0, J)

    def _bodies(self, with_target: bool) -> list[Body]:
        return self.bodies + ([self.target_body] if with_target else [])

    def _joint_tree(self, with_target: bool):
        """Per joint (v index): its motion subspace ``[a; o x a]``, its parent joint (None:
        the base), its child joint in the arm, and the bodies attached right after it."""
        S, parent, child, attached = {}, {}, {}, {}
        for b in self._bodies(with_target):
            chain = [i for _, _, i in b.ancestors]
            for k, (a, o, i) in enumerate(b.ancestors):
                S[i] = ca.vertcat(a, ca.cross(o, a))
                parent[i] = chain[k - 1] if k else None
                if k + 1 < len(chain):
                    child[i] = chain[k + 1]
            if chain:
                attached.setdefault(chain[-1], []).append(b)
        return S, parent, child, attached

    def _backward(self, order, child, own):
        """``sum`` over each joint's subtree of ``own[joint]`` (an arm is a chain)."""
        out = {}
        for i in reversed(order):
            out[i] = own[i] + out[child[i]] if i in child else own[i]
        return out

    def q_dot(self, q, v):
        """``dq/dt`` (nq): the base origin's world velocity, the quaternion's rate, the joints'."""
        return ca.vertcat(quat_matrix(q[3:7]) @ v[0:3], quat_rate(q[3:7], v[3:6]), v[6:])

    # --- dynamics, in the base frame ---------------------------------------------------------
    def mass_matrix(self, with_target: bool = False):
        """``M(q)`` (nv, nv) by the composite-rigid-body algorithm: ``M_ij = S_j^T I^c_i S_i``
        for ``j`` an ancestor of ``i`` (``I^c_i`` the spatial inertia of what joint ``i``
        moves); the base's rates ``[v_b; w_b]`` move along ``[0, 1; 1, 0]``."""
        bodies = self._bodies(with_target)
        S, parent, child, attached = self._joint_tree(with_target)
        order = sorted(S)
        own = {i: sum((b.spatial() for b in attached.get(i, [])), Inertia.zero()) for i in order}
        Ic = self._backward(order, child, own)  # composite inertias
        total = sum((b.spatial() for b in bodies if not b.ancestors), Inertia.zero())
        total = sum((Ic[i] for i in order if parent[i] is None), total)
        M = ca.SX.zeros(self.nv, self.nv)
        M[:6, :6] = ca.vertcat(ca.horzcat(total.m * ca.SX.eye(3), -skew(total.h)), ca.horzcat(skew(total.h), total.I))
        for i in order:
            F = Ic[i].times(S[i])
            M[i, i] = ca.dot(S[i], F)
            j = parent[i]
            while j is not None:
                M[j, i] = M[i, j] = ca.dot(S[j], F)
                j = parent[j]
            M[:6, i] = ca.vertcat(F[3:], F[:3])
            M[i, :6] = M[:6, i].T
        return M

    def _drift(self, expr):
        """``d/dt expr(q)`` at ``v_dot = 0``: forward mode along ``q_dot(q, v)``."""
        return ca.jtimes(expr, self.q, self.q_dot(self.q, self.v))

    def bias(self, with_target: bool = False):
        """``h(q, v)`` (nv): the velocity terms, ``M v_dot + h = tau``, by recursive
        Newton-Euler with ``v_dot = 0`` in the inertial frame that coincides with the base
        frame now: the base's spatial acceleration is zero (a constant body twist is a
        constant spatial velocity), each joint adds ``V_parent x S_i qd_i``; body forces
        ``I A + V x* I V``, summed over what each joint moves and projected on its ``S``."""
        v = self.v
        bodies = self._bodies(with_target)
        S, parent, child, attached = self._joint_tree(with_target)
        order = sorted(S)  # parents before children (v order within an arm)
        V0, zero = ca.vertcat(v[3:6], v[0:3]), ca.SX.zeros(6, 1)
        V, A, own = {}, {}, {}
        for i in order:
            Vp, Ap = (V[parent[i]], A[parent[i]]) if parent[i] is not None else (V0, zero)
            Sq = S[i] * v[i]
            V[i], A[i] = Vp + Sq, Ap + cross_motion(Vp, Sq)
            I_i = sum((b.spatial() for b in attached.get(i, [])), Inertia.zero())
            own[i] = I_i.times(A[i]) + cross_force(V[i], I_i.times(V[i]))
        Fc = self._backward(order, child, own)
        I_0 = sum((b.spatial() for b in bodies if not b.ancestors), Inertia.zero())
        f = sum((Fc[i] for i in order if parent[i] is None), cross_force(V0, I_0.times(V0)))
        h = ca.SX.zeros(self.nv, 1)
        h[:6] = ca.vertcat(f[3:], f[:3])
        for i in order:
            h[i] = ca.dot(S[i], Fc[i])
        return h

    # --- the welds --------------------------------------------------------------------------
    def secondary(self):
        """The other gripping arms' weld residuals (6 each: position, then the rotation
        error ``vee(R_h R_d^T - R_d R_h^T)/2``) and their Jacobian ``A_w`` (c, nv), base frame."""
        e, A = [], []
        t = self.target
        for k in self.st.gripping[1:]:
            h = self.hands[k]
            R_d = t.R @ self.mat(f"arm{k}.grip.R")
            x_d = t.x + t.R @ self.par(f"arm{k}.grip.xyz", 3)
            e += [h.x - x_d, vee(h.R @ R_d.T)]
            A += [h.J_v - self._point_jacobian(x_d, t.ancestors), h.J_w - t.J_w]
        if not e:
            return ca.SX.zeros(0, 1), ca.SX.zeros(0, self.nv)
        return ca.vertcat(*e), ca.vertcat(*A)

    def basis(self, A):
        """``A^T = Q1 R1``; ``N`` (nv, n_f) an orthonormal basis of ``A v = 0``."""
        c = A.shape[0]
        if c == 0:
            return None, None, ca.SX.eye(self.nv)
        Q, R = self.o.qr(A.T)
        return Q[:, :c], R[:c, :], Q[:, c:]

    def closed_chain(self):
        """The welded system at ``(q, v)``: ``M_t``, ``h_t`` (robot + target), ``N`` (nv, n_f)
        an orthonormal basis of the welds' rates ``A_w v = 0`` and ``a_p`` (nv), the
        acceleration that holds the welds' rates at zero in the world, so that every
        admissible acceleration is ``a_p + N z`` (at states off the welds too, as a KKT
        solve in world coordinates has it)."""
        M_t, h_t = self.mass_matrix(True), self.bias(True)
        _, A = self.secondary()
        Q1, R1, N = self.basis(A)
        if Q1 is None:
            return M_t, h_t, N, ca.SX.zeros(self.nv, 1)
        Av = A @ self.v  # d/dt of the world's A_w v, in base axes: the base's rotation adds w_b x (A v)
        a_p = -Q1 @ self.o.solve_lower(R1.T, self._drift(Av) + blockdiag_rotate(skew(self.v[3:6]), Av))
        return M_t, h_t, N, a_p

    def accel(self, tau):
        """The robot's acceleration (nv) with the target welded: the null-space method on
        ``A_w`` (QR), then ``N^T M_t N`` by Cholesky (:meth:`closed_chain`)."""
        M_t, h_t, N, a_p = self.closed_chain()
        return a_p + N @ spd_solver(self.o, N.T @ M_t @ N)(N.T @ (tau - h_t - M_t @ a_p))

    def task(self, ref):
        """The task of section III in 3D (docs/controller.md, "In 3D"): ``X = [p_0; a_0; p_l;
        a_l]`` (12), the base's and the target's world positions and attitude coordinates
        ``a = 2 eps``, ``eps`` the vector part of the quaternion of ``R R_c^T`` (the turn from
        the reference attitude ``R_c``, world axes; ``a`` is the rotation vector to second
        order). ``ref`` (18): ``R_c`` of the base, then of the target, column-major.

        Returns ``X``, ``X_dot = J_X v``, ``J_X`` (12, nv), the drift ``dX = dJ_X/dt v`` (so
        that ``X_ddot = J_X v_dot + dX``) and ``cos(theta / 2)`` of both turns (the chart
        holds while they are > 0)."""
        R_0, R_l = self.R0, self.world_rotation(self.target.R)
        X, cos_half = [], []
        for p, R, R_c in ((self.p0, R_0, ref[:9]), (self.world_point(self.target.x), R_l, ref[9:])):
            R_e = R @ ca.reshape(R_c, 3, 3).T
            c = 0.5 * ca.sqrt(1 + R_e[0, 0] + R_e[1, 1] + R_e[2, 2])  # cos(theta / 2) >= 0
            X += [p, vee(R_e) / c]  # vee(R_e) = sin(theta) u, so this is 2 sin(theta / 2) u
            cos_half.append(c)
        X = ca.vertcat(*X)
        X_dot = self._drift(X)
        return X, X_dot, ca.jacobian(X_dot, self.v), self._drift(X_dot), ca.vertcat(*cos_half)

    def target_twist(self):
        """The target's twist ``[linear; angular]`` (6,), base frame."""
        return ca.vertcat(self.target.J_v @ self.v, self.target.J_w @ self.v)

    def impact(self, twist_minus):
        """Eq. 15 in 3D: ``N^T M_t N z = N^T (M v(-) + J_l^T M_l twist(-))``, ``v(+) = N z``;
        ``twist_minus`` and the twist after in the target frame ``[linear; angular]``."""
        t, tb = self.target, self.target_body
        J_l = ca.vertcat(t.J_v, t.J_w)
        M_l = ca.diagcat(tb.m * ca.SX.eye(3), tb.inertia)
        momentum = self.mass_matrix(False) @ self.v + J_l.T @ (M_l @ blockdiag_rotate(t.R, twist_minus))
        _, A = self.secondary()
        _, _, N = self.basis(A)
        v_plus = N @ spd_solver(self.o, N.T @ self.mass_matrix(True) @ N)(N.T @ momentum)
        return v_plus, blockdiag_rotate(t.R.T, J_l @ v_plus)

    def momentum(self):
        """Linear momentum and angular momentum about the world origin (world), robot + target."""
        P, L = ca.SX.zeros(3, 1), ca.SX.zeros(3, 1)  # L about the base origin, base axes
        for b in self._bodies(True):
            p = b.m * (b.J_v @ self.v)
            P, L = P + p, L + ca.cross(b.c, p) + b.inertia @ (b.J_w @ self.v)
        P_w = self.R0 @ P
        return ca.vertcat(P_w, self.R0 @ L + ca.cross(self.p0, P_w))


def control_law(st: Structure):
    """Eq. 31, 34, 38, 40's factor and 47 in 3D as one function of the sampled quantities
    (numbers in, numbers out; capture_ctrl.controller3d gives the equations).

    From the outputs of ``task`` (``M_t``, ``h_t``, ``N``, ``a_p``, ``J_X``, ``dX``):
    ``M_bar = N^T M_t N``, ``J_0 = J_X N``, ``Y = M_bar^-1 J_0^T``, ``M_X = (J_0 Y)^-1``,
    ``h_X = M_X (Y^T N^T (h_t + M_t a_p) - J_X a_p - dX)``; the task force
    ``F = scale (M_X (X_d_ddot + K_v e_dot + K_p e) + h_X) + W^T Phi + mu`` (pd: ``M_X_frozen
    (K_p e + K_v e_dot)``), ``mu = use_mu scale M_X mu_gain y``; ``b = J_0^T F`` plus, when
    ``n_f > 12``, ``(I - J_0^T M_X Y^T) N^T tau_0`` with ``tau_0 = -scale M_t (K_null_p
    e_null + K_null_v v)``; ``tau = E N (N^T E N)^-1 b``; ``g = M_X^-1 B^T P y / scale``;
    ``guard = |M_X^-1|_F |M_X|_F``, an upper bound on the condition number of ``M_X``."""
    from capture_ctrl_core.layout import law_settings_layout

    nv, nf, nx = st.nv, st.n_f, 12
    redundant = nf > nx
    layout, n_set = law_settings_layout(nv - 6, redundant=redundant, n_task=nx, spatial=True)
    o, sym = casadi_ops(), ca.SX.sym
    ins = [
        ("M_t", sym("M_t", nv, nv)),
        ("h_t", sym("h_t", nv)),
        ("N", sym("N", nv, nf)),
        ("a_p", sym("a_p", nv)),
        ("J_X", sym("J_X", nx, nv)),
        ("dX", sym("dX", nx)),
        ("y", sym("y", 2 * nx)),
        ("X_d_ddot", sym("X_d_ddot", nx)),
        ("w_phi", sym("w_phi", nx)),
        ("e_null", sym("e_null", nv)),
        ("v", sym("v", nv)),
        ("M_X_frozen", sym("M_X_frozen", nx, nx)),
        ("settings", sym("settings", n_set)),
    ]
    a = dict(ins)
    s_ = a["settings"]

    def part(name):
        off, size = layout[name]
        return s_[off : off + size]

    M_t, N, y = a["M_t"], a["N"], a["y"]
    scale, use_mu, frozen = part("scale"), part("use_mu"), part("frozen")
    J0 = a["J_X"] @ N
    Y = spd_solver(o, N.T @ M_t @ N)(J0.T)
    M_X_inv = J0 @ Y
    M_X = spd_solver(o, M_X_inv)(ca.SX.eye(nx))
    h_X = M_X @ (Y.T @ (N.T @ (a["h_t"] + M_t @ a["a_p"])) - a["J_X"] @ a["a_p"] - a["dX"])
    e, e_dot = y[:nx], y[nx:]
    u_model = (1 - frozen) * scale * (M_X @ (a["X_d_ddot"] + part("K_v") * e_dot + part("K_p") * e) + h_X) + frozen * (
        a["M_X_frozen"] @ (part("K_p") * e + part("K_v") * e_dot)
    )  # eq. 34, model part
    u_mu = use_mu * scale * (M_X @ (ca.reshape(part("mu_gain"), nx, 2 * nx) @ y))  # eq. 38
    b = J0.T @ (u_model + u_mu + a["w_phi"])
    if redundant:
        K = part("K_null")
        tau_0 = N.T @ (-scale * (M_t @ (K[0] * a["e_null"] + K[1] * a["v"])))
        b = b + tau_0 - J0.T @ (M_X @ (Y.T @ tau_0))
    EN = ca.vertcat(N[:6, :], ca.diag(part("E")) @ N[6:, :])
    tau = EN @ spd_solver(o, N.T @ EN)(b)  # eq. 47
    g = M_X_inv @ (ca.reshape(part("BtP"), nx, 2 * nx) @ y) / scale  # eq. 40: M_X_hat^-T B^T P y
    guard = ca.norm_fro(M_X_inv) * ca.norm_fro(M_X)
    return ins, [("tau", tau), ("u_model", u_model), ("u_mu", u_mu), ("g", g), ("M_X", M_X), ("guard", guard)]


def disturbance(v, d, nv: int):
    """Plant-only generalized forces (nv): a constant base wrench ``d[:6]`` (force, torque in
    the base frame) and smoothed viscous + Coulomb friction ``-b w - F_c tanh(w / v_s)`` at the
    joint rates ``w`` (the planar plant's, capture_ctrl_codegen.emit)."""
    nj = nv - 6
    w = v[6:]
    return ca.vertcat(d[:6], -d[6 : 6 + nj] * w - d[6 + nj : 6 + 2 * nj] * ca.tanh(w / d[6 + 2 * nj]))


def integrate(q, dv):
    """``q`` moved by the small rate step ``dv`` (first order; the quaternion renormalised)."""
    qt = q[3:7] + quat_rate(q[3:7], dv[3:6])
    return ca.vertcat(q[0:3] + quat_matrix(q[3:7]) @ dv[0:3], qt / ca.norm_2(qt), q[7:] + dv[6:])


def build_functions(st: Structure, prefix: str = "") -> list[ca.Function]:
    """The library of a spatial structure: primitives, the plant's right-hand side and
    step, the projection, the impact, momentum and energy, poses and Jacobians for the
    capture's inverse kinematics."""
    s = Spatial(st)
    q, v, p = s.q, s.v, s.c  # every function takes c = prepare(p) (see Spatial)
    tau = ca.SX.sym("tau", s.nv)
    funcs: list[ca.Function] = []

    def add(name, ins, outs):
        outs_cse = ca.cse([ca.densify(e) for _, e in outs])
        funcs.append(ca.Function(prefix + name, [x for _, x in ins], outs_cse, [n for n, _ in ins],
                                 [n for n, _ in outs]))  # fmt: skip

    add("prepare", [("p", s.p)], [("c", s.c_expr)])
    add("M", [("q", q), ("c", p)], [("M", s.mass_matrix(False))])
    add("bias", [("q", q), ("v", v), ("c", p)], [("bias", s.bias(False))])
    add("M_t", [("q", q), ("c", p)], [("M_t", s.mass_matrix(True))])
    qdd = s.accel(tau)
    add("accel", [("q", q), ("v", v), ("tau", tau), ("c", p)], [("v_dot", qdd)])
    tw = ca.SX.sym("twist", 6)
    v_plus, tw_plus = s.impact(tw)
    add("impact_full", [("q", q), ("v", v), ("twist", tw), ("c", p)], [("v_plus", v_plus), ("twist_plus", tw_plus)])
    ref = ca.SX.sym("ref", 18)
    X, X_dot, J_X, dX, cos_half = s.task(ref)
    M_t, h_t, N, a_p = s.closed_chain()
    add("task", [("q", q), ("v", v), ("ref", ref), ("c", p)],
        [("X", X), ("X_dot", X_dot), ("J_X", J_X), ("dX", dX), ("cos_half", cos_half), ("M_t", M_t), ("h_t", h_t),
         ("N", N), ("a_p", a_p)])  # fmt: skip
    add("control_law", *control_law(st))
    t = s.target
    add("target", [("q", q), ("v", v), ("c", p)],
        [("p_l", s.world_point(t.x)), ("R_l", s.world_rotation(t.R)),
         ("twist", blockdiag_rotate(t.R.T, s.target_twist()))])  # fmt: skip
    E = 0.5 * v.T @ s.mass_matrix(True) @ v
    add("invariants", [("q", q), ("v", v), ("c", p)], [("invariants", ca.vertcat(E, s.momentum()))])
    e, A = s.secondary()
    add("weld", [("q", q), ("c", p)], [("residual", s.world_jacobian(e)), ("A_w", s.world_jacobian(A))])
    for k in range(len(st.arms)):
        hk = s.hands[k]
        add(f"hand{k}", [("q", q), ("c", p)], [("x", s.world_point(hk.x)), ("R", s.world_rotation(hk.R)),
                                               ("J", s.world_jacobian(ca.vertcat(hk.J_v, hk.J_w)))])  # fmt: skip
    # for drawing: the base, then per arm its joint origins and hand, then the target and its axes' tips
    chain = [ca.SX.zeros(3, 1)] + [x for k in range(len(st.arms)) for x in (*s.joint_origins[k], s.hands[k].x)]
    local = ca.horzcat(*chain, t.x, *[t.x + 0.3 * t.R[:, i] for i in range(3)])
    add("points", [("q", q), ("c", p)], [("points", ca.repmat(s.p0, 1, local.shape[1]) + s.R0 @ local)])
    # the plant: the integrator (RK4) on (q, v) calling one compiled right-hand side, then the welds closed
    rhs = ca.Function(prefix + "rhs", [q, v, tau, p], ca.cse([ca.vertcat(s.q_dot(q, v), qdd)]),
                      ["q", "v", "tau", "c"], ["x_dot"])  # fmt: skip
    qn = ca.vertcat(q[0:3], q[3:7] / ca.norm_2(q[3:7]), q[7:])
    q_c = qn
    for _ in range(NEWTON_ITERATIONS):  # Gauss-Newton, least-norm steps in v
        e_k, A_k = ca.substitute([e, A], [q], [q_c])
        if A_k.shape[0]:
            Q1, R1, _ = s.basis(A_k)
            q_c = integrate(q_c, -Q1 @ s.o.solve_lower(R1.T, e_k))
    M_c, A_c = ca.substitute([s.mass_matrix(True), A], [q], [q_c])
    _, _, N = s.basis(A_c)
    v_c = N @ spd_solver(s.o, N.T @ M_c @ N)(N.T @ (M_c @ v))  # kinetic-metric projection: momenta kept
    proj = ca.Function(prefix + "project_state", [q, v, p], ca.cse([ca.vertcat(q_c, v_c)]), ["q", "v", "c"], ["x"])
    # rhs and project_state are not exported on their own: step's unit holds them, once
    nq, nv = s.nq, s.nv
    X, T, P, H = ca.MX.sym("x", nq + nv), ca.MX.sym("tau", nv), ca.MX.sym("c", p.numel()), ca.MX.sym("h")
    D = ca.MX.sym("d", st.n_dist)

    def f(y):
        return rhs(y[:nq], y[nq:], T + disturbance(y[nq:], D, nv), P)

    def project(y):
        return proj(y[:nq], y[nq:], P)

    return funcs + plant_steps(prefix, f, project, [X, T, P, H, D], ["x", "tau", "c", "h", "d"])
