"""The robot before the capture, for planning it (issue 39): a planar robot's free-floating
dynamics, the grips' residuals and rates against a target pose, and the plastic impact, as
CasADi functions of the derivation's primitives (:mod:`derive`), the parameters folded in.

The planner (:mod:`capture_ctrl.plan`) differentiates them to any order inside IPOPT; they
are not compiled: a plan builds them once (about a second for the paper's robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from capture_ctrl_core.structure import Structure

from . import composites as cx
from .derive import derive
from .emit import _Builder

__all__ = ["FreeFloating", "SpatialFreeFloating", "free_floating", "spatial_free_floating"]


@dataclass(frozen=True)
class FreeFloating:
    """The open-chain robot and its grips, at one parameter vector.

    Attributes
    ----------
    n : int
        Coordinates ``q = [x0, y0, th0, joints]``; the base (the first 3) is unactuated.
    accel : casadi.Function
        ``(q, v, tau_joints) -> v_dot``: ``M v_dot + H v = [0; tau]`` (Cholesky of M).
    grip_error : casadi.Function
        ``(q, target_pose) -> e``: each gripping hand's position and angle (wrapped) from
        its grip on the target at ``[x_l, y_l, th_l]``, 3 per gripping arm.
    grip_rate : casadi.Function
        ``(q, v, target_pose, target_rates) -> e_dot``: the time derivative of ``grip_error``
        along the robot's and the target's motion (the hands' velocity relative to the grips).
    impact : casadi.Function
        ``(q, v_pre, target_rates_pre) -> (v_post, target_rates_post)``: eq. 15 at a pose on the welds.
    accel_captured : casadi.Function
        ``(q, v) -> v_dot``: the closed chain after the capture, free (no torque; the
        null-space method of :func:`composites.accel_free`).
    inertia : casadi.Function
        ``q -> M``.
    hands : casadi.Function
        ``q -> J``: the gripping hands' Jacobian, ``[x, y, angle]`` per arm (world).
    """

    n: int
    accel: ca.Function
    grip_error: ca.Function
    grip_rate: ca.Function
    impact: ca.Function
    accel_captured: ca.Function
    inertia: ca.Function
    hands: ca.Function


def free_floating(st: Structure, p: np.ndarray) -> FreeFloating:
    """The functions of a planar robot of structure ``st`` at parameters ``p``.

    Parameters
    ----------
    st : Structure
        A planar structure.
    p : (n_p,) array
        Its parameter vector (order ``st.param_names()``).
    """
    b = _Builder(derive(st))
    n = st.n
    pv = ca.DM(np.asarray(p, dtype=float))

    def fold(expr):
        return ca.substitute(expr, b.p, pv)

    q, v, tau = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("tau", n - 3)
    pose, rates = ca.SX.sym("target_pose", 3), ca.SX.sym("target_rates", 3)
    M = fold(b.prim("M", q))
    rhs = ca.vertcat(ca.SX.zeros(3), tau) - fold(b.prim("H", q, v)) @ v
    accel = ca.Function("accel", [q, v, tau], [cx.spd_solver(b.o, M)(rhs)], ["q", "v", "tau"], ["v_dot"])
    weld = fold(b.prim("weld", q, ql=pose))
    weld_dot = ca.jacobian(weld, q) @ v + ca.jacobian(weld, pose) @ rates
    v_pre = ca.SX.sym("v_pre", n)
    v_post, rates_post = cx.impact_free(b.o, st, b.prim, q, v_pre, rates, b.mass_l)
    captured = cx.accel_free(b.o, st, b.prim, q, v, ca.SX.zeros(n), b.mass_l)
    return FreeFloating(
        n=n,
        accel=accel,
        grip_error=ca.Function("grip_error", [q, pose], [weld], ["q", "target_pose"], ["e"]),
        grip_rate=ca.Function(
            "grip_rate", [q, v, pose, rates], [weld_dot], ["q", "v", "target_pose", "target_rates"], ["e_dot"]
        ),  # fmt: skip
        impact=ca.Function(
            "impact",
            [q, v_pre, rates],
            [fold(v_post), fold(rates_post)],
            ["q", "v_pre", "target_rates_pre"],
            ["v_post", "target_rates_post"],
        ),  # fmt: skip
        accel_captured=ca.Function("accel_captured", [q, v], [fold(captured)], ["q", "v"], ["v_dot"]),
        inertia=ca.Function("inertia", [q], [M], ["q"], ["M"]),
        hands=ca.Function("hands", [q], [fold(b.prim("J", q))], ["q"], ["J"]),
    )


@dataclass(frozen=True)
class SpatialFreeFloating:
    """A spatial robot before the capture, at one parameter vector: the functions of
    :class:`FreeFloating` in 3D, the rates ``v`` as the generated library's (the base twist
    in the base frame, then the joints).

    Attributes
    ----------
    nq, nv : int
        Coordinates (the base quaternion's 4 among them) and rates; the base's 6 are unactuated.
    q_dot : casadi.Function
        ``(q, v) -> dq/dt``.
    accel : casadi.Function
        ``(q, v, tau_joints) -> v_dot``: ``M v_dot + h = [0; tau]`` (Cholesky of M).
    grip_error : casadi.Function
        ``(q, p_l, quat_l) -> e``: each gripping hand's position from its grip and its rotation
        error ``vee(R_h R_d^T)`` (world), 6 per gripping arm, the target at ``(p_l, quat_l)``.
    grip_rate : casadi.Function
        ``(q, v, p_l, quat_l, v_l, w_l) -> e_dot``: each gripping hand's velocity and angular
        velocity relative to its grip (world), the target's twist ``(v_l, w_l)`` in the world.
    impact : casadi.Function
        ``(q, v_pre, twist_pre) -> (v_post, twist_post)``: eq. 15 in 3D at a pose on the
        welds, the target's twists in its frame ``[linear; angular]``.
    accel_captured : casadi.Function
        ``(q, v) -> v_dot``: the welded chain, free.
    attitude : casadi.Function
        ``(q, quat_ref) -> a``: the base attitude's turn from ``quat_ref``, ``2 eps`` (3).
    inertia : casadi.Function
        ``q -> M`` (nv, nv), the robot alone.
    hands : casadi.Function
        ``q -> J``: the gripping hands' Jacobians ``[v; w]`` (world), stacked.
    rotation : casadi.Function
        ``quat -> R`` of a quaternion ``(x, y, z, w)``.
    quat_rate : casadi.Function
        ``(quat, w_body) -> d quat/dt``.
    """

    nq: int
    nv: int
    q_dot: ca.Function
    accel: ca.Function
    grip_error: ca.Function
    grip_rate: ca.Function
    impact: ca.Function
    accel_captured: ca.Function
    attitude: ca.Function
    inertia: ca.Function
    hands: ca.Function
    rotation: ca.Function
    quat_rate: ca.Function


def spatial_free_floating(st: Structure, p: np.ndarray) -> SpatialFreeFloating:
    """The functions of a spatial robot of structure ``st`` at parameters ``p`` (the
    CasADi tree of :mod:`spatial`, the numbers folded in).

    Parameters
    ----------
    st : Structure
        A spatial structure.
    p : (n_p,) array
        Its parameter vector (order ``st.param_names()``).
    """
    from .spatial import Spatial, quat_matrix, quat_rate, vee

    s = Spatial(st)
    c = ca.Function("prepare", [s.p], [s.c_expr])(ca.DM(np.asarray(p, dtype=float)))

    def fold(expr):
        return ca.substitute(expr, s.c, c)

    q, v, nv = s.q, s.v, s.nv
    tau = ca.SX.sym("tau", nv - 6)
    M = fold(s.mass_matrix(False))
    v_dot = cx.spd_solver(s.o, M)(ca.vertcat(ca.SX.zeros(6), tau) - fold(s.bias(False)))
    p_l, quat_l, v_l, w_l = (ca.SX.sym(n, k) for n, k in (("p_l", 3), ("quat_l", 4), ("v_l", 3), ("w_l", 3)))
    R_l = quat_matrix(quat_l)
    e, e_dot, J = [], [], []
    for k in st.gripping:
        h = s.hands[k]
        x_h, R_h = s.world_point(h.x), s.world_rotation(h.R)
        J.append(s.world_jacobian(ca.vertcat(h.J_v, h.J_w)))
        twist = J[-1] @ v
        x_d, R_d = p_l + R_l @ s.par(f"arm{k}.grip.xyz", 3), R_l @ s.mat(f"arm{k}.grip.R")
        e += [x_h - x_d, vee(R_h @ R_d.T)]
        e_dot += [twist[:3] - v_l - ca.cross(w_l, x_d - p_l), twist[3:] - w_l]
    tw_pre = ca.SX.sym("twist_pre", 6)
    v_post, tw_post = s.impact(tw_pre)
    q_ref = ca.SX.sym("quat_ref", 4)
    turn = quat_matrix(q[3:7]) @ quat_matrix(q_ref).T
    half = 0.5 * ca.sqrt(1 + turn[0, 0] + turn[1, 1] + turn[2, 2])  # cos of half the turn
    return SpatialFreeFloating(
        nq=s.nq,
        nv=nv,
        q_dot=ca.Function("q_dot", [q, v], [s.q_dot(q, v)], ["q", "v"], ["q_dot"]),
        accel=ca.Function("accel", [q, v, tau], [v_dot], ["q", "v", "tau"], ["v_dot"]),
        grip_error=ca.Function("grip_error", [q, p_l, quat_l], [fold(ca.vertcat(*e))], ["q", "p_l", "quat_l"], ["e"]),
        grip_rate=ca.Function(
            "grip_rate",
            [q, v, p_l, quat_l, v_l, w_l],
            [fold(ca.vertcat(*e_dot))],
            ["q", "v", "p_l", "quat_l", "v_l", "w_l"],
            ["e_dot"],
        ),  # fmt: skip
        impact=ca.Function(
            "impact",
            [q, v, tw_pre],
            [fold(v_post), fold(tw_post)],
            ["q", "v_pre", "twist_pre"],
            ["v_post", "twist_post"],
        ),  # fmt: skip
        accel_captured=ca.Function(
            "accel_captured", [q, v], [fold(s.accel(ca.SX.zeros(nv)))], ["q", "v"], ["v_dot"]
        ),  # fmt: skip
        attitude=ca.Function("attitude", [q, q_ref], [vee(turn) / half], ["q", "quat_ref"], ["a"]),
        inertia=ca.Function("inertia", [q], [M], ["q"], ["M"]),
        hands=ca.Function("hands", [q], [fold(ca.vertcat(*J))], ["q"], ["J"]),
        rotation=ca.Function("rotation", [quat_l], [R_l], ["quat"], ["R"]),
        quat_rate=ca.Function("quat_rate", [quat_l, w_l], [quat_rate(quat_l, w_l)], ["quat", "w"], ["quat_dot"]),
    )
