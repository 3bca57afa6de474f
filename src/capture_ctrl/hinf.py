"""The H-infinity term (paper eq. 36-39): error dynamics, Riccati equation, robust gain."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .errors import RiccatiError

__all__ = ["HinfDesign", "design_hinf", "error_dynamics"]


def error_dynamics(K_p, K_v) -> tuple[np.ndarray, np.ndarray]:
    """A (12, 12) and B (12, 6) of eq. 37 for diagonal gains K_p, K_v (6 entries each)."""
    Z, eye = np.zeros((6, 6)), np.eye(6)
    A = np.block([[Z, eye], [-np.diag(K_p), -np.diag(K_v)]])
    B = np.vstack([Z, eye])
    return A, B


@dataclass(frozen=True)
class HinfDesign:
    """Solution of eq. 39 and the gains it gives.

    ``mu = M_X_hat @ gain @ y`` (eq. 38) with ``gain = Gamma^-1 B^T P`` (6, 12), and the
    adaptive law of eq. 40 uses ``B^T P`` (6, 12).
    """

    A: np.ndarray
    B: np.ndarray
    P: np.ndarray  # (12, 12) symmetric positive definite
    Q: np.ndarray
    Gamma: np.ndarray  # (6,) diagonal
    omega: float
    residual: float  # max |PA + A^T P + P B (omega^-2 I - 2 Gamma^-1) B^T P + Q|

    @property
    def BtP(self) -> np.ndarray:
        return self.B.T @ self.P

    @property
    def gain(self) -> np.ndarray:
        return self.BtP / self.Gamma[:, None]


def design_hinf(K_p, K_v, Q, Gamma, omega: float) -> HinfDesign:
    """Solve eq. 39, ``PA + A^T P + P B (omega^-2 I - 2 Gamma^-1) B^T P = -Q``.

    This is the standard continuous algebraic Riccati equation with
    ``R^-1 = 2 Gamma^-1 - omega^-2 I``, so a positive definite P exists (for A Hurwitz,
    Q > 0) when and only when that matrix is positive definite, i.e. ``Gamma_ii < 2 omega^2``
    for every i (Chen, Lee & Chang 1996, the paper's ref. 29). The printed identity of
    eq. 39 is 12 x 12; it must be 6 x 6 (model.md).

    Raises
    ------
    RiccatiError
        If ``2 Gamma^-1 - omega^-2 I`` is not positive definite (message with the values
        and the ones that would satisfy it), or if the solver's P fails its checks.
    """
    Gamma = np.asarray(Gamma, dtype=float)
    Q = np.diag(np.asarray(Q, dtype=float)) if np.ndim(Q) == 1 else np.asarray(Q, dtype=float)
    R_inv = 2.0 / Gamma - 1.0 / omega**2
    if np.any(R_inv <= 0):
        i = int(np.argmin(R_inv))
        raise RiccatiError(
            "eq. 39 has no positive definite solution: 2 Gamma^-1 - omega^-2 I must be positive definite, "
            f"but with omega = {omega:g} and Gamma_{i + 1}{i + 1} = {Gamma[i]:g} its entry is "
            f"2/{Gamma[i]:g} - 1/{omega:g}^2 = {R_inv[i]:g}; it is satisfied by Gamma_ii < 2 omega^2 = "
            f"{2 * omega**2:g} or by omega > sqrt(max Gamma_ii / 2) = {np.sqrt(Gamma.max() / 2):.4g} "
            "(preset 'corrected' uses omega = 0.5)"
        )
    A, B = error_dynamics(K_p, K_v)
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, np.diag(1.0 / R_inv))
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise RiccatiError(f"eq. 39: the Riccati solver failed: {exc}") from exc
    P = (P + P.T) / 2
    res = P @ A + A.T @ P + P @ B @ np.diag(-R_inv) @ B.T @ P + Q
    residual = float(np.abs(res).max())
    eig_min = float(np.linalg.eigvalsh(P).min())
    if not np.isfinite(residual) or residual > 1e-8 * max(1.0, np.abs(Q).max()) or eig_min <= 0:
        raise RiccatiError(
            f"eq. 39: solution rejected (residual {residual:.3g}, smallest eigenvalue of P {eig_min:.3g})"
        )
    return HinfDesign(A=A, B=B, P=P, Q=Q, Gamma=Gamma, omega=float(omega), residual=residual)
