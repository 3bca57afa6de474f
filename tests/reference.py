"""Independent references: the robot built in Pinocchio, nothing shared with codegen/.

Pinocchio gets the robot (any :class:`capture_ctrl.Robot`) from its geometry alone
(joints, bodies, frames), followed by the target as a free planar body. The closed-chain
references are (a) the projection of the full system onto the velocities that satisfy
the weld constraints, with the constraint Jacobian and its drift from Pinocchio's frame
kinematics, and (b) the KKT system of the constrained dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from capture_ctrl import Params, Robot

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
    """Robot (n dofs) followed by the load (3 dofs) in one Pinocchio model."""

    robot: Robot
    model: pin.Model
    data: pin.Data
    frames: dict[str, int]

    @property
    def n(self) -> int:
        return self.robot.n


def build(robot: Robot | Params, with_load: bool = True) -> PinSystem:
    robot = robot if isinstance(robot, Robot) else Robot.from_params(robot)
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    base = _planar_root(model, "base")
    model.appendBodyToJoint(base, _inertia(robot.base_mass, 0.0, robot.base_inertia), pin.SE3.Identity())
    frames = {}
    for k, arm in enumerate(robot.arms):
        parent, placement = base, _at(arm.d * math.cos(arm.psi), arm.d * math.sin(arm.psi))
        for j, link in enumerate(arm.links):
            parent = model.addJoint(parent, pin.JointModelRZ(), placement, f"a{k}_{j}")
            model.appendBodyToJoint(
                parent, _inertia(link.mass, link.com * link.length, link.inertia), pin.SE3.Identity()
            )
            placement = _at(link.length, 0.0)
        frames[f"tip{k}"] = model.addFrame(pin.Frame(f"tip{k}", parent, placement, pin.FrameType.OP_FRAME))
    if with_load:
        load = _planar_root(model, "load")
        model.appendBodyToJoint(load, _inertia(robot.target_mass, 0.0, robot.target_inertia), pin.SE3.Identity())
        for k, arm in enumerate(robot.arms):
            if arm.grip:
                frames[f"touch{k}"] = model.addFrame(pin.Frame(f"touch{k}", load, _at(arm.grip.x, arm.grip.y),
                                                               pin.FrameType.OP_FRAME))  # fmt: skip
    return PinSystem(robot, model, model.createData(), frames)


def gripping(sys: PinSystem) -> list[int]:
    return [k for k, a in enumerate(sys.robot.arms) if a.grip]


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


def weld_residual(sys: PinSystem, robot_or_params, q_full) -> np.ndarray:
    """Every grip's residual ``[tip - touch; angle - th_l - alpha (wrapped)]``."""
    out = []
    th_l = q_full[-1]
    for k in gripping(sys):
        b, phi = frame_pose(sys, q_full, f"tip{k}")
        bp, _ = frame_pose(sys, q_full, f"touch{k}")
        d = phi - th_l - sys.robot.arms[k].grip.alpha
        out += [*(b - bp), math.atan2(math.sin(d), math.cos(d))]
    return np.array(out)


def _planar_rows(J6: np.ndarray) -> np.ndarray:
    return J6[[0, 1, 5], :]


def constraint_jacobian(sys: PinSystem, q_full, v_full=None):
    """Weld constraint Jacobian A (3g, n + 3) and its drift ``A_dot v`` (3g,)."""
    q_full = np.asarray(q_full, float)
    nv = sys.model.nv
    v_full = np.zeros(nv) if v_full is None else np.asarray(v_full, float)
    pin.computeJointJacobians(sys.model, sys.data, q_full)
    pin.forwardKinematics(sys.model, sys.data, q_full, v_full, np.zeros(nv))
    pin.updateFramePlacements(sys.model, sys.data)
    rows, drift = [], []
    for k in gripping(sys):
        Jb = _planar_rows(pin.getFrameJacobian(sys.model, sys.data, sys.frames[f"tip{k}"], LWA))
        Jp = _planar_rows(pin.getFrameJacobian(sys.model, sys.data, sys.frames[f"touch{k}"], LWA))
        rows.append(Jb - Jp)
        ab = pin.getFrameClassicalAcceleration(sys.model, sys.data, sys.frames[f"tip{k}"], LWA)
        ap = pin.getFrameClassicalAcceleration(sys.model, sys.data, sys.frames[f"touch{k}"], LWA)
        drift += [*(ab.linear[:2] - ap.linear[:2]), ab.angular[2] - ap.angular[2]]
    return np.vstack(rows), np.array(drift)


@dataclass
class Projection:
    """Closed-chain reference at one state: ``T`` spans the admissible velocities with
    ``qf_dot`` as coordinates; ``M_bar = T^T M T``, ``h_bar = T^T (M w + C v)``."""

    T: np.ndarray  # (n + 3, n_f)
    v: np.ndarray  # (n + 3,) all rates
    M_bar: np.ndarray  # (n_f, n_f)
    h_bar: np.ndarray  # (n_f,) = H_bar qf_dot


def projection(sys: PinSystem, q_full, qfd, independent=None) -> Projection:
    """``independent``: the robot coordinates that are the chain's q_f (default: the
    paper's first six)."""
    nv = sys.model.nv
    f = list(independent if independent is not None else range(6))
    r = [i for i in range(nv) if i not in f]
    A, _ = constraint_jacobian(sys, q_full)
    T = np.zeros((nv, len(f)))
    T[f] = np.eye(len(f))
    T[r] = -np.linalg.solve(A[:, r], A[:, f])
    v = T @ qfd
    _, drift = constraint_jacobian(sys, q_full, v)
    w = np.zeros(nv)
    w[r] = np.linalg.solve(A[:, r], -drift)
    M = mass_matrix(sys, q_full)
    return Projection(T=T, v=v, M_bar=T.T @ M @ T, h_bar=T.T @ (M @ w + nonlinear(sys, q_full, v)))


def kkt_accel(sys: PinSystem, q_full, v_full, tau_robot) -> np.ndarray:
    """Constrained accelerations of all n + 3 coordinates from the KKT system
    ``[M A^T; A 0] [a; lambda] = [tau - h; -A_dot v]``."""
    M = mass_matrix(sys, q_full)
    h = nonlinear(sys, q_full, v_full)
    A, drift = constraint_jacobian(sys, q_full, v_full)
    nv, m = M.shape[0], A.shape[0]
    K = np.block([[M, A.T], [A, np.zeros((m, m))]])
    rhs = np.concatenate([np.concatenate([tau_robot, np.zeros(3)]) - h, -drift])
    return np.linalg.solve(K, rhs)[:nv]


def plastic_impact(sys: PinSystem, q_full, v_pre, independent) -> np.ndarray:
    """The admissible velocity closest to ``v_pre`` in the kinetic metric (perfectly plastic welds)."""
    pr = projection(sys, q_full, np.zeros(len(independent)), independent)
    M = mass_matrix(sys, q_full)
    return pr.T @ np.linalg.solve(pr.M_bar, pr.T.T @ M @ v_pre)


def load_pose_from_primary(sys: PinSystem, q_robot) -> np.ndarray:
    """The target pose the first gripping arm's weld implies (Pinocchio frames)."""
    k = gripping(sys)[0]
    grip = sys.robot.arms[k].grip
    q_full = np.concatenate([q_robot, np.zeros(3)])
    b, phi = frame_pose(sys, q_full, f"tip{k}")
    th_l = phi - grip.alpha
    c, s = math.cos(th_l), math.sin(th_l)
    return np.array([*(b - np.array([[c, -s], [s, c]]) @ np.array([grip.x, grip.y])), th_l])


def close_welds(sys: PinSystem, q_robot, dependent, tol=1e-13) -> np.ndarray:
    """Newton on the ``dependent`` robot coordinates (Pinocchio kinematics only) until every
    weld closes; returns the full state ``[q_robot; q_l]``."""
    q = np.array(q_robot, float)
    dep = list(dependent)
    for _ in range(50):
        q_full = np.concatenate([q, load_pose_from_primary(sys, q)])
        res = weld_residual(sys, None, q_full)
        if np.abs(res).max() < tol:
            return q_full
        if not dep:
            break
        h = 1e-7  # finite-difference Jacobian of the residual in the dependent coordinates
        J = np.zeros((len(res), len(dep)))
        for j, i in enumerate(dep):
            dq = q.copy()
            dq[i] += h
            J[:, j] = (weld_residual(sys, None, np.concatenate([dq, load_pose_from_primary(sys, dq)])) - res) / h
        q[dep] -= np.linalg.lstsq(J, res, rcond=None)[0]
    raise ValueError("welds do not close from this guess")


def weld_state(sys: PinSystem, P, q_f) -> np.ndarray:
    """Complete the paper's ``q_f`` (6,) to a 12-vector on the weld manifold (right arm
    by Newton from a nearby guess); raises ValueError when it does not close."""
    from capture_ctrl import UnreachablePoseError

    guess = np.concatenate([q_f, np.radians([60.0, 60.0, 60.0])])
    try:
        return close_welds(sys, guess, [6, 7, 8])
    except ValueError:
        raise UnreachablePoseError("right arm does not reach from this q_f") from None


def kkt_impact(sys: PinSystem, q_full, v_pre) -> np.ndarray:
    """Perfectly plastic welds from the KKT system ``[M A^T; A 0] [v+; impulse] = [M v-; 0]``
    (no partition of the coordinates)."""
    M = mass_matrix(sys, q_full)
    A, _ = constraint_jacobian(sys, q_full)
    nv, m = M.shape[0], A.shape[0]
    K = np.block([[M, A.T], [A, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([M @ np.asarray(v_pre, float), np.zeros(m)]))[:nv]


def admissible_rates(sys: PinSystem, q_full, z) -> np.ndarray:
    """Full rates ``N z`` satisfying every weld, ``N`` an orthonormal basis of the null space
    of the constraint Jacobian (SVD)."""
    A, _ = constraint_jacobian(sys, q_full)
    _, s, Vt = np.linalg.svd(A)
    return Vt[len(s) :].T @ np.asarray(z, float) if len(s) < Vt.shape[0] else np.zeros(Vt.shape[0])


def kkt_free_motion(sys: PinSystem, q_full, v_full, t_end: float, rtol: float = 1e-11):
    """Free motion of the welded system from ``(q_full, v_full)``: the KKT acceleration
    integrated by DOP853 (SciPy); returns the ``solve_ivp`` solution with dense output."""
    from scipy.integrate import solve_ivp

    nv = sys.model.nv
    zero = np.zeros(sys.robot.n)

    def rhs(_, y):
        return np.concatenate([y[nv:], kkt_accel(sys, y[:nv], y[nv:], zero)])

    return solve_ivp(rhs, (0.0, t_end), np.concatenate([q_full, v_full]), method="DOP853", rtol=rtol, atol=1e-13,
                     dense_output=True)  # fmt: skip
