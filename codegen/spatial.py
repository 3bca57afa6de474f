"""The spatial (3D) floating-base robot: kinematics over the tree, Kane's equations, the
welds, the impact and the step, as CasADi SX expressions (docs/model.md, "Spatial robots").

Conventions (Pinocchio's free flyer): ``q = [p_0 (world), quaternion (x, y, z, w), joint
angles]``, ``v = [linear velocity of the base frame origin, angular velocity, both in the
base frame, joint rates]``. The base frame sits at the base's mass centre. Joint frame
``T_i = T_{i-1} T(origin_i) Rot(axis_i, q_i)``; a link's mass centre and inertia are in
its joint frame; the hand frame is ``T_last T(hand)``; a gripping arm's weld makes its
hand frame ``T_l T(grip)``, ``T_l`` the target frame (at its mass centre). The first
gripping arm carries the target; each other one adds six weld equations.

Why no SymPy Lagrangian here: the energy of two 6-joint arms on a free base does not
expand in reasonable time. Each body's velocity is written once as a Jacobian product
(``v_c = J_v v``, ``omega = J_w v``: the columns are ``a_j x (c - o_j)`` and ``a_j`` of its
ancestor joints), and the equations of motion are Kane's,
``sum_b J_v^T m (J_v v_dot + J_v_dot v) + J_w^T (I (J_w v_dot + J_w_dot v) + w x I w) =
tau``, with the drift ``J_dot v`` by forward-mode differentiation along ``q_dot(q, v)``.
The checks are an independent engine (Pinocchio) built from the same description.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from capture_ctrl_core.structure import Structure

from .composites import casadi_ops, spd_solver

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


def unit_axis_angle(u, angle):
    """Rotation by ``angle`` about the unit axis ``u``: ``cos I + sin [u]x + (1 - cos) u u^T``."""
    c, s = ca.cos(angle), ca.sin(angle)
    return c * ca.SX.eye(3) + s * skew(u) + (1 - c) * (u @ u.T)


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


def inertia_matrix(I6):
    """``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` as a symmetric 3 x 3 tensor."""
    return ca.vertcat(ca.horzcat(I6[0], I6[3], I6[4]), ca.horzcat(I6[3], I6[1], I6[5]),
                      ca.horzcat(I6[4], I6[5], I6[2]))  # fmt: skip


def vee(S):
    """The axial vector of the skew part of ``S``."""
    return 0.5 * ca.vertcat(S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1])


@dataclass
class Body:
    """One rigid body at a state: mass, mass centre (world), inertia (world axes) and the
    Jacobians of its mass centre's velocity and of its angular velocity (3, nv)."""

    m: object
    c: object
    inertia: object
    J_v: object
    J_w: object
    ancestors: list  # (world axis, world origin, index in v) of the joints that move it

    def spatial_inertia(self):
        """6 x 6 about the world origin, Plucker coordinates ``[angular; linear]``."""
        cx = skew(self.c)
        return ca.vertcat(ca.horzcat(self.inertia - self.m * (cx @ cx), self.m * cx),
                          ca.horzcat(-self.m * cx, self.m * ca.SX.eye(3)))  # fmt: skip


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
    """A frame at a state: origin, axes (world) and the Jacobians of the origin's velocity
    and of the angular velocity (3, nv)."""

    x: object
    R: object
    J_v: object
    J_w: object


class Spatial:
    """The symbolic spatial robot of a structure: ``q`` (nq), ``v`` (nv), ``p`` (parameters,
    :meth:`Structure.param_names`).

    The hot functions take ``c = prepare(p)`` instead of ``p``: what depends on the numbers
    only (the rotations of the rpy angles, the unit joint axes) is computed once per model,
    not at every call."""

    def __init__(self, st: Structure):
        self.st, self.o = st, casadi_ops()
        self.nq, self.nv = st.nq, st.nv
        self.q, self.v = ca.SX.sym("q", self.nq), ca.SX.sym("v", self.nv)
        names = st.param_names()
        self.p = ca.SX.sym("p", len(names))
        raw = {n: self.p[i] for i, n in enumerate(names)}
        derived: dict[str, object] = {}
        for n in names:  # one entry per quantity, in the order of the parameters
            base, _, _ = n.partition("[")
            if base in derived:
                continue
            if base.endswith(".rpy"):
                derived[base[:-4] + ".R"] = ca.reshape(rpy_matrix([raw[f"{base}[{i}]"] for i in range(3)]), 9, 1)
            elif base.endswith(".axis"):
                a = ca.vertcat(*[raw[f"{base}[{i}]"] for i in range(3)])
                derived[base] = a / ca.norm_2(a)
            elif "[" in n:
                size = sum(1 for m in names if m.startswith(base + "["))
                derived[base] = ca.vertcat(*[raw[f"{base}[{i}]"] for i in range(size)])
            else:
                derived[base] = raw[n]
        self.c_expr = ca.vertcat(*derived.values())
        self.c = ca.SX.sym("c", self.c_expr.numel())
        self._at, at = {}, 0
        for name, e in derived.items():
            self._at[name] = (at, e.numel())
            at += e.numel()
        self.bodies, self.hands, self.target = self._kinematics(self.q)

    def par(self, name: str, size: int = 1):
        """A quantity of ``c``: a scalar, or a vector (``xyz``, ``com``, ``inertia``, the
        unit ``axis``)."""
        at, n = self._at[name]
        return self.c[at] if n == 1 else self.c[at : at + n]

    def rot(self, name: str):
        """The rotation of the rpy angles of ``name`` (``arm0.link1.origin``, ``arm0.hand``, ...)."""
        at, _ = self._at[name + ".R"]
        return ca.reshape(self.c[at : at + 9], 3, 3)

    # --- kinematics over the tree ---------------------------------------------------------
    def _point_jacobian(self, x, ancestors):
        """Velocity of the point ``x`` fixed to a body whose ancestor joints are
        ``ancestors`` (world axis, world origin, index in v): (3, nv)."""
        cols = [self.R0, -skew(x - self.p0) @ self.R0]
        J = ca.horzcat(*cols, ca.SX.zeros(3, self.nv - 6))
        for a, o, i in ancestors:
            J[:, i] = ca.cross(a, x - o)
        return J

    def _angular_jacobian(self, ancestors):
        J = ca.horzcat(ca.SX.zeros(3, 3), self.R0, ca.SX.zeros(3, self.nv - 6))
        for a, _, i in ancestors:
            J[:, i] = a
        return J

    def _frame(self, x, R, ancestors) -> Frame:
        return Frame(x, R, self._point_jacobian(x, ancestors), self._angular_jacobian(ancestors))

    def _kinematics(self, q):
        st = self.st
        self.p0, self.R0 = q[0:3], quat_matrix(q[3:7])
        I_0 = self.R0 @ inertia_matrix(self.par("base.inertia", 6)) @ self.R0.T
        J0_v, J0_w = self._point_jacobian(self.p0, []), self._angular_jacobian([])
        bodies = [Body(self.par("base.mass"), self.p0, I_0, J0_v, J0_w, [])]
        hands: dict[int, Frame] = {}
        self.joint_origins: dict[int, list] = {}
        for k in range(len(st.arms)):
            x, R, ancestors = self.p0, self.R0, []
            self.joint_origins[k] = []
            for j, qi in enumerate(st.joints(k)):
                pre = f"arm{k}.link{j}"
                R_o = R @ self.rot(f"{pre}.origin")
                o = x + R @ self.par(f"{pre}.origin.xyz", 3)
                u = self.par(f"{pre}.axis", 3)  # unit
                a = R_o @ u
                R = R_o @ unit_axis_angle(u, q[qi])
                x = o
                self.joint_origins[k].append(o)
                ancestors = ancestors + [(a, o, qi - 1)]  # v index = q index - 1 (the quaternion's 4 vs 3)
                c = x + R @ self.par(f"{pre}.com", 3)
                I_w = R @ inertia_matrix(self.par(f"{pre}.inertia", 6)) @ R.T
                bodies.append(Body(self.par(f"{pre}.mass"), c, I_w, self._point_jacobian(c, ancestors),
                                   self._angular_jacobian(ancestors), ancestors))  # fmt: skip
            R_h = R @ self.rot(f"arm{k}.hand")
            hands[k] = self._frame(x + R @ self.par(f"arm{k}.hand.xyz", 3), R_h, ancestors)
            hands[k].ancestors = ancestors
        pa = st.primary
        h = hands[pa]
        R_g, x_g = self.rot(f"arm{pa}.grip"), self.par(f"arm{pa}.grip.xyz", 3)
        R_l = h.R @ R_g.T
        p_l = h.x - R_l @ x_g
        target = self._frame(p_l, R_l, h.ancestors)
        target.m = self.par("target.mass")
        target.inertia = R_l @ inertia_matrix(self.par("target.inertia", 6)) @ R_l.T
        self.target_body = Body(target.m, p_l, target.inertia, target.J_v, target.J_w, h.ancestors)
        # the base's motion subspace: v = [v_b; w_b] (base frame) -> [w; v_O] about the world origin
        self.S_base = ca.vertcat(ca.horzcat(ca.SX.zeros(3, 3), self.R0), ca.horzcat(self.R0, skew(self.p0) @ self.R0))
        return bodies, hands, target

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

    # --- dynamics ------------------------------------------------------------------------------
    def mass_matrix(self, with_target: bool = False):
        """``M(q)`` (nv, nv) by the composite-rigid-body algorithm in world Plucker
        coordinates: ``M_ij = S_j^T I^c_i S_i`` for ``j`` an ancestor of ``i`` (``I^c_i`` the
        spatial inertia of what joint ``i`` moves), the base's block through ``S_base``."""
        bodies = self._bodies(with_target)
        S, parent, child, attached = self._joint_tree(with_target)
        order = sorted(S)
        own = {i: sum((b.spatial_inertia() for b in attached.get(i, [])), ca.SX.zeros(6, 6)) for i in order}
        Ic = self._backward(order, child, own)  # composite inertias
        total = sum((b.spatial_inertia() for b in bodies if not b.ancestors), ca.SX.zeros(6, 6))
        total += sum((Ic[i] for i in order if parent[i] is None), ca.SX.zeros(6, 6))
        M = ca.SX.zeros(self.nv, self.nv)
        M[:6, :6] = self.S_base.T @ total @ self.S_base
        for i in order:
            F = Ic[i] @ S[i]
            M[i, i] = S[i].T @ F
            j = parent[i]
            while j is not None:
                M[j, i] = S[j].T @ F
                M[i, j] = M[j, i]
                j = parent[j]
            M[:6, i] = self.S_base.T @ F
            M[i, :6] = M[:6, i].T
        return M

    def _drift(self, expr):
        """``d/dt expr(q)`` at ``v_dot = 0``: forward mode along ``q_dot(q, v)``."""
        return ca.jtimes(expr, self.q, self.q_dot(self.q, self.v))

    def bias(self, with_target: bool = False):
        """``h(q, v)`` (nv): the velocity terms, ``M v_dot + h = tau``, by recursive
        Newton-Euler in world Plucker coordinates with ``v_dot = 0``: the base's spatial
        acceleration is zero (a constant body twist is a constant spatial velocity), each
        joint adds ``V_i x S_i qd_i``; body forces ``I A + V x* I V``, summed over what each
        joint moves and projected on its ``S``."""
        v = self.v
        bodies = self._bodies(with_target)
        S, parent, child, attached = self._joint_tree(with_target)
        order = sorted(S)  # parents before children (v order within an arm)
        V0, zero = self.S_base @ v[:6], ca.SX.zeros(6, 1)
        V, A, own = {}, {}, {}
        for i in order:
            Vp, Ap = (V[parent[i]], A[parent[i]]) if parent[i] is not None else (V0, zero)
            V[i] = Vp + S[i] * v[i]
            A[i] = Ap + cross_motion(V[i], S[i] * v[i])
            I_i = sum((b.spatial_inertia() for b in attached.get(i, [])), ca.SX.zeros(6, 6))
            own[i] = I_i @ A[i] + cross_force(V[i], I_i @ V[i])
        Fc = self._backward(order, child, own)
        I_0 = sum((b.spatial_inertia() for b in bodies if not b.ancestors), ca.SX.zeros(6, 6))
        f_total = cross_force(V0, I_0 @ V0) + sum((Fc[i] for i in order if parent[i] is None), zero)
        h = ca.SX.zeros(self.nv, 1)
        h[:6] = self.S_base.T @ f_total
        for i in order:
            h[i] = S[i].T @ Fc[i]
        return h

    # --- the welds --------------------------------------------------------------------------
    def secondary(self):
        """The other gripping arms' weld residuals (6 each: position, then the rotation
        error ``vee(R_h R_d^T - R_d R_h^T)/2``, world) and their Jacobian ``A_w`` (c, nv)."""
        e, A = [], []
        t, pa = self.target, self.st.primary
        for k in self.st.gripping[1:]:
            h = self.hands[k]
            R_d = t.R @ self.rot(f"arm{k}.grip")
            x_d = t.x + t.R @ self.par(f"arm{k}.grip.xyz", 3)
            e += [h.x - x_d, vee(h.R @ R_d.T)]
            J_d = self._point_jacobian(x_d, self.hands[pa].ancestors)
            A += [h.J_v - J_d, h.J_w - t.J_w]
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

    def accel(self, tau):
        """The robot's acceleration (nv) with the target welded: the null-space method on
        ``A_w`` (QR), then ``N^T M_t N`` by Cholesky."""
        o = self.o
        M_t, h_t = self.mass_matrix(True), self.bias(True)
        _, A = self.secondary()
        Q1, R1, N = self.basis(A)
        rhs = tau - h_t
        if Q1 is not None:
            a_p = -Q1 @ o.solve_lower(R1.T, self._drift(A @ self.v))
            rhs = rhs - M_t @ a_p
        else:
            a_p = ca.SX.zeros(self.nv, 1)
        return a_p + N @ spd_solver(o, N.T @ M_t @ N)(N.T @ rhs)

    def target_twist_world(self):
        return ca.vertcat(self.target.J_v @ self.v, self.target.J_w @ self.v)

    def impact(self, twist_minus):
        """Eq. 15 in 3D: ``N^T M_t N z = N^T (M v(-) + J_l^T M_l twist(-))``, ``v(+) = N z``;
        ``twist_minus`` and the twist after in the target frame ``[linear; angular]``."""
        t = self.target
        J_l = ca.vertcat(t.J_v, t.J_w)
        M_l = ca.diagcat(t.m * ca.SX.eye(3), t.inertia)
        tw_w = ca.vertcat(t.R @ twist_minus[:3], t.R @ twist_minus[3:])
        momentum = self.mass_matrix(False) @ self.v + J_l.T @ (M_l @ tw_w)
        _, A = self.secondary()
        _, _, N = self.basis(A)
        v_plus = N @ spd_solver(self.o, N.T @ self.mass_matrix(True) @ N)(N.T @ momentum)
        after = J_l @ v_plus
        return v_plus, ca.vertcat(t.R.T @ after[:3], t.R.T @ after[3:])

    def momentum(self):
        """Linear momentum and angular momentum about the world origin (world), robot + target."""
        P, L = ca.SX.zeros(3, 1), ca.SX.zeros(3, 1)
        for b in self.bodies + [self.target]:
            vc = b.m * (b.J_v @ self.v)
            P += vc
            L += ca.cross(b.c if hasattr(b, "c") else b.x, vc) + b.inertia @ (b.J_w @ self.v)
        return ca.vertcat(P, L)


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
    M, h = s.mass_matrix(False), s.bias(False)
    add("M", [("q", q), ("c", p)], [("M", M)])
    add("bias", [("q", q), ("v", v), ("c", p)], [("bias", h)])
    add("M_t", [("q", q), ("c", p)], [("M_t", s.mass_matrix(True))])
    qdd = s.accel(tau)
    add("accel", [("q", q), ("v", v), ("tau", tau), ("c", p)], [("v_dot", qdd)])
    tw = ca.SX.sym("twist", 6)
    v_plus, tw_plus = s.impact(tw)
    add("impact_full", [("q", q), ("v", v), ("twist", tw), ("c", p)], [("v_plus", v_plus), ("twist_plus", tw_plus)])
    t = s.target
    twist_w = s.target_twist_world()
    add("target", [("q", q), ("v", v), ("c", p)],
        [("p_l", t.x), ("R_l", t.R), ("twist", ca.vertcat(t.R.T @ twist_w[:3], t.R.T @ twist_w[3:]))])  # fmt: skip
    E = 0.5 * v.T @ s.mass_matrix(True) @ v
    add("invariants", [("q", q), ("v", v), ("c", p)], [("invariants", ca.vertcat(E, s.momentum()))])
    e, A = s.secondary()
    add("weld", [("q", q), ("c", p)], [("residual", e), ("A_w", A)])
    for k in range(len(st.arms)):
        hk = s.hands[k]
        add(f"hand{k}", [("q", q), ("c", p)], [("x", hk.x), ("R", hk.R), ("J", ca.vertcat(hk.J_v, hk.J_w))])
    # for drawing: the base, then per arm its joint origins and hand, then the target and its axes' tips
    chain = [s.p0] + [x for k in range(len(st.arms)) for x in (*s.joint_origins[k], s.hands[k].x)]
    points = ca.horzcat(*chain, t.x, *[t.x + 0.3 * t.R[:, i] for i in range(3)])
    add("points", [("q", q), ("c", p)], [("points", points)])

    # the plant: RK4 on (q, v) calling one compiled right-hand side, then the welds closed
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
    funcs += [rhs, proj]
    nq, nv = s.nq, s.nv
    X, T, P, H = ca.MX.sym("x", nq + nv), ca.MX.sym("tau", nv), ca.MX.sym("c", p.numel()), ca.MX.sym("h")

    def f(y):
        return rhs(y[:nq], y[nq:], T, P)

    k1 = f(X)
    k2 = f(X + H / 2 * k1)
    k3 = f(X + H / 2 * k2)
    k4 = f(X + H * k3)
    Y = X + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    funcs.append(ca.Function(prefix + "step", [X, T, P, H], [proj(Y[:nq], Y[nq:], P)], ["x", "tau", "c", "h"],
                             ["x_next"]))  # fmt: skip
    return funcs
