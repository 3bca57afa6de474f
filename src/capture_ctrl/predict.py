"""The target's free motion before (or after) the contact instant: a torque-free rigid body.

The first part of planning a capture (issue 39): where the target's grips will be. The
mass centre moves uniformly. A planar target spins at a constant rate, in closed form. A
spatial one tumbles by Euler's equations, here in the body-frame angular momentum
``L_b`` (``dL_b/dt = L_b x J^-1 L_b``, J the inertia) and the attitude quaternion
(``dq/dt = q (x) (omega, 0) / 2``), integrated by SciPy's DOP853 at ``rtol`` 1e-13 from the
contact instant forwards and backwards. Each sample is then put back on the invariants
that the exact motion keeps: ``L_b`` onto its norm and the kinetic energy (a least-norm
Gauss-Newton step), the quaternion to unit length, and the attitude turned by the
smallest rotation that maps ``L_b`` onto the world momentum of the contact instant. So
energy and both momenta hold to rounding (about 1e-15 relative) at every sample; what no
invariant fixes, the phase of the spin about the momentum, is the integration's: within
2e-13 rad of an independent integration after 20 s of tumbling about the intermediate axis
(tests/test_predict.py), about 0.5 s for 400 samples.

Conventions are docs/model.md's: the target frame sits at the target's mass centre; a
spatial target's twist is ``[linear; angular]`` in the target frame, a quaternion is
``(x, y, z, w)``; a planar target's velocities are in the world frame.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .errors import ConfigError, SimulationError

__all__ = ["TargetMotion", "free_motion", "predict_target"]

#: The integrator's tolerances: at this ``rtol`` DOP853 is within a few ulps per step.
RTOL, ATOL = 1e-13, 1e-16


@dataclasses.dataclass(frozen=True)
class TargetMotion:
    """The predicted states of a free target at the times ``t``.

    Attributes
    ----------
    t : (k,) array
        Times [s], from the instant of the given state (negative: before it).
    position, velocity : (k, d) arrays
        Mass centre and its velocity in the world frame [m, m/s]; ``d`` = 2 (planar) or 3.
    attitude : (k,) or (k, 4) array
        The angle [rad] of a planar target; the quaternion ``(x, y, z, w)`` of a spatial one.
    omega : (k,) or (k, 3) array
        Spin rate [rad/s]; a spatial target's angular velocity in its own frame.
    mass : float
        [kg].
    inertia : (1, 1) or (3, 3) array
        About the mass centre, in the target frame [kg m^2].

    Examples
    --------
    >>> m = free_motion([0, 0, 0], [0, 0, 0], [0, 0, 0, 1], [0, 0, 0.5], 10.0, np.eye(3), [0.0, 1.0])
    >>> m.rotation()[1].round(3)[:2].tolist()   # half a radian about z
    [[0.878, -0.479, 0.0], [0.479, 0.878, 0.0]]
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray
    omega: np.ndarray
    mass: float
    inertia: np.ndarray

    @property
    def dimension(self) -> int:
        """2 or 3."""
        return int(self.position.shape[1])

    def rotation(self) -> np.ndarray:
        """The attitude as rotation matrices, (k, d, d) (target frame to world)."""
        if self.dimension == 2:
            c, s = np.cos(self.attitude), np.sin(self.attitude)
            return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
        return np.array([_quat_matrix(q) for q in self.attitude])

    def twist(self) -> np.ndarray:
        """A spatial target's twist ``[linear; angular]`` in its own frame (k, 6), as
        ``[capture] target_twist`` and the runs' ``target_twist``; a planar target's
        ``[x_dot, y_dot, th_dot]`` (k, 3)."""
        if self.dimension == 2:
            return np.column_stack([self.velocity, self.omega])
        v_body = np.einsum("kji,kj->ki", self.rotation(), self.velocity)
        return np.hstack([v_body, self.omega])

    def energy(self) -> np.ndarray:
        """Kinetic energy (k,) [J]."""
        w = self.omega.reshape(len(self.t), -1)
        spin = np.einsum("ki,ij,kj->k", w, self.inertia, w)
        return 0.5 * (self.mass * np.einsum("ki,ki->k", self.velocity, self.velocity) + spin)

    def momentum(self) -> np.ndarray:
        """Linear momentum and angular momentum about the world origin, world frame: (k, 3)
        planar ``[p_x, p_y, L_z]``, (k, 6) spatial ``[p; L]``."""
        p = self.mass * self.velocity
        if self.dimension == 2:
            r = self.position
            L = r[:, 0] * p[:, 1] - r[:, 1] * p[:, 0] + self.inertia[0, 0] * self.omega
            return np.column_stack([p, L])
        spin = np.einsum("kij,jl,kl->ki", self.rotation(), self.inertia, self.omega)
        return np.hstack([p, np.cross(self.position, p) + spin])


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    from .robot3d import quat_matrix

    return quat_matrix(q)


def _quat_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a (x) b`` of quaternions ``(x, y, z, w)``."""
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), [aw * bw - av @ bv]])


def _check_body(mass: float, inertia: np.ndarray) -> None:
    if not (math.isfinite(mass) and mass > 0.0):
        raise ConfigError(f"target mass = {mass:g} kg: a free body's mass must be positive and finite")
    ev = np.linalg.eigvalsh(inertia) if np.all(np.isfinite(inertia)) else np.array([np.nan])
    if not (ev.min() > 0.0) or not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * abs(ev).max()):
        raise ConfigError(f"target inertia {np.round(inertia, 12).tolist()} kg m^2: a free body's inertia must be "
                          "symmetric positive definite (principal moments "
                          f"{', '.join(f'{e:.4g}' for e in ev)})")  # fmt: skip


def _times(t) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1 or not np.all(np.isfinite(t)):
        raise ConfigError(f"prediction times: a 1-D array of finite seconds, got {np.asarray(t).ravel()[:4]} ...")
    return t


def free_motion(position, velocity, attitude, omega, mass: float, inertia, t) -> TargetMotion:
    """The torque-free motion of a rigid body from its state at time 0.

    Parameters
    ----------
    position, velocity : (2,) or (3,) arrays
        Mass centre and its velocity, world frame [m, m/s]; the length sets the dimension.
    attitude : float or (4,) array
        Planar angle [rad], or the quaternion ``(x, y, z, w)`` (normalised here).
    omega : float or (3,) array
        Planar spin [rad/s], or the angular velocity in the body's own frame.
    mass : float
        [kg], positive.
    inertia : float or (3, 3) array
        About the mass centre in the body frame [kg m^2]: planar ``I_zz``; positive definite.
    t : array_like
        Times [s], any order and sign.

    Returns
    -------
    TargetMotion

    Raises
    ------
    ConfigError
        A non-physical body or non-finite times.

    Examples
    --------
    >>> m = free_motion([0, 0], [1, 0], 0.0, 0.5, 10.0, 2.0, [0.0, 2.0])
    >>> m.position[1].tolist(), float(m.attitude[1])
    ([2.0, 0.0], 1.0)
    """
    t = _times(t)
    p0, v0 = np.asarray(position, float), np.asarray(velocity, float)
    J = np.atleast_2d(np.asarray(inertia, float))
    _check_body(float(mass), J)
    position_t = p0 + t[:, None] * v0
    velocity_t = np.broadcast_to(v0, position_t.shape).copy()
    if p0.shape == (2,):
        th = float(attitude) + float(omega) * t
        return TargetMotion(t, position_t, velocity_t, th, np.full(t.shape, float(omega)), float(mass), J)
    q0 = np.asarray(attitude, float)
    q0 = q0 / np.linalg.norm(q0)
    L_b, q = _tumble(q0, J @ np.asarray(omega, float), J, t)
    return TargetMotion(t, position_t, velocity_t, q, np.linalg.solve(J, L_b.T).T, float(mass), J)


def _tumble(q0: np.ndarray, L0: np.ndarray, J: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body momenta (k, 3) and quaternions (k, 4) at ``t`` from ``(q0, L0)`` at 0."""
    from scipy.integrate import solve_ivp

    J_inv = np.linalg.inv(J)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        L, q = y[:3], y[3:]
        w = J_inv @ L
        return np.concatenate([np.cross(L, w), 0.5 * _quat_product(q, np.append(w, 0.0))])

    y = np.empty((len(t), 7))
    y0 = np.concatenate([L0, q0])
    scale = np.concatenate([np.full(3, max(np.linalg.norm(L0), 1e-300)), np.ones(4)])
    for side in (t >= 0.0, t < 0.0):  # from the given instant outwards, both ways
        if not side.any():
            continue
        ts = t[side]
        end = float(ts.max() if ts[0] >= 0.0 else ts.min())
        if end == 0.0:
            y[side] = y0
            continue
        sol = solve_ivp(rhs, (0.0, end), y0, method="DOP853", dense_output=True, rtol=RTOL, atol=ATOL * scale)
        if not sol.success:
            raise SimulationError(f"the target's free motion: the integration stopped at t = {sol.t[-1]:g} s "
                                  f"({sol.message})")  # fmt: skip
        y[side] = sol.sol(ts).T
    L_w = _quat_matrix(q0) @ L0
    E2 = L0 @ J_inv @ L0
    return _on_invariants(y[:, :3], y[:, 3:], L_w, E2, J_inv)


def _on_invariants(L: np.ndarray, q: np.ndarray, L_w: np.ndarray, E2: float, J_inv: np.ndarray):
    """Each sample back on ``|L_b| = |L_w|``, ``L_b J^-1 L_b = E2`` and ``R L_b = L_w``."""
    L, q = L.copy(), q / np.linalg.norm(q, axis=1, keepdims=True)
    n2 = L_w @ L_w
    for k in range(len(L)):
        for _ in range(2):  # Gauss-Newton, least-norm (rank 1 on a principal axis)
            r = np.array([L[k] @ L[k] - n2, L[k] @ J_inv @ L[k] - E2])
            G = np.vstack([2 * L[k], 2 * J_inv @ L[k]])
            L[k] -= np.linalg.lstsq(G, r, rcond=1e-10)[0]
        a, b = _quat_matrix(q[k]) @ L[k], L_w  # the smallest rotation taking a onto b, applied in the world
        axis = np.cross(a, b)
        s, c = np.linalg.norm(axis), a @ b
        if s > 0.0:
            half = 0.5 * math.atan2(s, c)
            turn = np.append(axis / s * math.sin(half), math.cos(half))
            q[k] = _quat_product(turn, q[k])
            q[k] /= np.linalg.norm(q[k])
    return L, q


def predict_target(config, t, mass: float | None = None, inertia=None) -> TargetMotion:
    """The target of a config's capture, free, from its state at the contact instant.

    Parameters
    ----------
    config : Config or SpatialConfig
        Its ``[capture]`` gives the target's pose and its velocities before the impact,
        its robot the target's mass and inertia.
    t : array_like
        Times [s] from the contact instant (negative: before it, as a plan needs).
    mass, inertia : optional
        Another estimate of the target (e.g. the identified one): [kg], and ``I_zz`` or the
        description's six entries ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` [kg m^2].

    Returns
    -------
    TargetMotion

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> m = predict_target(cc.Config.preset("paper"), [-1.0, 0.0])
    >>> m.position[0].round(4).tolist()   # a second before contact: 0.4 m/s back along x_l_dot
    [0.7, 4.3281]
    """
    robot, cap = config.robot, config.capture
    m = robot.target_mass if mass is None else float(mass)
    if getattr(robot, "dimension", 2) == 2:
        J = robot.target_inertia if inertia is None else float(inertia)
        return free_motion([cap.x_l, cap.y_l], [cap.x_l_dot, cap.y_l_dot], cap.th_l, cap.th_l_dot, m, J, t)
    from .robot3d import quat_from_matrix

    v = np.asarray(robot.target_inertia if inertia is None else inertia, float)
    if v.shape != (6,):
        raise ConfigError(f"target inertia: 6 entries [Ixx, Iyy, Izz, Ixy, Ixz, Iyz], got {v.size}")
    J = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    T = cap.target.matrix()
    twist = np.asarray(cap.target_twist, float)
    return free_motion(T[:3, 3], T[:3, :3] @ twist[:3], quat_from_matrix(T[:3, :3]), twist[3:], m, J, t)
