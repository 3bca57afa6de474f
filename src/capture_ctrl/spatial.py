"""Spatial robots at run time: the compiled model, the capture (inverse kinematics and the
plastic impact) (issue 24); the run is in :mod:`capture_ctrl.simulate3d`.

Conventions (docs/model.md, "Spatial robots"): ``q = [p_0, quaternion (x, y, z, w), joint
angles]``, ``v = [base linear and angular velocity in the base frame, joint rates]``;
the target's state is ``(p_l, quat_l)`` and its twist ``[linear; angular]`` in the target
frame. The step is RK4 on ``(q, v)`` with ``dq/dt`` from the quaternion's kinematics, the
quaternion renormalised, then the welds closed again (Gauss-Newton with least-norm steps,
the rates by the kinetic-metric projection that keeps both momenta).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from capture_ctrl_core.loader import Library

from ._ffi import CompiledFunction
from .errors import ConfigError, UnreachablePoseError
from .interface import Model
from .robot3d import Pose, SpatialRobot, quat_from_matrix, rpy_matrix

__all__ = ["SpatialCapture", "SpatialModel", "capture_state", "quat_from_matrix"]


# --- rotations --------------------------------------------------------------------------------
def rotation_vector(R: np.ndarray) -> np.ndarray:
    """``log(R)`` as a rotation vector (angle in [0, pi])."""
    c = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    angle = math.acos(c)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if angle < 1e-7:
        return 0.5 * axis
    if math.pi - angle < 1e-6:  # near a half turn: the axis from the symmetric part
        B = (R + np.eye(3)) / 2
        a = B[:, int(np.argmax(np.diag(B)))]
        return angle * a / np.linalg.norm(a)
    return angle / (2 * math.sin(angle)) * axis


def _skew(a: np.ndarray) -> np.ndarray:
    """``[a]_x`` (3, 3), or (k, 3, 3) of a (k, 3) array: ``_skew(a) @ b = a x b``."""
    a = np.asarray(a, dtype=float)
    S = np.zeros((*a.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -a[..., 2], a[..., 1], -a[..., 0]
    return S - np.swapaxes(S, -1, -2)


# --- the model ------------------------------------------------------------------------------
class SpatialModel(Model):
    """The compiled model of a spatial robot (``cc.load_model`` of a :class:`SpatialRobot`).

    Parameters
    ----------
    library : Library
        A loaded, verified library of the robot's (spatial) structure.
    robot : SpatialRobot
        Its numbers, passed to every generated function as ``p``.
    """

    def __init__(self, library: Library, robot: SpatialRobot):
        st = robot.structure
        if library.manifest["structure"] != st.as_json():
            raise ConfigError(f"the library in {library.directory} is not of the structure {st.slug}")
        if list(library.manifest["param_names"]) != list(st.param_names()):
            raise ConfigError(f"the library in {library.directory} takes its parameters in another order; run "
                              "`capture-ctrl generate --force`")  # fmt: skip
        self.library, self.robot, self.structure = library, robot, st
        self.p = robot.vector(st.param_names())
        self._fns: dict[str, CompiledFunction] = {}
        #: What the hot functions take: ``prepare(p)`` (rotations of the rpy angles, unit axes), once per model.
        self.c = np.array(self.fn("prepare")(self.p), dtype=float).ravel()
        self.c.flags.writeable = False  # the compiled functions copy it once (capture_ctrl._ffi)
        self._M, self._bias = self.fn("M"), self.fn("bias")  # the calls a user times against Pinocchio's
        self._massless: np.ndarray | None = None  # prepare(p) with the target's numbers zero (id_regressor)

    def __repr__(self) -> str:
        arms = ", ".join(f"{a.name} {len(a.links)}{'g' if a.grip else 'f'}" for a in self.robot.arms)
        return (f"SpatialModel({self.structure.slug}: nq = {self.nq}, nv = {self.nv}, n_f = {self.n_f}; arms {arms}; "
                f"hash {self.hash[:12]})")  # fmt: skip

    dimension = 3

    def with_params(self, robot: SpatialRobot) -> SpatialModel:
        """The same library at other numbers (same structure).

        Parameters
        ----------
        robot : SpatialRobot
        """
        return SpatialModel(self.library, robot)

    def fn(self, name: str) -> CompiledFunction:
        """The generated function ``name``.

        Parameters
        ----------
        name : str
        """
        if name not in self._fns:
            self._fns[name] = CompiledFunction(self.library, name)
        return self._fns[name]

    def _call(self, name: str, *args):
        """``name`` at ``(*args, c)``, fresh outputs; every input entry checked finite."""
        f = self._fns.get(name) or self.fn(name)
        out = f.into_finite(*args, self.c)
        return out[0].copy() if len(out) == 1 else tuple(o.copy() for o in out)

    def _q(self, q) -> np.ndarray:
        """``q`` as an array of shape (nq,) with a unit quaternion (finiteness is checked by
        the call)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"q must have shape ({self.nq},), got {q.shape}")
        qt = q[3:7]
        n2 = float(qt @ qt)
        if not abs(n2 - 1.0) < 2e-6 and math.isfinite(n2):
            raise ValueError(f"q[3:7] must be a unit quaternion (x, y, z, w), its norm is {math.sqrt(n2):.6g}")
        return q

    def _v(self, v, name: str = "v") -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if v.shape != (self.nv,):
            raise ValueError(f"{name} must have shape ({self.nv},), got {v.shape}")
        return v

    def M(self, q) -> np.ndarray:
        """The robot's mass matrix (nv, nv) in the free-flyer rates (the target not included).
        It depends on the joint angles only (``v`` in the base frame): the base pose in ``q``
        is not read, nor checked.

        Parameters
        ----------
        q : (nq,) array
        """
        return self._M.into_finite(q, self.c)[0].copy()  # the call checks the size and finiteness

    def bias(self, q, v) -> np.ndarray:
        """``h(q, v)`` (nv,): the Coriolis and centrifugal terms, ``M v_dot + h = tau`` (no
        gravity; Pinocchio's ``nonLinearEffects``). Like :meth:`M`, it does not read the base pose.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        return self._bias.into_finite(q, v, self.c)[0].copy()

    def accel(self, q, v, tau) -> np.ndarray:
        """The robot's acceleration (nv,) with the target welded; ``tau`` (nv,): the base
        wrench [force; torque] in the base frame, then the joint torques.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        tau : (nv,) array
        """
        return self._call("accel", self._q(q), self._v(v), self._v(tau, "tau"))

    def impact_full(self, q, v_minus, twist_minus) -> tuple[np.ndarray, np.ndarray]:
        """The plastic capture (eq. 15 in 3D): ``(v_plus (nv,), target twist after (6,))``;
        the twists ``[linear; angular]`` in the target frame.

        Parameters
        ----------
        q : (nq,) array
        v_minus : (nv,) array
            The robot's rates before the impact.
        twist_minus : (6,) array
            The target's twist before the impact.
        """
        tw = np.asarray(twist_minus, dtype=float)
        if tw.shape != (6,):
            raise ValueError(f"twist_minus must have shape (6,), got {tw.shape}")
        return self._call("impact_full", self._q(q), self._v(v_minus, "v_minus"), tw)

    def target_pose(self, q) -> np.ndarray:
        """``[p_l (world), quat_l (x, y, z, w), w >= 0]`` (7,) implied by the first gripping arm.

        Parameters
        ----------
        q : (nq,) array
        """
        p_l, R_l, _ = self._call("target", self._q(q), np.zeros(self.nv))
        return np.r_[p_l, quat_from_matrix(R_l)]

    def target_twist(self, q, v) -> np.ndarray:
        """The welded target's twist ``[linear; angular]`` (6,) in the target frame.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        return self._call("target", self._q(q), self._v(v))[2]

    def momentum(self, q, v) -> np.ndarray:
        """Linear momentum and angular momentum about the world origin (6,), world axes, of
        robot + welded target.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        return self._call("invariants", self._q(q), self._v(v))[1:]

    def invariants(self, q, v) -> np.ndarray:
        """``[T, P (3), L (3)]`` (7,): kinetic energy and the momenta of :meth:`momentum`.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        return self._call("invariants", self._q(q), self._v(v))

    def weld_residual(self, q) -> np.ndarray:
        """The other gripping arms' weld residuals (6 each: position [m], rotation [rad]).

        Parameters
        ----------
        q : (nq,) array
        """
        return self._call("weld", self._q(q))[0]

    id_rows = ("P_x", "P_y", "P_z", "L_x", "L_y", "L_z", "T")

    def id_regressor(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """``Y`` (7, 10), ``b`` (7,): ``[P; L; T] = Y theta + b`` of robot + welded target,
        ``theta = [m, m c (3), I_g (6)]`` (``c``: mass centre from the primary grip point,
        ``I_g``: inertia about that point, ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``, both in the
        target's axes; docs/identification.md). ``b`` is the robot's share: the generated
        invariants at a massless target; ``Y`` is composed here from the primary hand's
        frame, so that a test against the generated invariants checks both.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) or (k, nv) array
            Rates; k of them give ``Y`` (k, 7, 10) and ``b`` (k, 7) at the one ``q``.
        """
        q, V = self._q(q), np.asarray(v, dtype=float)
        one = V.ndim == 1
        V = np.atleast_2d(V)
        for row in V:
            self._v(row)
        if self._massless is None:
            p = self.p.copy()
            names = list(self.structure.param_names())
            p[[i for i, n in enumerate(names) if n.startswith("target.")]] = 0.0
            self._massless = np.array(self.fn("prepare")(p), dtype=float).ravel()
        inv = self.fn("invariants")
        b = np.array([inv.into_finite(q, row, self._massless)[0].copy() for row in V])[:, [1, 2, 3, 4, 5, 6, 0]]
        k = next(i for i, a in enumerate(self.robot.arms) if a.grip)
        x, R_h, J = self.hand(k, q)
        R = R_h @ rpy_matrix(self.robot.arms[k].grip.rpy).T  # the target's axes (world)
        v_g, w = V @ J[:3].T, V @ J[3:].T
        w_l = w @ R
        G = np.zeros((len(V), 3, 6))  # I_g w_l = G theta_I
        for i, (r, c) in enumerate([(0, 0), (1, 1), (2, 2), (0, 3), (1, 3), (0, 4), (2, 4), (1, 5), (2, 5)]):
            G[:, r, c] = w_l[:, [0, 1, 2, 1, 0, 2, 0, 2, 1][i]]
        W, X, Vg = _skew(w), _skew(x), _skew(v_g)
        Y = np.zeros((len(V), 7, 10))
        Y[:, 0:3, 0], Y[:, 0:3, 1:4] = v_g, W @ R  # P = m v_g + w x (R m c)
        Y[:, 3:6, 0], Y[:, 3:6, 1:4], Y[:, 3:6, 4:] = v_g @ X.T, (X @ W - Vg) @ R, R @ G  # L about the world origin
        Y[:, 6, 0], Y[:, 6, 4:] = 0.5 * np.einsum("ki,ki->k", v_g, v_g), 0.5 * np.einsum("ki,kij->kj", w_l, G)  # T
        Y[:, 6, 1:4] = np.einsum("ki,kij->kj", v_g, W @ R)
        return (Y[0], b[0]) if one else (Y, b)

    def displaced(self, q, dq) -> np.ndarray:
        """``q`` moved by ``dq`` (nv,): position, rotation vector in the base frame, joints.

        Parameters
        ----------
        q : (nq,) array
        dq : (nv,) array
        """
        q, dq = self._q(q), self._v(dq, "dq")
        x, y, z, w = q[3:7]
        half = 0.5 * dq[3:6]
        a = math.sqrt(float(half @ half))
        u = half * (math.sin(a) / a if a > 1e-12 else 1.0)
        c = math.cos(a)  # q * exp(dq / 2), Hamilton product, (x, y, z, w)
        quat = np.array([w * u[0] + x * c + y * u[2] - z * u[1], w * u[1] - x * u[2] + y * c + z * u[0],
                         w * u[2] + x * u[1] - y * u[0] + z * c, w * c - x * u[0] - y * u[1] - z * u[2]])  # fmt: skip
        return np.r_[q[:3] + dq[:3], quat / np.linalg.norm(quat), q[7:] + dq[6:]]

    def hand(self, k: int, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arm ``k``'s hand frame: origin (3,), axes (3, 3) and Jacobian (6, nv) ``[v; w]``, world.

        Parameters
        ----------
        k : int
            Arm index.
        q : (nq,) array
        """
        return self._call(f"hand{k}", self._q(q))


# --- the capture ----------------------------------------------------------------------------
@dataclass(frozen=True)
class SpatialCapture:
    """``[capture]`` of a spatial robot: the base's and the target's poses at contact, the
    target's twist before it (target frame) and optional IK guesses per arm."""

    base: Pose = Pose()
    target: Pose = Pose((0.0, 3.5, 0.0))
    target_twist: tuple[float, ...] = (0.0,) * 6
    joints: dict = field(default_factory=dict)

    @classmethod
    def from_mapping(cls, data: Any, robot: SpatialRobot, where: str = "capture") -> SpatialCapture:
        """The capture from its table (``base``, ``target`` required).

        Parameters
        ----------
        data : mapping
        robot : SpatialRobot
            For the arms' names and sizes.
        where : str
        """
        from .robot3d import _vector
        from .values import check_table

        t = check_table(data, where, {"base": True, "target": True, "target_twist": False, "joints": False})
        joints = check_table(t.get("joints", {}), f"{where}.joints", {a.name: False for a in robot.arms})
        sizes = {a.name: len(a.links) for a in robot.arms}
        joints = {k: _vector(v, sizes[k], f"{where}.joints.{k}", "rad") for k, v in joints.items()}
        twist = _vector(t.get("target_twist", [0.0] * 6), 6, f"{where}.target_twist", "m/s, rad/s")
        base, target = Pose.from_mapping(t["base"], f"{where}.base"), Pose.from_mapping(t["target"], f"{where}.target")
        return cls(base, target, twist, joints)

    def as_dict(self) -> dict:
        """The table."""
        return {"base": self.base.as_dict(), "target": self.target.as_dict(), "target_twist": list(self.target_twist),
                "joints": {k: list(v) for k, v in self.joints.items()}}  # fmt: skip


#: Starts of the inverse kinematics per arm: the guess, then seeded perturbations of it.
IK_ATTEMPTS = 60


def _arm_ik(model: SpatialModel, k: int, q: np.ndarray, x_d, R_d, tol: float = 1e-12) -> np.ndarray | None:
    """Damped least squares on arm ``k``'s joints until its hand frame is ``(x_d, R_d)``."""
    st = model.structure
    cols = [i - 1 for i in st.joints(k)]
    for _ in range(200):
        x, R, J = model.hand(k, q)
        e = np.r_[x_d - x, rotation_vector(R_d @ R.T)]
        if np.linalg.norm(e) < tol:
            return q
        Jk = J[:, cols]
        lam = 1e-10 + 1e-3 * min(float(np.linalg.norm(e)), 1.0)
        step = Jk.T @ np.linalg.solve(Jk @ Jk.T + lam * np.eye(6), e)
        step *= min(1.0, 0.5 / max(np.abs(step).max(), 1e-300))  # at most 0.5 rad per joint per iteration
        q = q.copy()
        q[[c + 1 for c in cols]] += step
    return None


def capture_state(model: SpatialModel, spec: SpatialCapture, seed: int = 0) -> np.ndarray:
    """The robot's pose ``q`` at capture: the base at ``spec.base``; each gripping arm's
    hand at ``target * grip`` by damped least squares (minimum-norm for 7+ joints) from
    ``spec.joints[arm]`` (the branch it selects) or from zero, then from seeded guesses;
    a free arm at its ``joints`` (zero by default).

    Parameters
    ----------
    model : SpatialModel
    spec : SpatialCapture
    seed : int
        Of the further guesses.

    Raises
    ------
    UnreachablePoseError
        Naming the arm that cannot reach its grip.
    """
    robot, st = model.robot, model.structure
    q = np.zeros(model.nq)
    q[:3], q[3:7] = spec.base.xyz, quat_from_matrix(rpy_matrix(spec.base.rpy))
    for k, arm in enumerate(robot.arms):
        q[list(st.joints(k))] = spec.joints.get(arm.name, np.zeros(len(arm.links)))
    R_t, x_t = rpy_matrix(spec.target.rpy), np.asarray(spec.target.xyz)
    rng = np.random.default_rng(seed)
    for k, arm in enumerate(robot.arms):
        if arm.grip is None:
            continue
        R_d, x_d = R_t @ rpy_matrix(arm.grip.rpy), x_t + R_t @ np.asarray(arm.grip.xyz)
        start = q[list(st.joints(k))].copy()
        for attempt in range(IK_ATTEMPTS):
            guess = q.copy()
            if attempt:  # near the given guess first, then anywhere
                spread = 1.5 if attempt < IK_ATTEMPTS // 2 else math.pi
                guess[list(st.joints(k))] = start + rng.uniform(-spread, spread, len(arm.links))
            solved = _arm_ik(model, k, guess, x_d, R_d)
            if solved is not None:
                q = solved
                break
        else:
            reach = np.linalg.norm(x_d - q[:3])
            raise UnreachablePoseError(f"arm {arm.name!r} cannot put its hand on its grip (the grip frame is "
                                       f"{reach:.3g} m from the base centre): check [capture] target and the "
                                       f"arm's links, or give capture.joints.{arm.name} as a guess")  # fmt: skip
    q[7:] = np.arctan2(np.sin(q[7:]), np.cos(q[7:]))  # the same posture, angles in (-pi, pi]
    return q
