"""The sample-and-hold loop's reference step, one for planar and spatial robots.

A run is plant steps of ``dt``; every ``n_sub``-th is a control period and every
``n_samp``-th a sample. :func:`reference_step` is one step in Python, for every robot: at a
control period the plant's guard, then from ``t_on`` the controller's input
(:func:`control_period`: the sensor measures, the controller steps, its torque is checked
and, with ``controller.saturate``, clipped), held until the next period; at a sample the
recorder; then the plant's step and the check of the state it reaches. The robots differ in
what the parts are (:class:`Plant`, :class:`Recorder`: planar ``[q; qd]`` and its eq. 28
outputs, spatial the free-flyer state and its SE(3) task), not in the loop. The compiled
kernels run chunks of the same steps (:mod:`capture_ctrl.compiled_loop`) and hand back the
steps they decline, which this function runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .errors import ConfigError

__all__ = ["LoopState", "Plant", "Recorder", "Schedule", "control_period", "reference_step"]


class Plant(Protocol):
    """What the loop needs of a plant (planar or spatial)."""

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(q, v)`` of the state ``x``.

        Parameters
        ----------
        x : array
        """
        ...

    def step(self, x: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
        """The state after ``h`` seconds of the input ``tau`` held (a new array).

        Parameters
        ----------
        x : array
        tau : array
        h : float
        """
        ...

    def outputs(self, x: np.ndarray) -> Sequence[np.ndarray]:
        """The measured output's true values ``(X, X_dot, ...)`` at ``x``.

        Parameters
        ----------
        x : array
        """
        ...

    def guard(self, t: float, x: np.ndarray) -> None:
        """Raise before a control period at a state the plant cannot be controlled from.

        Parameters
        ----------
        t : float
        x : array
        """
        ...

    def check(self, t: float, x: np.ndarray) -> None:
        """Raise after a step to a state that diverged (not finite, beyond the bounds).

        Parameters
        ----------
        t : float
        x : array
        """
        ...


class Recorder(Protocol):
    """What the loop needs of a recorder."""

    def add(self, t: float, x: np.ndarray, tau: np.ndarray, terms: Any) -> None:
        """Record the sample at ``t`` (``tau``: the input held from ``t`` on).

        Parameters
        ----------
        t : float
        x : array
        tau : array
        terms : ControlTerms or None
        """
        ...


@dataclass(frozen=True)
class Schedule:
    """The run's clock: plant step, steps per control period and per sample, control start."""

    dt: float
    n_steps: int  # whole plant steps; a last partial one (planar) lands on t_end
    n_sub: int
    n_samp: int
    t_on: float
    t_end: float


@dataclass
class LoopState:
    """What the loop carries from step to step (shared with the compiled kernels)."""

    t: float
    x: np.ndarray
    tau: np.ndarray
    terms: Any = None
    ctrl: Any = None
    identification: dict | None = None
    steps: dict = field(default_factory=lambda: {"compiled": 0, "python": 0})  # plant steps run by each loop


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
    out = ctrl.step(t, sensor.measure(q, v, outputs[0], outputs[1]))
    tau = np.asarray(out.tau, dtype=float)
    if tau.shape != (len(v),):
        base = 3 if len(v) == len(q) else 6
        raise ConfigError(f"controller {name}: step() returned tau of shape {tau.shape}, not ({len(v)},) (the base's "
                          f"{base} entries, then one per joint)")  # fmt: skip
    return (tau if saturation is None else saturation(t, tau)), out.terms


def reference_step(i: int, st: LoopState, plant: Plant, sensor: Any, clock: Schedule, name: str,
                   saturation: Callable | None = None, recorder: Recorder | None = None,
                   starting: Callable[[float], None] | None = None) -> None:  # fmt: skip
    """Plant step ``i`` in Python (module docstring); ``st`` moves to the step's end.

    Parameters
    ----------
    i : int
        The step.
    st : LoopState
    plant : Plant
    sensor : Sensor
    clock : Schedule
    name : str
        ``controller.name``, for messages.
    saturation : callable, optional
        ``controller.saturate``'s clipping.
    recorder : Recorder, optional
        Records the samples (a loop that records them itself passes None).
    starting : callable, optional
        ``starting(t)`` at each control period before the controller acts (a controller
        built at ``t_on``, from the identified target).
    """
    st.t = t = i * clock.dt
    if i % clock.n_sub == 0:
        plant.guard(t, st.x)
        if starting is not None:
            starting(t)
        if st.ctrl is not None and t >= clock.t_on - 1e-12:
            q, v = plant.split(st.x)
            st.tau, st.terms = control_period(t, q, v, plant.outputs(st.x), st.ctrl, sensor, name, saturation)
    if recorder is not None and i % clock.n_samp == 0:
        recorder.add(t, st.x, st.tau, st.terms)
    h = clock.t_end - clock.n_steps * clock.dt if i == clock.n_steps else clock.dt  # a last partial step: t_end
    st.x = plant.step(st.x, st.tau, h)
    st.t = t + h if i == clock.n_steps else (i + 1) * clock.dt  # the compiled kernels' clock, to the bit
    plant.check(st.t, st.x)
