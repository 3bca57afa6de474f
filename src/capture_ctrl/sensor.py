"""The sensor: what the controller gets from the plant, with seeded measurement noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ScenarioSettings

__all__ = ["Measurement", "Sensor"]


@dataclass(frozen=True)
class Measurement:
    """One sample of the sensor.

    The controller evaluates its own model at the state ``(q, qd)`` and forms its
    errors from the measured output ``X``, ``X_dot`` (eq. 28-30).
    """

    q: np.ndarray  # (n,) robot pose
    qd: np.ndarray  # (n,) robot rates
    X: np.ndarray  # (6,) measured output [m, m, rad, m, m, rad]
    X_dot: np.ndarray  # (6,) its rate


class Sensor:
    """Adds seeded Gaussian noise to the plant's true output.

    Parameters
    ----------
    noise_X, noise_X_dot : (6,) arrays
        Standard deviations on X [m, rad] and X_dot [m/s, rad/s]; zero means exact.
    seed : int
        Seed of the noise generator.
    """

    def __init__(self, noise_X, noise_X_dot, seed: int = 1):
        self.noise_X = np.asarray(noise_X, dtype=float)
        self.noise_X_dot = np.asarray(noise_X_dot, dtype=float)
        self.noisy = bool(np.any(self.noise_X) or np.any(self.noise_X_dot))
        self._rng = np.random.default_rng(seed)

    @classmethod
    def from_settings(cls, scenario: ScenarioSettings) -> Sensor:
        """The sensor of a ``[scenario]`` table (``noise_X``, ``noise_X_dot``, ``noise_seed``).

        Parameters
        ----------
        scenario : ScenarioSettings
            The ``[scenario]`` table.
        """
        return cls(scenario.noise_X, scenario.noise_X_dot, scenario.noise_seed)

    def measure(self, q, qd, X, X_dot) -> Measurement:
        """The measurement of the true state ``(q, qd)`` with true output ``(X, X_dot)``.

        Parameters
        ----------
        q : (n,) array
        qd : (n,) array
        X, X_dot : (6,) arrays
            The plant's output (eq. 28-29) at that state.

        Returns
        -------
        Measurement
        """
        X, X_dot = np.array(X, dtype=float), np.array(X_dot, dtype=float)
        if self.noisy:
            X = X + self._rng.normal(0.0, self.noise_X)
            X_dot = X_dot + self._rng.normal(0.0, self.noise_X_dot)
        return Measurement(q=np.array(q, dtype=float), qd=np.array(qd, dtype=float), X=X, X_dot=X_dot)
