"""The plant: the true closed-chain system (eq. 17) with its plant-only disturbance."""

from __future__ import annotations

import numpy as np

from .model import Model

__all__ = ["Plant"]


class Plant:
    """The compiled model at the true parameters, stepped by the generated RK4 + projection.

    Parameters
    ----------
    model : Model
        The compiled model at the true physical parameters.
    disturbance : (n_dist,) array, optional
        Plant-only forces ``d`` of :meth:`Model.disturbance` (default none).
    """

    def __init__(self, model: Model, disturbance=None):
        self.model = model
        self.d = model.no_disturbance.copy() if disturbance is None else np.asarray(disturbance, dtype=float)
        self._step, self._outputs, self._guards = model.fn("step"), model.fn("outputs"), model.fn("guards")
        self._h = np.zeros(1)

    def step(self, x: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
        """The state ``x = [q; qfd]`` after ``h`` seconds of input ``tau`` (n,) held.

        One RK4 step of eq. 17 driven by ``U (tau + tau_d)``, then the right arm is put
        back on its weld (Newton). Returns a new array.

        Parameters
        ----------
        x : (n + n_f,) array
            State ``[q; qfd]``.
        tau : (n,) array
            Inputs held over the step.
        h : float
            Step [s].
        """
        self._h[0] = h
        return self._step.into(x, tau, self.model.p, self._h, self.d)[0].copy()

    def outputs(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(X, X_dot, weld, invariants)`` at ``x``: output (eq. 28-29), the six weld
        residuals, and ``[T, P_x, P_y, L_z]``. Buffers, overwritten by the next call.

        Parameters
        ----------
        x : (n + n_f,) array
            State ``[q; qfd]``.
        """
        n = self.model.n
        return tuple(self._outputs.into(x[:n], x[n:], self.model.p))

    def guard(self, t: float, x: np.ndarray, max_condition: float) -> None:
        """Raise :class:`SingularConfigurationError` if the plant's G_R, J_lL, J_0 or M_bar
        is ill-conditioned at ``x`` (a cheap bound first, the exact value only if needed).

        Parameters
        ----------
        t : float
            Time [s], for the message.
        x : (n + n_f,) array
            State ``[q; qfd]``.
        max_condition : float
            The bound.
        """
        n = self.model.n
        if not self._guards.into(x[:n], x[n:], self.model.p)[0].max() <= max_condition:  # NaN fails too
            self.model.check_condition(t, x[:n], max_condition)
