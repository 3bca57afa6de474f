"""The plant: the true closed-chain system (eq. 17) with its plant-only disturbance."""

from __future__ import annotations

import numpy as np

from .model import PlanarModel

__all__ = ["Plant"]


class Plant:
    """The compiled model at the true parameters, stepped by the generated RK4 + projection.

    The state is ``x = [q; qd]``, all robot coordinates and rates: the plant singles out
    no coordinate as dependent, so it is regular wherever the closed chain is (the
    paper's partition of eq. 12-17 is singular where the right arm is straight; see
    docs/model.md).

    Parameters
    ----------
    model : PlanarModel
        The compiled model at the true physical parameters.
    disturbance : (n_dist,) array, optional
        Plant-only forces ``d`` of :meth:`PlanarModel.disturbance` (default none).
    """

    def __init__(self, model: PlanarModel, disturbance=None):
        self.model = model
        self.d = model.no_disturbance.copy() if disturbance is None else np.asarray(disturbance, dtype=float)
        self._step, self._outputs, self._guards = model.fn("step"), model.fn("outputs"), model.fn("chain_guards")
        self._h = np.zeros(1)

    def step(self, x: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
        """The state ``x = [q; qd]`` after ``h`` seconds of input ``tau`` (n,) held.

        One RK4 step of the welded system driven by ``tau + tau_d`` (the acceleration by
        the null-space method), then the pose and the rates are put back on the welds.
        Returns a new array.

        Parameters
        ----------
        x : (2 n,) array
            State ``[q; qd]``.
        tau : (n,) array
            Inputs held over the step.
        h : float
            Step [s].
        """
        self._h[0] = h
        return self._step.into(x, tau, self.model.p, self._h, self.d)[0].copy()

    def outputs(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(X, X_dot, weld, invariants)`` at ``x``: output (eq. 28-29), the weld
        residuals, and ``[T, P_x, P_y, L_z]``. Buffers, overwritten by the next call.

        Parameters
        ----------
        x : (2 n,) array
            State ``[q; qd]``.
        """
        n = self.model.n
        X, X_dot, weld, inv = self._outputs.into(x[:n], x[n:], self.model.p)
        return X, X_dot, weld, inv

    def guard(self, t: float, x: np.ndarray, max_condition: float) -> None:
        """Raise :class:`SingularConfigurationError` if the closed chain itself is singular
        or ill-conditioned at ``x`` (its weld Jacobian, its projected mass matrix; a cheap
        bound first, the exact value only if needed).

        Parameters
        ----------
        t : float
            Time [s], for the message.
        x : (2 n,) array
            State ``[q; qd]``.
        max_condition : float
            The bound.
        """
        q = x[: self.model.n]
        if not self._guards.into(q, self.model.p)[0].max() <= max_condition:  # NaN fails too
            self.model.check_chain(t, q, max_condition)
