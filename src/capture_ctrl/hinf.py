"""The H-infinity term (paper eq. 36-39): error dynamics, Riccati equation, robust gain."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import RiccatiError

__all__ = ["HinfDesign", "design_hinf", "error_dynamics", "hamiltonian"]


def error_dynamics(K_p, K_v) -> tuple[np.ndarray, np.ndarray]:
    """A (2 n_x, 2 n_x) and B (2 n_x, n_x) of eq. 37 for diagonal gains K_p, K_v (n_x
    entries each: 6 for the planar task).

    Parameters
    ----------
    K_p, K_v : (n_x,) arrays
        Diagonals of the gains of eq. 34.
    """
    nx = len(K_p)
    Z, eye = np.zeros((nx, nx)), np.eye(nx)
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


def _diag_text(v: np.ndarray) -> str:
    return f"{v[0]:g} I" if np.all(v == v[0]) else "diag(" + ", ".join(f"{x:g}" for x in v) + ")"


def hamiltonian(A, B, Q, R_inv) -> np.ndarray:
    """The Hamiltonian (24, 24) of eq. 39 written as ``A^T P + P A - P G P + Q = 0``,
    ``G = B diag(R_inv) B^T``, ``R_inv = 2 Gamma^-1 - omega^-2 I`` (may be indefinite).

    Parameters
    ----------
    A, B : arrays
        The error dynamics of eq. 37.
    Q : (12, 12) array
        Weight of eq. 39.
    R_inv : (6,) array
        Diagonal of ``2 Gamma^-1 - omega^-2 I``.
    """
    G = B @ np.diag(R_inv) @ B.T
    return np.block([[A, -G], [-Q, -A.T]])


def design_hinf(K_p, K_v, Q, Gamma, omega: float) -> HinfDesign:
    """Solve eq. 39, ``PA + A^T P + P B (omega^-2 I - 2 Gamma^-1) B^T P = -Q``.

    This is a continuous algebraic Riccati equation with the possibly indefinite weight
    ``R^-1 = 2 Gamma^-1 - omega^-2 I``. Solvability is decided from its Hamiltonian: a
    stabilising solution exists when no eigenvalue lies on the imaginary axis; it is then
    computed (SciPy's ``solve_continuous_are``) and accepted when it is symmetric
    positive definite, satisfies eq. 39 and makes ``A - B R^-1 B^T P`` Hurwitz.
    ``R^-1 > 0``, i.e. ``Gamma_ii < 2 omega^2`` (Chen, Lee & Chang 1996, the paper's
    ref. 29), is sufficient, not necessary: ``omega = 0.5, Gamma = 0.51 I`` breaks it and
    has a solution. The printed identity of eq. 39 is 12 x 12; it must be 6 x 6 (model.md).

    Parameters
    ----------
    K_p, K_v : (6,) arrays
        Diagonals of the gains, which define A (eq. 37).
    Q : (12,) or (12, 12) array
        The weight of eq. 39 (a vector is its diagonal).
    Gamma : (6,) array
        Diagonal of the H-infinity gain matrix (eq. 38).
    omega : float
        The attenuation index.

    Returns
    -------
    HinfDesign

    Raises
    ------
    RiccatiError
        The Hamiltonian has eigenvalues on the imaginary axis (the message gives their
        number, the values and presets that solve it), or the solution fails a check.
    """
    import scipy.linalg  # here, not at import: `capture-ctrl --help` and `show` need no SciPy

    Gamma = np.asarray(Gamma, dtype=float)
    Q = np.diag(np.asarray(Q, dtype=float)) if np.ndim(Q) == 1 else np.asarray(Q, dtype=float)
    R_inv = 2.0 / Gamma - 1.0 / omega**2
    A, B = error_dynamics(K_p, K_v)
    ev = np.linalg.eigvals(hamiltonian(A, B, Q, R_inv))
    on_axis = int(np.sum(np.abs(ev.real) <= 1e-9 * max(1.0, np.abs(ev).max())))
    if on_axis:
        raise RiccatiError(
            f"eq. 39 has no stabilising positive definite solution for omega = {omega:g}, Gamma = "
            f"{_diag_text(Gamma)}: its Hamiltonian has {on_axis} eigenvalues on the imaginary axis "
            f"(2 Gamma^-1 - omega^-2 I = {_diag_text(R_inv)}). A sufficient condition is "
            f"2 Gamma^-1 - omega^-2 I > 0, i.e. Gamma_ii < 2 omega^2 = {2 * omega**2:g} or omega > "
            f"sqrt(max Gamma_ii / 2) = {np.sqrt(Gamma.max() / 2):.4g}; presets 'corrected' (omega = 0.5) and "
            f"'gamma-reduced' (Gamma = 0.004 I) solve it"
        )
    try:
        if np.all(np.abs(R_inv) > 1e-12 * np.abs(2.0 / Gamma).max()):
            P = scipy.linalg.solve_continuous_are(A, B, Q, np.diag(1.0 / R_inv))
        else:  # Gamma_ii = 2 omega^2: no quadratic term there (eq. 39 is a Lyapunov equation if all are)
            P = _stable_subspace_solution(hamiltonian(A, B, Q, R_inv))
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError) as exc:
        raise RiccatiError(f"eq. 39: the Riccati solver failed for omega = {omega:g}, Gamma = {_diag_text(Gamma)}: "
                           f"{exc}") from None  # fmt: skip
    P = (P + P.T) / 2
    res = P @ A + A.T @ P + P @ B @ np.diag(-R_inv) @ B.T @ P + Q
    residual = float(np.abs(res).max())
    eig_min = float(np.linalg.eigvalsh(P).min())
    closed = float(np.linalg.eigvals(A - B @ np.diag(R_inv) @ B.T @ P).real.max())
    if not np.isfinite(residual) or residual > 1e-8 * max(1.0, np.abs(Q).max()) or eig_min <= 0 or closed >= 0:
        raise RiccatiError(
            f"eq. 39: solution rejected for omega = {omega:g}, Gamma = {_diag_text(Gamma)} (residual {residual:.3g}, "
            f"smallest eigenvalue of P {eig_min:.3g}, closed-loop spectral abscissa {closed:.3g})"
        )
    return HinfDesign(A=A, B=B, P=P, Q=Q, Gamma=Gamma, omega=float(omega), residual=residual)


def _stable_subspace_solution(Hm: np.ndarray) -> np.ndarray:
    """``P = U21 U11^-1`` from the stable invariant subspace of the Hamiltonian (ordered real
    Schur form); valid for any weight G, also a singular one."""
    import scipy.linalg

    n = Hm.shape[0] // 2
    _, Z, sdim = scipy.linalg.schur(Hm, output="real", sort="lhp")
    if sdim != n:
        raise np.linalg.LinAlgError(f"the Hamiltonian has {sdim} stable eigenvalues, not {n}")
    return np.linalg.solve(Z[:n, :n].T, Z[n:, :n].T).T
