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

    #: Samples of noise drawn at a time (the stream is the same as one draw per sample).
    BLOCK = 1024

    def __init__(self, noise_X, noise_X_dot, seed: int = 1):
        self.noise_X = np.asarray(noise_X, dtype=float)
        self.noise_X_dot = np.asarray(noise_X_dot, dtype=float)
        self.noisy = bool(np.any(self.noise_X) or np.any(self.noise_X_dot))
        self._rng = np.random.default_rng(seed)
        self._scale = np.concatenate([self.noise_X, self.noise_X_dot])
        self._rows, self._next = np.zeros((0, self._scale.size)), 0

    def noise(self, k: int) -> np.ndarray:
        """The noise ``[on X; on X_dot]`` of the next ``k`` samples (k, 2 n_x), not yet
        consumed (:meth:`consume`); a C-contiguous view, drawn as needed.

        Parameters
        ----------
        k : int
            Samples.
        """
        if self._rows.shape[0] - self._next < k:  # scale * z is what Generator.normal(0, scale) returns
            fresh = self._rng.standard_normal((max(k, self.BLOCK), self._scale.size)) * self._scale
            self._rows, self._next = np.concatenate([self._rows[self._next :], fresh]), 0
        return self._rows[self._next : self._next + k]

    def consume(self, k: int) -> None:
        """Mark the next ``k`` samples of :meth:`noise` as used.

        Parameters
        ----------
        k : int
            Samples.
        """
        self._next += k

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
            row = self.noise(1)[0]
            self.consume(1)
            X, X_dot = X + row[: X.size], X_dot + row[X.size :]
        return Measurement(q=np.array(q, dtype=float), qd=np.array(qd, dtype=float), X=X, X_dot=X_dot)
