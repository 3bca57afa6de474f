"""The spatial robot built in Pinocchio from its description alone (nothing of codegen/).

A free-flyer base, each arm's revolute joints (``JointModelRevoluteUnaligned`` at the
link's origin placement), the bodies' inertias, the hand frames; the target as a body
appended to the first gripping arm's last joint at ``hand * grip^-1``; the other arms'
welds as frame pairs (the hand, and the hand's place on the target). The closed-chain
references are Pinocchio's KKT system with the constraint Jacobian and the classical
accelerations of those frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from capture_ctrl.robot3d import Pose, SpatialRobot

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def _se3(pose: Pose) -> pin.SE3:
    return pin.SE3(pin.rpy.rpyToMatrix(*pose.rpy), np.array(pose.xyz))


def _tensor(v) -> np.ndarray:
    return np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])


@dataclass
class PinSpatial:
    """The robot alone (``robot``) and with the target welded (``closed``), with the weld frames."""

    robot: pin.Model
    closed: pin.Model
    welds: list[tuple[int, int]]  # (hand frame, its place on the target) per other gripping arm
    target_frame: int

    def M(self, q):
        d = self.robot.createData()
        M = pin.crba(self.robot, d, q)
        return np.triu(M) + np.triu(M, 1).T

    def bias(self, q, v):
        return pin.rnea(self.robot, self.robot.createData(), q, v, np.zeros(self.robot.nv))

    def _constraints(self, q, v):
        m, d = self.closed, self.closed.createData()
        nv = m.nv
        pin.forwardKinematics(m, d, q, v, np.zeros(nv))
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        A = [pin.getFrameJacobian(m, d, h, LWA) - pin.getFrameJacobian(m, d, w, LWA) for h, w in self.welds]
        g = [pin.getFrameClassicalAcceleration(m, d, h, LWA).vector - pin.getFrameClassicalAcceleration(m, d, w, LWA)
             .vector for h, w in self.welds]  # fmt: skip
        return (np.vstack(A) if A else np.zeros((0, nv))), (np.concatenate(g) if g else np.zeros(0)), d

    def accel(self, q, v, tau):
        m = self.closed
        M = pin.crba(m, m.createData(), q)
        M = np.triu(M) + np.triu(M, 1).T
        b = pin.rnea(m, m.createData(), q, v, np.zeros(m.nv))
        A, gamma, _ = self._constraints(q, v)
        c = A.shape[0]
        K = np.block([[M, A.T], [A, np.zeros((c, c))]])
        return np.linalg.solve(K, np.r_[tau - b, -gamma])[: m.nv]

    def target_jacobian(self, q):
        m, d = self.closed, self.closed.createData()
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        return pin.getFrameJacobian(m, d, self.target_frame, pin.ReferenceFrame.LOCAL), d.oMf[self.target_frame]

    def impact(self, q, v_minus, twist, target_inertia):
        m = self.closed
        M = pin.crba(m, m.createData(), q)
        M = np.triu(M) + np.triu(M, 1).T
        J_t, _ = self.target_jacobian(q)
        A, _, _ = self._constraints(q, np.zeros(m.nv))
        c = A.shape[0]
        rhs = self.M(q) @ v_minus + J_t.T @ target_inertia @ twist
        v = np.linalg.solve(np.block([[M, A.T], [A, np.zeros((c, c))]]), np.r_[rhs, np.zeros(c)])[: m.nv]
        return v, J_t @ v

    def momentum(self, q, v):
        """Linear momentum and angular momentum about the world origin (world) of robot + target."""
        m, d = self.closed, self.closed.createData()
        h = pin.computeCentroidalMomentum(m, d, q, v)  # about the mass centre, world axes
        c = d.com[0]
        return np.r_[h.linear, h.angular + np.cross(c, h.linear)]


def build(robot: SpatialRobot) -> PinSpatial:
    """The Pinocchio models of ``robot`` (see the module docstring).

    Parameters
    ----------
    robot : SpatialRobot
    """
    model = pin.Model()
    model.gravity = pin.Motion.Zero()
    base = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    model.appendBodyToJoint(base, pin.Inertia(robot.base_mass, np.zeros(3), _tensor(robot.base_inertia)),
                            pin.SE3.Identity())  # fmt: skip
    last = {}
    for k, arm in enumerate(robot.arms):
        parent = base
        for j, link in enumerate(arm.links):
            axis = np.array(link.axis) / np.linalg.norm(link.axis)
            parent = model.addJoint(parent, pin.JointModelRevoluteUnaligned(axis), _se3(link.origin), f"{arm.name}_{j}")
            model.appendBodyToJoint(parent, pin.Inertia(link.mass, np.array(link.com), _tensor(link.inertia)),
                                    pin.SE3.Identity())  # fmt: skip
        last[k] = parent
    closed = model.copy()
    grips = [k for k, a in enumerate(robot.arms) if a.grip is not None]
    pa = grips[0]
    on_target = _se3(robot.arms[pa].hand) * _se3(robot.arms[pa].grip).inverse()
    target = pin.Inertia(robot.target_mass, np.zeros(3), _tensor(robot.target_inertia))
    closed.appendBodyToJoint(last[pa], target.se3Action(on_target), pin.SE3.Identity())
    t_frame = closed.addFrame(pin.Frame("target", last[pa], 0, on_target, pin.FrameType.OP_FRAME))
    welds = []
    for k in grips[1:]:
        h = closed.addFrame(pin.Frame(f"hand{k}", last[k], 0, _se3(robot.arms[k].hand), pin.FrameType.OP_FRAME))
        w = closed.addFrame(pin.Frame(f"weld{k}", last[pa], 0, on_target * _se3(robot.arms[k].grip),
                                      pin.FrameType.OP_FRAME))  # fmt: skip
        welds.append((h, w))
    return PinSpatial(model, closed, welds, t_frame)


def target_inertia_matrix(robot: SpatialRobot) -> np.ndarray:
    """The target's spatial inertia (6, 6) about its mass centre, target frame."""
    return pin.Inertia(robot.target_mass, np.zeros(3), _tensor(robot.target_inertia)).matrix()
