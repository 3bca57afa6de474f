"""Identifying the captured target's inertia from the free motion after the capture.

After the welds close and before control starts, no external force acts: the linear and
angular momentum and the kinetic energy of robot + target are constant. Each is linear in
``theta = [m_l, m_l c_x, m_l c_y, I_l + m_l |c|^2]`` (``c``: the target's mass centre seen
from the primary grip point, in the target frame), with a regressor the generator derives
(``id_regressor``: ``h(t) = Y(q, qd) theta + b(q, qd)``, exact, SymPy -> C). Every sample
of the window gives four equations ``Y_t theta - h = -b_t`` in the eight unknowns
``[theta; h]`` (``h``: the four conserved values, unknown too).

Noise model: the robot's coordinates and rates are measured with independent Gaussian
errors of standard deviation ``scenario.noise_q`` [m, rad] and ``scenario.noise_qd``
[m/s, rad/s] per sample. The estimate is weighted least squares, each kind of equation
(P_x, P_y, L_z, T) weighted by the inverse of its own residual variance (two passes);
its covariance is ``(A^T W A)^-1`` and the 3-sigma intervals follow (the derived ``m_l``,
``c``, ``I_l`` by the delta method). Identifiability: the columns of ``Y`` must vary over
the window, i.e. the target must rotate and its grip point move; a target at rest (or a
window of one sample) gives a singular system, refused with its condition number.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CaptureCtrlError

__all__ = [
    "Identification",
    "IdentificationError",
    "RecursiveLS",
    "estimate",
    "estimate_noisy",
    "from_measurements",
    "identified_robot",
    "regressor_rows",
    "truth",
]

#: Largest condition number of the column-scaled normal equations that identifies theta.
MAX_CONDITION = 1e10
ROWS = ("P_x", "P_y", "L_z", "T")


class IdentificationError(CaptureCtrlError, ValueError):
    """The data cannot identify the target's parameters."""


@dataclass(frozen=True)
class Identification:
    """An estimate of the target and its uncertainty."""

    theta: np.ndarray  # (4,) [m_l, m_l c_x, m_l c_y, I_l + m_l |c|^2]
    cov: np.ndarray  # (4, 4) covariance of theta
    h: np.ndarray  # (4,) the conserved [P_x, P_y, L_z, T]
    sigma: np.ndarray  # (4,) residual standard deviation of each kind of equation
    condition: float  # of the column-scaled normal equations
    n_samples: int

    @property
    def m_l(self) -> float:
        """Target mass [kg]."""
        return float(self.theta[0])

    @property
    def c(self) -> np.ndarray:
        """Mass centre from the primary grip point, target frame [m]."""
        return self.theta[1:3] / self.theta[0]

    @property
    def I_l(self) -> float:
        """Central inertia [kg m^2]."""
        return float(self.theta[3] - self.theta[0] * (self.c @ self.c))

    def std(self) -> dict[str, float]:
        """Standard deviations of ``m_l``, ``c_x``, ``c_y``, ``I_l`` (delta method)."""
        m, mc = self.theta[0], self.theta[1:3]
        J = np.zeros((4, 4))  # d(m, c_x, c_y, I) / d(theta)
        J[0, 0] = 1.0
        J[1:3, 0] = -mc / m**2
        J[1:3, 1:3] = np.eye(2) / m
        J[3, 0] = (mc @ mc) / m**2
        J[3, 1:3] = -2 * mc / m
        J[3, 3] = 1.0
        var = np.diag(J @ self.cov @ J.T)
        return dict(zip(("m_l", "c_x", "c_y", "I_l"), np.sqrt(np.maximum(var, 0.0)).tolist()))

    def as_dict(self) -> dict:
        """The estimate, its standard deviations and 3-sigma intervals, as JSON data."""
        est = {"m_l": self.m_l, "c_x": float(self.c[0]), "c_y": float(self.c[1]), "I_l": self.I_l}
        std = self.std()
        return {"estimate": est, "std": std,
                "interval_3sigma": {k: [est[k] - 3 * std[k], est[k] + 3 * std[k]] for k in est},
                "theta": self.theta.tolist(), "theta_cov": self.cov.tolist(),
                "conserved": dict(zip(ROWS, self.h.tolist())),
                "residual_std": dict(zip(ROWS, self.sigma.tolist())), "condition": self.condition,
                "samples": self.n_samples}  # fmt: skip


def regressor_rows(model, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Y`` (N, 4, 4) and ``b`` (N, 4) of the samples ``q``, ``qd`` (N, n).

    Parameters
    ----------
    model : Model
        The compiled model of the robot (its target parameters are not used).
    q, qd : (N, n) arrays
        Measured robot coordinates and rates.
    """
    f = model.fn("id_regressor")
    Y, b = np.zeros((len(q), 4, 4)), np.zeros((len(q), 4))
    for k in range(len(q)):
        Yk, bk = f.into(q[k], qd[k], model.p)
        Y[k], b[k] = Yk, bk
    return Y, b


def _system(Y: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stacked ``A z = r`` with ``z = [theta; h]``, and the kind (0-3) of each row."""
    N = len(Y)
    A = np.zeros((4 * N, 8))
    A[:, :4] = Y.reshape(4 * N, 4)
    A[:, 4:] = -np.tile(np.eye(4), (N, 1))
    return A, -b.reshape(4 * N), np.tile(np.arange(4), N)


def _wls(A, r, w):
    scale = np.sqrt((A**2 * w[:, None]).sum(axis=0))
    scale[scale == 0] = 1.0
    As = A * np.sqrt(w)[:, None] / scale
    cond = float(np.linalg.cond(As.T @ As))
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        raise IdentificationError(
            f"the window does not identify the target: the normal equations have condition number {cond:.3g} "
            f"(> {MAX_CONDITION:g}); the target must rotate and its grip point move during the window (a target at "
            "rest, or too short a window, cannot be identified)"
        )
    z, *_ = np.linalg.lstsq(As, r * np.sqrt(w), rcond=None)
    cov = np.linalg.inv(As.T @ As) / np.outer(scale, scale)
    return z / scale, cov, cond


def estimate(Y: np.ndarray, b: np.ndarray) -> Identification:
    """Weighted least squares over a window (see the module docstring).

    Parameters
    ----------
    Y : (N, 4, 4) array
        Regressor of each sample.
    b : (N, 4) array
        Its constant part.

    Returns
    -------
    Identification

    Raises
    ------
    IdentificationError
        The window does not identify theta (condition number named).
    """
    if len(Y) < 3:
        raise IdentificationError(f"the window holds {len(Y)} samples; at least 3 are needed for 8 unknowns")
    A, r, kind = _system(Y, b)
    w = 1.0 / np.maximum(np.var(b, axis=0), 1e-300)[kind]  # first pass: each kind scaled by its spread
    z, cov, cond = _wls(A, r, w)
    res = A @ z - r
    dof = max(len(Y) - 2, 1)  # 8 unknowns over 4 kinds of equation
    sigma = np.sqrt(np.array([np.sum(res[kind == j] ** 2) / dof for j in range(4)]))
    floor = 1e-15 * np.maximum(np.abs(b).max(axis=0), 1.0)  # rounding: a noise-free window
    w = 1.0 / np.maximum(sigma, floor)[kind] ** 2
    z, cov, cond = _wls(A, r, w)
    return Identification(theta=z[:4], cov=cov[:4, :4], h=z[4:], sigma=sigma, condition=cond, n_samples=len(Y))


class RecursiveLS:
    """Recursive weighted least squares on the same equations, usable online.

    Samples are added one at a time (``update``); :meth:`solution` equals the batch
    estimate with the same weights. The information matrix is accumulated, so the cost
    per sample is constant.

    Parameters
    ----------
    weights : (4,) array
        Weight of each kind of equation (P_x, P_y, L_z, T), the inverse noise variances.
    """

    def __init__(self, weights):
        self.w = np.asarray(weights, dtype=float)
        self.info = np.zeros((8, 8))
        self.rhs = np.zeros(8)
        self.n = 0

    def update(self, Y: np.ndarray, b: np.ndarray) -> None:
        """Add one sample: ``Y`` (4, 4), ``b`` (4,).

        Parameters
        ----------
        Y : (4, 4) array
        b : (4,) array
        """
        A = np.hstack([Y, -np.eye(4)])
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
        if not np.isfinite(cond) or cond > MAX_CONDITION:
            raise IdentificationError(f"not identifiable yet after {self.n} samples (condition number {cond:.3g})")
        z = np.linalg.solve(self.info, self.rhs)
        return z[:4], np.linalg.inv(self.info)[:4, :4]


def truth(robot) -> dict[str, float]:
    """The target's true ``m_l``, ``c_x``, ``c_y``, ``I_l`` of a robot description.

    Parameters
    ----------
    robot : Robot
    """
    grip = next(a.grip for a in robot.arms if a.grip)
    return {"m_l": robot.target_mass, "c_x": 0.0 - grip.x, "c_y": 0.0 - grip.y, "I_l": robot.target_inertia}


def _rate_parts(model, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The momentum rows of the regressor are linear in the rates: ``Y = sum_j Y_j qd_j``,
    ``b = sum_j b_j qd_j``; returns ``Y_j`` (N, n, 3, 4) and ``b_j`` (N, n, 3)."""
    f, n = model.fn("id_regressor"), model.n
    Yj, bj = np.zeros((len(q), n, 3, 4)), np.zeros((len(q), n, 3))
    eye = np.eye(n)
    for k in range(len(q)):
        for j in range(n):
            Y, b = f.into(q[k], eye[j], model.p)
            Yj[k, j], bj[k, j] = Y[:3], b[:3]
    return Yj, bj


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
    q, qd : (N, n) arrays
        Measured coordinates and rates over the window.
    sigma_qd : float
        Standard deviation of the rate noise [m/s, rad/s].

    Returns
    -------
    Identification
        ``h`` holds the conserved momentum ``[P_x, P_y, L_z]`` and ``sigma`` the typical
        residual standard deviation of each momentum row.

    Raises
    ------
    IdentificationError
        Too few samples, or a window that does not identify theta.
    """
    N = len(q)
    if N < 3:
        raise IdentificationError(f"the window holds {N} samples; at least 3 are needed")
    Yj, bj = _rate_parts(model, q)
    Y = np.einsum("kjab,kj->kab", Yj, qd)
    b = np.einsum("kja,kj->ka", bj, qd)
    A = np.concatenate([Y, -np.broadcast_to(np.eye(3), (N, 3, 3))], axis=2)  # (N, 3, 7)
    s2 = float(sigma_qd) ** 2

    def solve(W):
        H = np.einsum("kai,kab,kbj->ij", A, W, A)
        g = np.einsum("kai,kab,kb->i", A, W, -b)
        H[:4, :4] -= s2 * np.einsum("kjai,kab,kjbl->il", Yj, W, Yj)
        g[:4] += s2 * np.einsum("kjai,kab,kjb->i", Yj, W, bj)
        return H, g

    W = np.broadcast_to(np.diag(1.0 / np.maximum(np.var(b, axis=0), 1e-300)), (N, 3, 3))
    for _ in range(3):  # weights from the residual covariance at the current estimate
        H, g = solve(W)
        s = np.sqrt(np.maximum(np.abs(np.diag(H)), 1e-300))
        cond = float(np.linalg.cond(H / np.outer(s, s)))
        if not np.isfinite(cond) or cond > MAX_CONDITION:
            raise IdentificationError(
                f"the window does not identify the target: the normal equations have condition number {cond:.3g} "
                f"(> {MAX_CONDITION:g}); the target must rotate and its grip point move during the window"
            )
        z = np.linalg.solve(H, g)
        gk = np.einsum("kjab,b->kja", Yj, z[:4]) + bj  # (N, n, 3)
        C = s2 * np.einsum("kja,kjb->kab", gk, gk) + 1e-30 * np.eye(3)
        W = np.linalg.inv(C)
    Hi = np.linalg.inv(H)
    cov = Hi @ np.einsum("kai,kab,kbc,kcd,kdj->ij", A, W, C, W, A) @ Hi
    sigma = np.sqrt(np.mean(np.einsum("kaa->ka", C), axis=0))
    return Identification(theta=z[:4], cov=cov[:4, :4], h=z[4:], sigma=sigma, condition=cond, n_samples=N)


def from_measurements(model, q: np.ndarray, qd: np.ndarray, scenario,
                      window: tuple[float, float] | None = None) -> tuple[Identification, str]:  # fmt: skip
    """The estimate from true samples ``q``, ``qd`` measured with the scenario's noise.

    Parameters
    ----------
    model : Model
    q, qd : (N, n) arrays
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
    q = q + rng.normal(0.0, 1.0, q.shape) * scenario.noise_q
    qd = qd + rng.normal(0.0, 1.0, qd.shape) * scenario.noise_qd
    if scenario.noise_qd > 0:
        est, method = estimate_noisy(model, q, qd, scenario.noise_qd), "bias-compensated GLS on momentum"
    else:
        est, method = estimate(*regressor_rows(model, q, qd)), "weighted least squares on momentum and energy"
    if not (est.m_l > 0 and est.I_l > 0):
        bad = f"m_l = {est.m_l:.4g} kg" if not est.m_l > 0 else f"I_l = {est.I_l:.4g} kg m^2"
        span = f"window {window[0]:g}-{window[1]:g} s, " if window is not None else ""
        raise IdentificationError(
            f"the estimate is not a physical body ({bad}; mass and central inertia must be > 0) from {len(q)} samples "
            f"({span}noise_q = {scenario.noise_q:g}, noise_qd = {scenario.noise_qd:g}): use a longer window or less "
            "noise"
        )
    return est, method


def identified_robot(robot, est: Identification):
    """The robot with the identified target: its mass and inertia, every grip moved so
    that the mass centre sits at ``c`` from the primary grip (the grips' relative
    placement is the robot's own geometry, known).

    Parameters
    ----------
    robot : Robot
        The robot as configured (its target parameters are replaced).
    est : Identification
    """
    from .robot import Arm, Grip, PlanarRobot

    primary = next(a.grip for a in robot.arms if a.grip)
    shift = np.array([-est.c[0] - primary.x, -est.c[1] - primary.y])

    def moved(a):
        return Arm(a.name, a.d, a.psi, a.links, Grip(a.grip.x + shift[0], a.grip.y + shift[1], a.grip.alpha), a.rest)

    arms = tuple(a if a.grip is None else moved(a) for a in robot.arms)
    return PlanarRobot(robot.base_mass, robot.base_inertia, est.m_l, max(est.I_l, 1e-9), arms)
