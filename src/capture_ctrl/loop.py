"""What the planar and the spatial sample-and-hold loops share (the Python reference of
either): one control period, from the plant's state to the input held until the next.

The loops differ in what the plant and the recorder are (planar: ``[q; qd]`` and its eq. 28
outputs; spatial: the free-flyer state and the SE(3) task), not in a period: the sensor
measures, the controller steps, its torque is checked and, with ``controller.saturate``,
clipped (:class:`capture_ctrl.limits.Saturation`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from .errors import ConfigError

__all__ = ["control_period"]


def control_period(t: float, q: np.ndarray, v: np.ndarray, outputs: Sequence[np.ndarray], ctrl: Any,
                   sensor: Any, name: str, saturation: Callable | None = None) -> tuple[np.ndarray, Any]:  # fmt: skip
    """The input to hold from ``t`` on, and the terms of eq. 34 that made it.

    Parameters
    ----------
    t : float
        The period's time [s].
    q, v : arrays
        The plant's coordinates and rates.
    outputs : (X, X_dot)
        The measured output's true values (the sensor adds its noise).
    ctrl : Controller protocol
        ``step(t, y) -> ControlOutput``.
    sensor : Sensor
    name : str
        ``controller.name``, for the message of a bad torque.
    saturation : callable, optional
        ``saturation(t, tau) -> tau`` (``controller.saturate``).

    Raises
    ------
    ConfigError
        The controller returned a torque that is not one entry per rate.
    """
    out = ctrl.step(t, sensor.measure(q, v, *outputs))
    tau = np.asarray(out.tau, dtype=float)
    if tau.shape != (len(v),):
        base = 3 if len(v) == len(q) else 6
        raise ConfigError(f"controller {name}: step() returned tau of shape {tau.shape}, not ({len(v)},) (the base's "
                          f"{base} entries, then one per joint)")  # fmt: skip
    return (tau if saturation is None else saturation(t, tau)), out.terms
