"""Identifying the captured target's inertia from the free motion after the capture.

After the welds close and before control starts, no external force acts: the momenta and
the kinetic energy of robot + target are constant. Each is linear in the target's
parameters ``theta = [m, m c, I_g]`` (``c``: the mass centre seen from the primary grip
point, ``I_g``: the inertia about that point, both in the target's axes; planar
``theta = [m_l, m_l c_x, m_l c_y, I_l + m_l |c|^2]``, spatial 10 entries), with a regressor
of the model (:meth:`capture_ctrl.Model.id_regressor`: ``h(t) = Y(q, v) theta + b(q, v)``,
exact; planar derived by SymPy, spatial composed from the generated hand frame and
invariants). Every sample of the window gives a row per conserved value
(:attr:`~capture_ctrl.Model.id_rows`, 4 planar, 7 spatial), ``Y_t theta - h = -b_t``, in
the unknowns ``[theta; h]`` (``h``: the conserved values, unknown too).

Noise model: the robot's coordinates and rates are measured with independent Gaussian
errors of standard deviation ``scenario.noise_q`` [m, rad] and ``scenario.noise_qd``
[m/s, rad/s] per sample and tangent coordinate. The estimate is weighted least squares,
each kind of equation weighted by the inverse of its own residual variance (two passes);
its covariance is ``(A^T W A)^-1`` and the 3-sigma intervals follow (the mass, ``c`` and
the central inertia by the delta method). Identifiability: the columns of ``Y`` must vary
over the window, i.e. the target must rotate and its grip point move; a target at rest (or
a window of one sample) gives a singular system, refused with its condition number.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .errors import CaptureCtrlError

__all__ = [
    "Identification",
    "IdentificationError",
    "RecursiveLS",
    "derived",
    "estimate",
    "estimate_noisy",
    "from_measurements",
    "identified_robot",
    "regressor_rows",
    "theta_of",
    "truth",
]

#: Largest condition number of the column-scaled normal equations that identifies theta:
#: solved by SVD (:func:`estimate`; rounding then moves a noise-free estimate by about 1e-8
#: relative), and solved as normal equations (:func:`estimate_noisy`, :class:`RecursiveLS`;
#: about 1e-4, below the noise such an estimate carries).
MAX_CONDITION, MAX_CONDITION_NORMAL = 1e14, 1e12
ROWS = ("P_x", "P_y", "L_z", "T")  # a planar robot's (Model.id_rows)
#: The derived parameters' names by the length of theta: mass, ``c`` from the primary grip,
#: central inertia (the description's order).
NAMES = {4: ("m_l", "c_x", "c_y", "I_l"),
         10: ("m_l", "c_x", "c_y", "c_z", "I_xx", "I_yy", "I_zz", "I_xy", "I_xz", "I_yz")}  # fmt: skip


class IdentificationError(CaptureCtrlError, ValueError):
    """The data cannot identify the target's parameters."""


def _shift(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``m (|c|^2 E - c c^T)`` times ``m`` as a function of ``u = m c`` in the layout of
    ``I_g`` (parallel axes), and its Jacobian in ``u``."""
    if len(u) == 2:
        return np.array([u @ u]), 2 * u[None, :]
    x, y, z = u
    value = np.array([y * y + z * z, x * x + z * z, x * x + y * y, -x * y, -x * z, -y * z])
    jac = np.array([[0, 2 * y, 2 * z], [2 * x, 0, 2 * z], [2 * x, 2 * y, 0], [-y, -x, 0], [-z, 0, -x], [0, -z, -y]])
    return value, jac


def derived(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``[m, c, I_c]`` (names :data:`NAMES`) from ``theta = [m, m c, I_g]``, and its Jacobian.

    Parameters
    ----------
    theta : (4,) or (10,) array

    Examples
    --------
    >>> import numpy as np
    >>> values, _ = derived(np.array([2.0, 1.0, 0.0, 3.0]))  # m, m c_x, m c_y, I_g
    >>> values.tolist()  # m, c_x, c_y, central I = I_g - m |c|^2
    [2.0, 0.5, 0.0, 2.5]
    """
    d = {4: 2, 10: 3}[len(theta)]
    m, u, I_g = theta[0], theta[1 : 1 + d], theta[1 + d :]
    s, ds = _shift(u)
    D = np.zeros((len(theta), len(theta)))
    D[0, 0] = 1.0
    D[1 : 1 + d, 0], D[1 : 1 + d, 1 : 1 + d] = -u / m**2, np.eye(d) / m
    D[1 + d :, 0], D[1 + d :, 1 : 1 + d], D[1 + d :, 1 + d :] = s / m**2, -ds / m, np.eye(len(I_g))
    return np.r_[m, u / m, I_g - s / m], D


@dataclass(frozen=True)
class Identification:
    """An estimate of the target and its uncertainty."""

    theta: np.ndarray  # [m, m c, I_g] (4 planar, 10 spatial)
    cov: np.ndarray  # covariance of theta
    h: np.ndarray  # the conserved values (rows)
    sigma: np.ndarray  # residual standard deviation of each kind of equation
    condition: float  # of the column-scaled normal equations
    n_samples: int
    rows: tuple[str, ...] = ROWS  # the kinds of equation (Model.id_rows)
    grip: np.ndarray | None = field(default=None)  # the primary grip point in the target frame [m]

    @property
    def _d(self) -> int:
        return {4: 2, 10: 3}[len(self.theta)]

    @property
    def mass(self) -> float:
        """Target mass [kg]."""
        return float(self.theta[0])

    m_l = mass

    @property
    def c(self) -> np.ndarray:
        """Mass centre from the primary grip point, target axes [m]."""
        return derived(self.theta)[0][1 : 1 + self._d]

    @property
    def com(self) -> np.ndarray:
        """Mass centre in the target frame [m] (the description's frame: its origin is the
        true mass centre, so the truth is zero)."""
        return self.c + (np.zeros(self._d) if self.grip is None else self.grip)

    @property
    def inertia(self) -> np.ndarray:
        """Central inertia [kg m^2]: planar ``[I_l]``; spatial ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``."""
        return derived(self.theta)[0][1 + self._d :]

    @property
    def I_l(self) -> float:
        """Planar central inertia [kg m^2] (spatial: ``I_xx``)."""
        return float(self.inertia[0])

    def std(self) -> dict[str, float]:
        """Standard deviations of the derived parameters by :data:`NAMES` (delta method)."""
        _, D = derived(self.theta)
        var = np.diag(D @ self.cov @ D.T)
        return dict(zip(NAMES[len(self.theta)], np.sqrt(np.maximum(var, 0.0)).tolist()))

    def as_dict(self) -> dict:
        """The estimate (``mass``, ``com``, ``inertia``), standard deviations under ``std``,
        3-sigma intervals, and the same by name (``estimate``: ``m_l``, ``c_x``, ...) as JSON data."""
        d = self._d
        values, _ = derived(self.theta)
        est = dict(zip(NAMES[len(self.theta)], values.tolist()))
        std = self.std()
        s = np.array(list(std.values()))
        std_parts = {"mass": s[0], "com": s[1 : 1 + d].tolist(), "inertia": s[1 + d :].tolist()}

        def interval(x, sx):
            return [x - 3 * sx, x + 3 * sx]

        parts = {"mass": self.mass, "com": self.com.tolist(), "inertia": self.inertia.tolist()}
        intervals = {k: interval(est[k], std[k]) for k in est}
        intervals.update(mass=interval(self.mass, s[0]), com=[interval(x, sx) for x, sx in zip(self.com, s[1 : 1 + d])],
                         inertia=[interval(x, sx) for x, sx in zip(self.inertia, s[1 + d :])])  # fmt: skip
        return {**parts, "estimate": est, "std": {**std_parts, **std}, "interval_3sigma": intervals,
                "theta": self.theta.tolist(), "theta_cov": self.cov.tolist(),
                "conserved": dict(zip(self.rows, self.h.tolist())),
                "residual_std": dict(zip(self.rows, self.sigma.tolist())), "condition": self.condition,
                "samples": self.n_samples}  # fmt: skip


def regressor_rows(model, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Y`` (N, rows, params) and ``b`` (N, rows) of the samples ``q`` (N, nq), ``qd`` (N, nv).

    Parameters
    ----------
    model : Model
        The compiled model of the robot (its target parameters are not used).
    q, qd : (N, nq), (N, nv) arrays
        Measured robot coordinates and rates.
    """
    rows = [model.id_regressor(qk, vk) for qk, vk in zip(q, qd)]
    return np.array([Y for Y, _ in rows]), np.array([b for _, b in rows])


def _system(Y: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked ``A z = r`` with ``z = [theta; h]``, and the kind of each row."""
    N, R, P = Y.shape
    A = np.zeros((R * N, P + R))
    A[:, :P] = Y.reshape(R * N, P)
    A[:, P:] = -np.tile(np.eye(R), (N, 1))
    return A, -b.reshape(R * N), np.tile(np.arange(R), N)


def _singular(cond: float, limit: float = MAX_CONDITION) -> IdentificationError:
    return IdentificationError(
        f"the window does not identify the target: the normal equations have condition number {cond:.3g} "
        f"(> {limit:g}); the target must rotate and its grip point move during the window (a target at "
        "rest, or too short a window, cannot be identified)"
    )


def _wls(A, r, w):
    """Column-scaled weighted least squares by SVD (its rounding grows with the square root
    of the condition number reported, that of the normal equations)."""
    scale = np.sqrt((A**2 * w[:, None]).sum(axis=0))
    scale[scale == 0] = 1.0
    U, S, Vt = np.linalg.svd(A * np.sqrt(w)[:, None] / scale, full_matrices=False)
    cond = float((S[0] / S[-1]) ** 2) if S[-1] > 0 else np.inf
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        raise _singular(cond)
    z = Vt.T @ ((U.T @ (r * np.sqrt(w))) / S)
    cov = (Vt.T / S**2) @ Vt / np.outer(scale, scale)
    return z / scale, cov, cond


def estimate(Y: np.ndarray, b: np.ndarray, rows: tuple[str, ...] = ROWS) -> Identification:
    """Weighted least squares over a window (see the module docstring).

    Parameters
    ----------
    Y : (N, R, P) array
        Regressor of each sample.
    b : (N, R) array
        Its constant part.
    rows : tuple of str
        The names of the R kinds of equation (:attr:`capture_ctrl.Model.id_rows`).

    Returns
    -------
    Identification

    Raises
    ------
    IdentificationError
        The window does not identify theta (condition number named).
    """
    Y, b = np.asarray(Y, dtype=float), np.asarray(b, dtype=float)
    if Y.ndim != 3 or len(Y) < 3:
        raise IdentificationError(f"the window holds {len(Y)} samples; at least 3 are needed")
    N, R, P = Y.shape
    A, r, kind = _system(Y, b)
    w = 1.0 / np.maximum(np.var(b, axis=0), 1e-300)[kind]  # first pass: each kind scaled by its spread
    z, cov, cond = _wls(A, r, w)
    res = A @ z - r
    dof = max(N - (P + R) / R, 1.0)  # P + R unknowns over R kinds of equation
    sigma = np.sqrt(np.array([np.sum(res[kind == j] ** 2) / dof for j in range(R)]))
    floor = 1e-15 * np.maximum(np.abs(b).max(axis=0), 1.0)  # rounding: a noise-free window
    w = 1.0 / np.maximum(sigma, floor)[kind] ** 2
    z, cov, cond = _wls(A, r, w)
    return Identification(theta=z[:P], cov=cov[:P, :P], h=z[P:], sigma=sigma, condition=cond, n_samples=N,
                          rows=tuple(rows))  # fmt: skip


class RecursiveLS:
    """Recursive weighted least squares on the same equations, usable online.

    Samples are added one at a time (``update``); :meth:`solution` equals the batch
    estimate with the same weights. The information matrix is accumulated, so the cost
    per sample is constant.

    Parameters
    ----------
    weights : (R,) array
        Weight of each kind of equation (:attr:`capture_ctrl.Model.id_rows`), the inverse
        noise variances.
    n_params : int
        The length of theta (4 planar, 10 spatial).
    """

    def __init__(self, weights, n_params: int = 4):
        self.w = np.asarray(weights, dtype=float)
        self.P = n_params
        size = n_params + len(self.w)
        self.info = np.zeros((size, size))
        self.rhs = np.zeros(size)
        self.n = 0

    def update(self, Y: np.ndarray, b: np.ndarray) -> None:
        """Add one sample: ``Y`` (R, P), ``b`` (R,).

        Parameters
        ----------
        Y : (R, P) array
        b : (R,) array
        """
        A = np.hstack([Y, -np.eye(len(self.w))])
        self.info += A.T @ (A * self.w[:, None])
        self.rhs += A.T @ (-b * self.w)
        self.n += 1

    def solution(self) -> tuple[np.ndarray, np.ndarray]:
        """``(theta, cov)`` so far.

        Raises
        ------
        IdentificationError
            Not identifiable yet.
        """
        s = np.sqrt(np.maximum(np.diag(self.info), 1e-300))
        cond = float(np.linalg.cond(self.info / np.outer(s, s)))
        if not np.isfinite(cond) or cond > MAX_CONDITION_NORMAL:
            raise IdentificationError(f"not identifiable yet after {self.n} samples (condition number {cond:.3g})")
        z = np.linalg.solve(self.info, self.rhs)
        return z[: self.P], np.linalg.inv(self.info)[: self.P, : self.P]


def truth(robot) -> dict:
    """The target's true parameters of a robot description: ``mass``, ``com`` (target
    frame: zero, its origin), ``inertia``, and by name (:data:`NAMES`: ``m_l``, ``c_x``
    (from the primary grip), ..., ``I_l``).

    Parameters
    ----------
    robot : Robot
    """
    g = robot.grip_point
    inertia = np.atleast_1d(np.asarray(robot.target_inertia, dtype=float))
    names = NAMES[1 + len(g) + len(inertia)]
    named = dict(zip(names, [float(robot.target_mass), *(0.0 - g).tolist(), *inertia.tolist()]))
    return {"mass": float(robot.target_mass), "com": [0.0] * len(g), "inertia": inertia.tolist(), **named}


def theta_of(robot) -> np.ndarray:
    """``theta = [m, m c, I_g]`` of a robot description's target (the regressor's unknowns).

    Parameters
    ----------
    robot : Robot
    """
    m, u = float(robot.target_mass), -float(robot.target_mass) * robot.grip_point
    return np.r_[m, u, np.atleast_1d(robot.target_inertia) + _shift(u)[0] / m]


def _rate_parts(model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The momentum rows of the regressor (all but the energy, the last) are linear in the
    rates: ``Y = sum_j Y_j v_j``, ``b = sum_j b_j v_j``; returns ``Y_j`` (N, nv, R-1, P)
    and ``b_j`` (N, nv, R-1)."""
    parts = [model.id_regressor(qk, np.eye(model.nv)) for qk in q]
    return np.array([Y[:, :-1] for Y, _ in parts]), np.array([b[:, :-1] for _, b in parts])


def estimate_noisy(model, q: np.ndarray, qd: np.ndarray, sigma_qd: float) -> Identification:
    """Bias-compensated generalised least squares on the momentum equations.

    With rates measured as ``qd + e``, ``e ~ N(0, sigma_qd^2 I)``, the regressor carries the
    noise too (errors in variables) and ordinary least squares is biased toward zero
    mass. The momentum rows are linear in the rates, so the noise's contribution to the
    normal equations is known and subtracted (``sum_j Y_j^T W Y_j sigma^2``); each sample is
    weighted by the inverse covariance of its residual, ``sigma^2 sum_j g_j g_j^T`` with
    ``g_j = Y_j theta + b_j`` (two passes), and the covariance of the estimate is the
    sandwich ``H^-1 (sum A^T W C W A) H^-1``. The coordinates q are taken as exact (their
    noise is not compensated; keep it well below the rates' effect).

    Parameters
    ----------
    model : Model
        The compiled model of the robot.
    q, qd : (N, nq), (N, nv) arrays
        Measured coordinates and rates over the window.
    sigma_qd : float
        Standard deviation of the rate noise [m/s, rad/s].

    Returns
    -------
    Identification
        ``h`` holds the conserved momenta and ``sigma`` the typical residual standard
        deviation of each momentum row.

    Raises
    ------
    IdentificationError
        Too few samples, or a window that does not identify theta.
    """
    N = len(q)
    if N < 3:
        raise IdentificationError(f"the window holds {N} samples; at least 3 are needed")
    Yj, bj = _rate_parts(model, q)
    R, P = Yj.shape[2:]
    Y = np.einsum("kjab,kj->kab", Yj, qd, optimize=True)
    b = np.einsum("kja,kj->ka", bj, qd, optimize=True)
    A = np.concatenate([Y, -np.broadcast_to(np.eye(R), (N, R, R))], axis=2)  # (N, R, P + R)
    s2 = float(sigma_qd) ** 2

    def solve(W):
        H = np.einsum("kai,kab,kbj->ij", A, W, A, optimize=True)
        g = np.einsum("kai,kab,kb->i", A, W, -b, optimize=True)
        H[:P, :P] -= s2 * np.einsum("kjai,kab,kjbl->il", Yj, W, Yj, optimize=True)
        g[:P] += s2 * np.einsum("kjai,kab,kjb->i", Yj, W, bj, optimize=True)
        return H, g

    W = np.broadcast_to(np.diag(1.0 / np.maximum(np.var(b, axis=0), 1e-300)), (N, R, R))
    for _ in range(3):  # weights from the residual covariance at the current estimate
        H, g = solve(W)
        s = np.sqrt(np.maximum(np.abs(np.diag(H)), 1e-300))
        cond = float(np.linalg.cond(H / np.outer(s, s)))
        if not np.isfinite(cond) or cond > MAX_CONDITION_NORMAL:
            raise _singular(cond, MAX_CONDITION_NORMAL)
        z = np.linalg.solve(H, g)
        gk = np.einsum("kjab,b->kja", Yj, z[:P], optimize=True) + bj  # (N, nv, R)
        C = s2 * np.einsum("kja,kjb->kab", gk, gk, optimize=True) + 1e-30 * np.eye(R)
        W = np.linalg.inv(C)
    Hi = np.linalg.inv(H)
    cov = Hi @ np.einsum("kai,kab,kbc,kcd,kdj->ij", A, W, C, W, A, optimize=True) @ Hi
    sigma = np.sqrt(np.mean(np.einsum("kaa->ka", C, optimize=True), axis=0))
    return Identification(theta=z[:P], cov=cov[:P, :P], h=z[P:], sigma=sigma, condition=cond, n_samples=N,
                          rows=tuple(model.id_rows[:-1]))  # fmt: skip


def _unphysical(est: Identification) -> str | None:
    """What makes the estimate not a body (mass, central inertia), or None."""
    if not est.mass > 0:
        return f"m_l = {est.mass:.4g} kg"
    J = est.inertia
    if len(J) == 1:
        return None if J[0] > 0 else f"I_l = {J[0]:.4g} kg m^2"
    lam = np.linalg.eigvalsh(np.array([[J[0], J[3], J[4]], [J[3], J[1], J[5]], [J[4], J[5], J[2]]]))
    return None if lam[0] > 0 else f"central inertia with principal moments {', '.join(f'{x:.4g}' for x in lam)} kg m^2"


def from_measurements(model, q: np.ndarray, qd: np.ndarray, scenario,
                      window: tuple[float, float] | None = None) -> tuple[Identification, str]:  # fmt: skip
    """The estimate from true samples ``q``, ``qd`` measured with the scenario's noise.

    Parameters
    ----------
    model : Model
    q, qd : (N, nq), (N, nv) arrays
        The true coordinates and rates of the window.
    scenario : ScenarioSettings
        ``noise_q``, ``noise_qd`` and ``noise_seed``.
    window : (float, float), optional
        The window's times [s], for the message of a refused estimate.

    Returns
    -------
    Identification, str
        The estimate and the name of the method.

    Raises
    ------
    IdentificationError
        The estimate is not a physical body (mass or central inertia not positive).
    """
    rng = np.random.default_rng([scenario.noise_seed, 17])  # its own stream, not the controller's sensor noise
    dq = rng.normal(0.0, 1.0, qd.shape) * scenario.noise_q
    q = np.array([model.displaced(qk, e) for qk, e in zip(q, dq)]) if scenario.noise_q else q
    qd = qd + rng.normal(0.0, 1.0, qd.shape) * scenario.noise_qd
    if scenario.noise_qd > 0:
        est, method = estimate_noisy(model, q, qd, scenario.noise_qd), "bias-compensated GLS on momentum"
    else:
        Y, b = regressor_rows(model, q, qd)
        est, method = estimate(Y, b, model.id_rows), "weighted least squares on momentum and energy"
    bad = _unphysical(est)
    if bad:
        span = f"window {window[0]:g}-{window[1]:g} s, " if window is not None else ""
        raise IdentificationError(
            f"the estimate is not a physical body ({bad}; mass and central inertia must be > 0) from {len(q)} samples "
            f"({span}noise_q = {scenario.noise_q:g}, noise_qd = {scenario.noise_qd:g}): use a longer window or less "
            "noise"
        )
    return dataclasses.replace(est, grip=model.robot.grip_point), method


def identified_robot(robot, est: Identification):
    """The robot with the identified target: its mass and central inertia, the target
    frame moved to the estimated mass centre (every grip moves with it; the grips'
    relative placement is the robot's own geometry, known).

    Parameters
    ----------
    robot : Robot
        The robot as configured (its target parameters are replaced).
    est : Identification
    """
    return robot.with_target_at(est.mass, est.c + robot.grip_point, est.inertia)
