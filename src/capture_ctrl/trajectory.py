"""Desired outputs X_d(t): regulation to the capture pose, or a quintic rest-to-rest move."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Reference"]


@dataclass(frozen=True)
class Reference:
    """``X_d(t) = X_0 + s((t - t0) / T) * move`` with the quintic ``s = 10 u^3 - 15 u^4 + 6 u^5``
    (zero rate and acceleration at both ends); ``move = 0`` is regulation to ``X_0``.

    Attributes
    ----------
    X0 : (6,) start pose (the capture pose) [m, m, rad, m, m, rad]
    move : (6,) displacement reached at ``t0 + T``
    t0, T : start and duration of the move [s]
    """

    X0: np.ndarray
    move: np.ndarray
    t0: float = 0.0
    T: float = 1.0

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X_d, X_d_dot, X_d_ddot)`` at time t."""
        u = min(max((t - self.t0) / self.T, 0.0), 1.0)
        s = u**3 * (10 - 15 * u + 6 * u**2)
        if 0.0 < u < 1.0:
            ds = 30 * u**2 * (1 - u) ** 2 / self.T
            dds = 60 * u * (1 - u) * (1 - 2 * u) / self.T**2
        else:
            ds = dds = 0.0
        return self.X0 + s * self.move, ds * self.move, dds * self.move
