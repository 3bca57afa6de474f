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

A free phase (no control period acts in it: before ``t_on``, or the whole run without a
controller) may instead run as :func:`free_phase` (``simulation.integrator = "dop853"``, the
default): the generated error-controlled pair takes the steps its tolerances need, with
the weld projection after each accepted one, lands on the phase's end, and the samples in
between come from its dense output. The step-size rule is SciPy's for DOP853; the compiled
driver (``cc_free_run``, core/kernels/loop.c) does the same arithmetic, so both loops give
the same samples.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from .errors import ConfigError

__all__ = ["FreeStats", "GeneratedPair", "LoopState", "Plant", "Recorder", "Schedule", "control_period", "free_phase",
           "free_samples", "integrator_meta", "next_step_size", "phase_end", "reference_step"]  # fmt: skip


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

    def free_step(self, x: np.ndarray, tau: np.ndarray, h: float, tol: np.ndarray) -> tuple[np.ndarray, float,
                                                                                            np.ndarray]:  # fmt: skip
        """One step of the error-controlled pair: the end (projected), the error norm (<= 1
        accepts) and the dense output's coefficients (column-major, as the generated ``dense``
        reads them).

        Parameters
        ----------
        x, tau : arrays
        h : float
        tol : (2,) array
            ``[rtol, atol]``.
        """
        ...

    def dense(self, x: np.ndarray, F: np.ndarray, theta: float) -> np.ndarray:
        """The state at ``t + theta h`` of the step from ``x`` whose coefficients are ``F``
        (the interpolant: off the welds by its interpolation error, about the tolerance).

        Parameters
        ----------
        x, F : arrays
        theta : float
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


class GeneratedPair:
    """A library's generated ``free_step`` and ``dense`` as a :class:`Plant`'s (either
    dimension; the plant's numbers ``p`` and disturbance ``d`` held).

    Parameters
    ----------
    model : Model
        The plant's compiled model.
    p, d : arrays
        Its numbers and plant-only disturbance.
    """

    def __init__(self, model: Any, p: np.ndarray, d: np.ndarray):
        self._step, self._dense, self.p, self.d = model.fn("free_step"), model.fn("dense"), p, d
        self._h, self._theta = np.zeros(1), np.zeros(1)

    def free_step(self, x: np.ndarray, tau: np.ndarray, h: float, tol: np.ndarray) -> tuple[np.ndarray, float,
                                                                                            np.ndarray]:  # fmt: skip
        """:meth:`Plant.free_step`.

        Parameters
        ----------
        x, tau : arrays
        h : float
        tol : (2,) array
        """
        self._h[0] = h
        x_new, error, F = self._step.into(x, tau, self.p, self._h, self.d, tol)
        return x_new.copy(), float(error[0]), F.ravel(order="F").copy()

    def dense(self, x: np.ndarray, F: np.ndarray, theta: float) -> np.ndarray:
        """:meth:`Plant.dense`.

        Parameters
        ----------
        x, F : arrays
        theta : float
        """
        self._theta[0] = theta
        return self._dense.into(x, F, self._theta)[0].copy()


@dataclass
class FreeStats:
    """What the free phases of a run did: accepted and rejected steps, the next proposal."""

    accepted: int = 0
    rejected: int = 0
    h: float = 0.0  # the step the next free phase starts with (0: a sample interval)

    def as_dict(self) -> dict:
        """``{"accepted", "rejected"}``."""
        return {"accepted": self.accepted, "rejected": self.rejected}


def integrator_meta(sim: Any, stats: FreeStats) -> dict:
    """A run's ``meta["integrator"]``: the free phases' integrator (its tolerances and steps)
    and the one under control.

    Parameters
    ----------
    sim : SimSettings
    stats : FreeStats
    """
    out: dict = {"free": sim.integrator, "control": "rk4", "dt": sim.dt}
    if sim.integrator == "dop853":
        out.update(rtol=sim.rtol, atol=sim.atol, **stats.as_dict())
    return out


#: The step-size rule of the free phases (SciPy's for DOP853): safety factor, bounds of a
#: step's change, the error's exponent (-1 / (order + 1)) and the smallest step [s].
SAFETY, MIN_FACTOR, MAX_FACTOR, ERROR_EXPONENT, MIN_STEP = 0.9, 0.2, 10.0, -1.0 / 8.0, 1e-12
#: The longest step, in output samples (a step hands its samples over at once).
MAX_STEP_SAMPLES = 100


def next_step_size(h: float, error: float, accepted: bool, after_reject: bool) -> float:
    """The next step after a step of ``h`` with the error norm ``error`` (module docstring).

    Parameters
    ----------
    h : float
    error : float
        NaN (a trial state that is not finite) counts as too large.
    accepted : bool
    after_reject : bool
        An accepted step right after a rejected one does not grow.
    """
    if accepted:
        f = MAX_FACTOR if error == 0.0 else min(MAX_FACTOR, SAFETY * error**ERROR_EXPONENT)
        return h * (min(1.0, f) if after_reject else f)
    f = SAFETY * error**ERROR_EXPONENT
    return h * (f if f > MIN_FACTOR else MIN_FACTOR)


def free_samples(clock: Schedule, i0: int, i1: int) -> range:
    """The plant steps of the samples inside a free phase of steps ``i0 .. i1 - 1``: every
    ``i % n_samp == 0`` with ``i0 < i < i1`` (the caller records the one at ``i0``).

    Parameters
    ----------
    clock : Schedule
    i0, i1 : int
    """
    return range((i0 // clock.n_samp + 1) * clock.n_samp, i1, clock.n_samp)


def phase_end(clock: Schedule, i: int, total: int, controlled: bool) -> int:
    """Where a free phase from step ``i`` ends: the first control period at or after
    ``t_on`` when a controller acts (``i`` itself from there on: no free phase), else ``total``.

    Parameters
    ----------
    clock : Schedule
    i, total : int
        The step, and the run's steps.
    controlled : bool
        Whether a controller acts from ``t_on``.
    """
    if not controlled:
        return total
    if i * clock.dt >= clock.t_on - 1e-12:
        return i
    k = -(-i // clock.n_sub) * clock.n_sub
    while k < total and k * clock.dt < clock.t_on - 1e-12:
        k += clock.n_sub
    return min(k, total)


def free_phase(st: LoopState, plant: Plant, clock: Schedule, i0: int, i1: int, tol: np.ndarray, stats: FreeStats,
               record: Callable[[float, np.ndarray], None]) -> None:  # fmt: skip
    """Plant steps ``i0 .. i1 - 1`` as one free phase (module docstring): ``st`` moves to
    ``t(i1)`` (``t_end`` past the last whole step), and ``record(t, x)`` receives the state at
    each sample time inside the phase (:func:`free_samples`) from the dense output of the
    step it falls in.

    Parameters
    ----------
    st : LoopState
        Its input is held throughout.
    plant : Plant
    clock : Schedule
    i0, i1 : int
        The phase's steps.
    tol : (2,) array
        ``[rtol, atol]``.
    stats : FreeStats
        Counts the steps; keeps the next proposal.
    record : callable
        ``record(t, x)``.

    Raises
    ------
    SimulationError
        The step fell below :data:`MIN_STEP` (what the plant's check did not stop first).
    """
    from .errors import SimulationError

    t1 = clock.t_end if i1 > clock.n_steps else i1 * clock.dt
    samples = iter(free_samples(clock, i0, i1))
    nxt = next(samples, None)
    t, x = st.t, st.x
    h = stats.h if stats.h > 0 else clock.n_samp * clock.dt
    rejected = False
    h_max = MAX_STEP_SAMPLES * clock.n_samp * clock.dt
    while t < t1:
        h = min(h, h_max)
        last = h >= t1 - t
        if last:
            h = t1 - t
        x_new, error, F = plant.free_step(x, st.tau, h, tol)
        if not error <= 1.0:
            stats.rejected += 1
            h, rejected = next_step_size(h, error, False, rejected), True
            if h < MIN_STEP:
                raise SimulationError(f"t = {t:.4f} s: the error-controlled step fell below {MIN_STEP:g} s (error "
                                      f"norm {error:.3g}): the free motion is too stiff for simulation.rtol and atol; "
                                      "try simulation.integrator = 'rk4'")  # fmt: skip
            continue
        t_new = t1 if last else t + h
        inside = []
        while nxt is not None and nxt * clock.dt < t_new:
            inside.append((nxt * clock.dt, plant.dense(x, F, (nxt * clock.dt - t) / h)))
            nxt = next(samples, None)
        stats.accepted += 1
        t, x = t_new, x_new
        st.t, st.x = t, x  # the step is taken before its samples are recorded (as the kernel hands them over)
        for ts, xs in inside:
            record(ts, xs)
        plant.check(t, x)
        plant.guard(t, x)  # the plant's guard at each step's end (not at every sample)
        h, rejected = next_step_size(h, error, True, rejected), False
    stats.h = h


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
