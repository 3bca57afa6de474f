"""Independent references: the same robot built in Pinocchio, nothing shared with codegen/.

Pinocchio gets the robot from its geometry alone (joints, bodies, frames); the
closed-chain reference is the projection of the 12-coordinate system (robot + load)
onto the velocities that satisfy the six weld constraints, with the constraint Jacobian
and its drift taken from Pinocchio's frame kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from capture_ctrl import Params
from capture_ctrl.capture import arm_ik

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _inertia(mass: float, com_x: float, izz: float) -> pin.Inertia:
    # Ixx, Iyy never act in planar motion; any positive value does.
    return pin.Inertia(mass, np.array([com_x, 0.0, 0.0]), np.diag([1.0, 1.0, izz]))


def _planar_root(model: pin.Model, name: str) -> int:
    jx = model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), name + "_x")
    jy = model.addJoint(jx, pin.JointModelPY(), pin.SE3.Identity(), name + "_y")
    return model.addJoint(jy, pin.JointModelRZ(), pin.SE3.Identity(), name + "_th")


def _at(x: float, y: float) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array([x, y, 0.0]))


@dataclass
class PinSystem:
    """Robot (9 dofs) followed by the load (3 dofs) in one Pinocchio model."""

    model: pin.Model
    data: pin.Data
    frames: dict[str, int]


def build(P: Params, with_load: bool = True) -> PinSystem:
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    base = _planar_root(model, "base")
    model.appendBodyToJoint(base, _inertia(P.m0, 0.0, P.I0), pin.SE3.Identity())
    frames = {}
    for arm, psi, links in (
        ("L", P.psi1, [(P.m1, P.I1, P.l1), (P.m2, P.I2, P.l2), (P.m3, P.I3, P.l3)]),
        ("R", P.psi2, [(P.m4, P.I4, P.l4), (P.m5, P.I5, P.l5), (P.m6, P.I6, P.l6)]),
    ):
        parent, placement = base, _at(P.d0 * math.cos(psi), P.d0 * math.sin(psi))
        for i, (m, inertia, length) in enumerate(links):
            parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"{arm}{i + 1}")
            model.appendBodyToJoint(parent, _inertia(m, length / 2, inertia), pin.SE3.Identity())
            placement = _at(length, 0.0)
        frames["b_" + arm] = model.addFrame(pin.Frame("b_" + arm, parent, placement, pin.FrameType.OP_FRAME))
    if with_load:
        load = _planar_root(model, "load")
        model.appendBodyToJoint(load, _inertia(P.m_l, 0.0, P.I_l), pin.SE3.Identity())
        frames["bp_L"] = model.addFrame(pin.Frame("bp_L", load, _at(-P.d_L, 0.0), pin.FrameType.OP_FRAME))
        frames["bp_R"] = model.addFrame(pin.Frame("bp_R", load, _at(P.d_R, 0.0), pin.FrameType.OP_FRAME))
    return PinSystem(model, model.createData(), frames)


def mass_matrix(sys: PinSystem, q) -> np.ndarray:
    M = pin.crba(sys.model, sys.data, np.asarray(q, float))
    return np.triu(M) + np.triu(M, 1).T


def nonlinear(sys: PinSystem, q, v) -> np.ndarray:
    """Coriolis and centrifugal generalized forces (no gravity): RNEA at zero acceleration."""
    return pin.rnea(sys.model, sys.data, np.asarray(q, float), np.asarray(v, float), np.zeros(sys.model.nv))


def frame_pose(sys: PinSystem, q, name: str) -> tuple[np.ndarray, float]:
    pin.forwardKinematics(sys.model, sys.data, np.asarray(q, float))
    pin.updateFramePlacements(sys.model, sys.data)
    M = sys.data.oMf[sys.frames[name]]
    return M.translation[:2].copy(), math.atan2(M.rotation[1, 0], M.rotation[0, 0])


def weld_residual(sys: PinSystem, P: Params, q12) -> np.ndarray:
    out = []
    th_l = q12[11]
    for arm, alpha in (("L", P.alpha_L), ("R", P.alpha_R)):
        b, phi = frame_pose(sys, q12, "b_" + arm)
        bp, _ = frame_pose(sys, q12, "bp_" + arm)
        d = phi - th_l - alpha
        out += [*(b - bp), math.atan2(math.sin(d), math.cos(d))]
    return np.array(out)


def _planar_rows(J6: np.ndarray) -> np.ndarray:
    return J6[[0, 1, 5], :]


def constraint_jacobian(sys: PinSystem, q12, v12=None):
    """Weld constraint Jacobian A (6, 12) and its drift ``A_dot v`` (6,)."""
    q12 = np.asarray(q12, float)
    v12 = np.zeros(12) if v12 is None else np.asarray(v12, float)
    pin.computeJointJacobians(sys.model, sys.data, q12)
    pin.forwardKinematics(sys.model, sys.data, q12, v12, np.zeros(12))
    pin.updateFramePlacements(sys.model, sys.data)
    rows, drift = [], []
    for arm in ("L", "R"):
        Jb = _planar_rows(pin.getFrameJacobian(sys.model, sys.data, sys.frames["b_" + arm], LWA))
        Jp = _planar_rows(pin.getFrameJacobian(sys.model, sys.data, sys.frames["bp_" + arm], LWA))
        rows.append(Jb - Jp)
        ab = pin.getFrameClassicalAcceleration(sys.model, sys.data, sys.frames["b_" + arm], LWA)
        ap = pin.getFrameClassicalAcceleration(sys.model, sys.data, sys.frames["bp_" + arm], LWA)
        drift += [*(ab.linear[:2] - ap.linear[:2]), ab.angular[2] - ap.angular[2]]
    return np.vstack(rows), np.array(drift)


@dataclass
class Projection:
    """Closed-chain reference at one state: ``T`` spans the admissible velocities with
    ``qf_dot`` as coordinates; ``M_bar = T^T M T``, ``h_bar = T^T (M w + C v)``."""

    T: np.ndarray  # (12, 6)
    v: np.ndarray  # (12,) all rates
    M_bar: np.ndarray  # (6, 6)
    h_bar: np.ndarray  # (6,) = H_bar qf_dot


def projection(sys: PinSystem, q12, qfd) -> Projection:
    A, _ = constraint_jacobian(sys, q12)
    A_f, A_r = A[:, :6], A[:, 6:]
    T = np.vstack([np.eye(6), -np.linalg.solve(A_r, A_f)])
    v = T @ qfd
    _, drift = constraint_jacobian(sys, q12, v)
    w = np.concatenate([np.zeros(6), np.linalg.solve(A_r, -drift)])
    M = mass_matrix(sys, q12)
    return Projection(T=T, v=v, M_bar=T.T @ M @ T, h_bar=T.T @ (M @ w + nonlinear(sys, q12, v)))


def weld_state(sys: PinSystem, P: Params, q_f) -> np.ndarray:
    """Complete ``q_f`` (6,) to a 12-vector on the weld manifold: load pose from the left
    hand (Pinocchio frames), right arm by inverse kinematics to its touch point."""
    q_f = np.asarray(q_f, float)
    q12 = np.concatenate([q_f, np.zeros(6)])
    b_L, phi3 = frame_pose(sys, q12, "b_L")
    th_l = phi3 - P.alpha_L
    c, s = math.cos(th_l), math.sin(th_l)
    p_l = b_L - np.array([[c, -s], [s, c]]) @ np.array([-P.d_L, 0.0])
    hand = p_l + np.array([[c, -s], [s, c]]) @ np.array([P.d_R, 0.0])
    x0, y0, th0 = q_f[:3]
    shoulder = np.array([x0, y0]) + P.d0 * np.array([math.cos(th0 + P.psi2), math.sin(th0 + P.psi2)])
    th_R = arm_ik("right", shoulder, th0, hand, th_l + P.alpha_R, (P.l4, P.l5, P.l6), 1.0)
    return np.concatenate([q_f, th_R, p_l, [th_l]])
