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

__all__ = ["FreeFloating", "free_floating"]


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
