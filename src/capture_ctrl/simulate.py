"""The capture scenario: inverse kinematics, impact, free motion, sampled closed loop.

The simulator composes three parts that do not know each other: the :class:`Plant`
(eq. 17 with its disturbance, integrated by the generated RK4 step that also projects
the right arm back onto its weld), the :class:`Sensor` (the measured output, with
noise) and the :class:`Controller` (``step(t, y)``). It owns the sample-and-hold loop:
:func:`prepare` (everything fixed before the run, with its checks), :func:`_step` (one
plant step and its guards, the reference), :func:`_loop` (the run, in chunks of the
compiled loop of :mod:`capture_ctrl.compiled_loop` where it applies, with the steps it
declines in :func:`_step`) and the :class:`_Recorder` (the sampled arrays), composed by
:func:`simulate`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import signal
import time
from dataclasses import dataclass

import numpy as np

from ._version import __version__
from .capture import capture_pose
from .compiled_loop import DONE, ERROR, STATE, CompiledLoop, default_loop
from .config import Config
from .controller import Controller, ControlTerms, make_controller
from .errors import (
    CaptureMissedError,
    ClosureError,
    ConfigError,
    DivergenceError,
    Interrupted,
    LimitError,
    SimulationError,
)
from .impact import ImpactResult, capture_impact
from .kinds import controller_kind
from .limits import Saturation, crossed, limit_message
from .loop import FreeStats, GeneratedPair, LoopState, Schedule, free_phase, integrator_meta, phase_end, reference_step
from .model import Model, PlanarModel, load_model
from .names import LOOPS
from .plant import Plant
from .results import SimResult, array_columns, columns
from .rfnn import N_INPUTS, LowRankRFNN, network_bytes
from .sensor import Sensor
from .trajectory import Reference

__all__ = ["ClosureError", "Scenario", "identify", "prepare", "simulate"]

log = logging.getLogger(__name__)


def _planar(model: Model) -> PlanarModel:
    """``model`` as the planar kind it must be here (a spatial robot's run is simulate3d's)."""
    if not isinstance(model, PlanarModel):
        raise ConfigError(f"a planar run was given the model of a {model.dimension}-D robot ({model.structure.slug})")
    return model


def _divisor(big: float, small: float, what: str) -> int:
    n = round(big / small) if big / small < 1e18 else 0
    if n < 1 or abs(n * small - big) > 1e-9 * big:
        raise ConfigError(f"{what}: {big:g} s must be a whole multiple of simulation.dt = {small:g} s")
    return n


@dataclass(frozen=True)
class Scenario:
    """Everything fixed before the run starts."""

    config: Config
    plant: Plant
    sensor: Sensor
    controller: Controller | None
    reference: Reference
    q_capture: np.ndarray  # (n,)
    X_d: np.ndarray  # (6,) the capture pose
    impact: ImpactResult
    n_steps: int  # whole plant steps; a last partial one lands on t_end
    n_sub: int  # plant steps per control period
    n_samp: int  # plant steps per output sample
    identified: bool = False  # the controller is built at t_on from the identified target
    given: Config | None = None  # the config as given (``config`` with rfnn_algorithm "auto" resolved)
    saturation: Saturation | None = None  # controller.saturate: the effort limits clip the commanded torques
    free_stats: FreeStats = dataclasses.field(default_factory=FreeStats)  # the free phases' steps

    @property
    def python_only(self) -> bool:
        """Whether every step runs in the Python loop: saturation, or a stop at a limit."""
        limits = self.config.simulation.limits == "stop" and bool(self.config.robot.joint_limits())
        return self.saturation is not None or limits

    @property
    def model(self) -> PlanarModel:
        """The plant's compiled model."""
        return self.plant.model


def _check_budget(config: Config, library=None) -> tuple[int, int, int]:
    """Steps of the run and their cost, refused with the estimate when over the bounds (the
    low-rank network's memory once the model ``library`` that lays it out is loaded)."""
    sim, c = config.simulation, config.controller
    steps = sim.t_end / sim.dt
    if steps > sim.max_steps:
        raise ConfigError(
            f"simulation.t_end / simulation.dt = {sim.t_end:g} / {sim.dt:g} = {steps:.3g} plant steps exceeds "
            f"simulation.max_steps = {sim.max_steps:.3g} (raise it to run this)"
        )
    n_sub = _divisor(c.period, sim.dt, "controller period 1/controller.rate")
    n_samp = _divisor(1.0 / sim.sample_rate, sim.dt, "output period 1/simulation.sample_rate")
    n_steps = int(math.floor(steps + 1e-9))
    n, n_f = config.robot.n, config.robot.structure.n_f
    width = sum(len(v) if v else 1 for v in array_columns([("", "")] * n, n_f).values())
    mb = (n_steps // n_samp + 3) * width * 8 / 2**20
    network = controller_kind(c.name).network
    if network and config.network_form == "dual":  # the stored memberships and coefficients of a sample
        mb += max(sim.t_end - c.t_on, 0.0) * c.rate * (N_INPUTS * len(c.centres) + n_f + 1) * 8 * 2 / 2**20
    elif network and library is not None:  # fixed by the capacity, as the kernel lays it out
        half = len(c.centres) ** (N_INPUTS // 2)
        mb += network_bytes(library, N_INPUTS, len(c.centres), n_f, min(c.rfnn_max_rank, half)) / 2**20
    if mb > sim.max_memory:
        raise ConfigError(
            f"the run would need about {mb:.4g} MB ({n_steps // n_samp + 1} output samples"
            f"{', the RFNN history' if network else ''}), more than "
            f"simulation.max_memory = {sim.max_memory:g} MB (lower simulation.t_end or sample_rate, or raise it)"
        )
    return n_steps, n_sub, n_samp


def prepare(config: Config, model: PlanarModel | None = None, ctrl_model: PlanarModel | None = None) -> Scenario:
    """Capture pose, impact, plant, sensor, reference and controller for ``config``.

    Parameters
    ----------
    config : Config
    model : PlanarModel, optional
        A compiled model (its library is used at ``config.robot``); loaded if omitted.
    ctrl_model : PlanarModel, optional
        The controller's model; by default the plant's library at
        ``config.controller_robot`` (the true one for ``computed-torque-exact``).

    Raises
    ------
    ConfigError, UnreachablePoseError, RiccatiError, CodegenError
        Bad input, found before the run starts.
    """
    given = config  # recorded in meta["config"]; the run itself uses the network form "auto" resolves to
    if config.controller.rfnn_algorithm == "auto":
        config = config.with_changes({"controller": {"rfnn_algorithm": config.network_form}})
    n_steps, n_sub, n_samp = _check_budget(config)
    nf = config.robot.structure.n_f
    kind = controller_kind(config.controller.name)
    if kind.law is not None and nf < 6:
        raise ConfigError(
            f"controller {config.controller.name}: the closed chain of this robot ({config.robot.structure.slug}) has "
            f"{nf} degrees of freedom, fewer than the 6 of the task X = [base pose; target pose]; use controller none"
        )
    model = _planar(model.with_params(config.robot) if model is not None else load_model(config.robot))
    _check_budget(config, model.library)
    pose = capture_pose(config.robot, config.capture)
    impact = capture_impact(model, pose.q, config.q_dot, config.capture.load_velocity)
    X_d = model.X(pose.q)
    sc = config.scenario
    moving = sc.reference == "quintic"
    reference = Reference(X_d, np.asarray(sc.move) if moving else np.zeros(6), sc.move_start, sc.move_duration)
    c = config.controller
    deferred = c.model == "identified" and kind.acts and not kind.exact_model and ctrl_model is None
    if kind.exact_model:
        ctrl_model = model
    elif ctrl_model is None:
        ctrl_model = model if config.controller_robot == config.robot else model.with_params(config.controller_robot)
    ctrl = None if deferred else make_controller(c, ctrl_model, reference, pose.q, config.simulation.max_condition)
    plant = Plant(model, sc.disturbance(model.n - 3))
    return Scenario(config=config, plant=plant, sensor=Sensor.from_settings(sc),
                    controller=ctrl, reference=reference, q_capture=pose.q, X_d=X_d, impact=impact,
                    n_steps=n_steps, n_sub=n_sub, n_samp=n_samp, identified=deferred, given=given,
                    saturation=_saturation(config, model))  # fmt: skip


def _saturation(config, model) -> Saturation | None:
    """The clipping of ``controller.saturate`` (None when off)."""
    if not config.controller.saturate:
        return None
    return Saturation(config.robot.joint_limits(), model.joint_names, model.nv)


class _Recorder:
    """The sampled arrays of a run, and the guards read off the outputs at each sample."""

    def __init__(self, sc: Scenario):
        n = sc.n_steps // sc.n_samp + 3
        self.n, self.sc, self.last_t = 0, sc, -math.inf
        self.columns = array_columns([(v, "") for v in sc.model.robot.q_labels()], sc.model.n_f)
        self.limits = sc.config.robot.joint_limits()
        self.a = {k: np.zeros((n, len(labels)) if labels else n) for k, labels in self.columns.items()}

    def add(self, t: float, x: np.ndarray, tau: np.ndarray, terms: ControlTerms | None) -> None:
        """Record the state at ``t``, then check the closure and the load's position."""
        X, X_dot, weld, inv = self.sc.plant.outputs(x)
        k, a, n = self.n, self.a, self.sc.model.n
        a["t"][k], a["q"][k], a["X"][k], a["X_dot"][k], a["tau"][k] = t, x[:n], X, X_dot, tau
        a["X_d"][k] = self.sc.reference(t)[0]
        closure = a["closure"][k] = np.linalg.norm(weld)
        a["invariants"][k] = inv
        a["qd"][k] = x[n:]
        if terms is not None:
            for name, v in (("u_model", terms.model), ("u_rfnn", terms.rfnn), ("u_mu", terms.mu)):
                if v.size:  # a controller that does not report a term leaves it zero
                    a[name][k] = v
            a["w_norm"][k] = terms.w_norm
            if terms.rfnn_bound is not None:
                a["rfnn_err_bound"][k] = terms.rfnn_bound
        self.n, self.last_t = self.n + 1, t
        sim = self.sc.config.simulation
        if not closure <= sim.max_closure:
            raise ClosureError(
                f"t = {t:.4f} s: the weld residual {closure:.3g} exceeds simulation.max_closure = "
                f"{sim.max_closure:g} (m and rad): the closed chain came apart"
            )
        pos = np.abs(X[3:5]).max()
        if not pos <= sim.max_position:
            raise DivergenceError(
                f"t = {t:.4f} s: load position |x_l|, |y_l| = {pos:.4g} m exceeds "
                f"simulation.max_position = {sim.max_position:g} m"
            )
        if sim.limits == "stop" and self.limits:
            s = slice(k, k + 1)
            hits = crossed(self.limits, self.sc.model.joint_names, a["t"][s], a["q"][s, 3:], a["qd"][s, 3:],
                           a["tau"][s, 3:])  # fmt: skip
            if hits:
                raise LimitError(limit_message(hits[0]))

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded samples (copies)."""
        return {k: v[: self.n].copy() for k, v in self.a.items()}


def _check_state(t: float, x: np.ndarray, sim) -> None:
    """Stop a run whose state ``[q; qd]`` is not finite or leaves the position and rate bounds."""
    n = x.size // 2
    if not np.all(np.isfinite(x)):
        i = int(np.flatnonzero(~np.isfinite(x))[0])
        raise DivergenceError(f"t = {t:.4f} s: the state is not finite ({'q' if i < n else 'qd'}[{i % n}] = {x[i]})")
    pos = np.abs(x[:2]).max()
    if pos > sim.max_position:
        raise DivergenceError(
            f"t = {t:.4f} s: base position |x0|, |y0| = {pos:.4g} m exceeds "
            f"simulation.max_position = {sim.max_position:g} m"
        )
    i = int(np.argmax(np.abs(x[n:])))
    if abs(x[n + i]) > sim.max_rate:
        raise DivergenceError(
            f"t = {t:.4f} s: |qd[{i}]| = {abs(x[n + i]):.4g} exceeds simulation.max_rate = {sim.max_rate:g}"
        )


def _identified_controller(sc: Scenario, rec: _Recorder) -> Controller:
    """The controller on the target identified from the free motion recorded so far."""
    from .identify import from_measurements, identified_robot

    a = {k: v[: rec.n] for k, v in rec.a.items()}
    est, method = from_measurements(sc.model, a["q"], a["qd"], sc.config.scenario, (0.0, rec.last_t))
    robot = identified_robot(sc.config.robot, est)
    settings = dataclasses.replace(sc.config.controller, model_scale=1.0)  # the estimate replaces the nominal model
    ctrl = make_controller(settings, sc.model.with_params(robot), sc.reference, sc.q_capture,
                           sc.config.simulation.max_condition)  # fmt: skip
    assert ctrl is not None  # the controller acts: the identified model is built for it
    ctrl.identification = {**est.as_dict(), "method": method, "samples": rec.n}
    return ctrl


#: Plant steps per call of the compiled loop: a signal is handled within one chunk.
CHUNK = 1000


class _PlanarPlant:
    """The planar plant as :class:`capture_ctrl.loop.Plant`: ``[q; qd]``, the chain's
    guard before a control period, the state's bounds after a step."""

    def __init__(self, sc: Scenario):
        self.plant, self.sim, self.n = sc.plant, sc.config.simulation, sc.model.n
        self.pair = GeneratedPair(sc.model, sc.plant.model.p, sc.plant.d)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x[: self.n], x[self.n :]

    def step(self, x: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
        return self.plant.step(x, tau, h)

    def free_step(self, x: np.ndarray, tau: np.ndarray, h: float, tol: np.ndarray):
        return self.pair.free_step(x, tau, h, tol)

    def dense(self, x: np.ndarray, F: np.ndarray, theta: float) -> np.ndarray:
        return self.pair.dense(x, F, theta)

    def outputs(self, x: np.ndarray):
        return self.plant.outputs(x)[:2]

    def guard(self, t: float, x: np.ndarray) -> None:
        self.plant.guard(t, x, self.sim.max_condition)

    def check(self, t: float, x: np.ndarray) -> None:
        _check_state(t, x, self.sim)


def _clock(sc: Scenario) -> Schedule:
    sim = sc.config.simulation
    return Schedule(sim.dt, sc.n_steps, sc.n_sub, sc.n_samp, sc.config.controller.t_on, sim.t_end)


def _step(sc: Scenario, rec: _Recorder, st: LoopState, i: int, plant: _PlanarPlant, clock: Schedule) -> None:
    """Plant step ``i`` in Python (:func:`capture_ctrl.loop.reference_step`), the controller
    built at ``t_on`` from the identified target when the scenario says so."""

    def starting(t: float) -> None:
        if st.ctrl is None and t >= clock.t_on - 1e-12:
            st.ctrl = _identified_controller(sc, rec)

    reference_step(i, st, plant, sc.sensor, clock, sc.config.controller.name, sc.saturation, rec,
                   starting if sc.identified else None)  # fmt: skip


def _free(sc: Scenario, rec: _Recorder, st: LoopState, plant: _PlanarPlant, clock: Schedule, i: int, i1: int,
          stats: FreeStats, kernel: CompiledLoop | None) -> None:  # fmt: skip
    """Steps ``i .. i1 - 1`` as a free phase (:func:`capture_ctrl.loop.free_phase`; compiled
    with ``kernel``): the chain's guard at its start and at each step's end, the recorder at
    each sample."""
    if i % clock.n_samp == 0:
        plant.guard(st.t, st.x)
        rec.add(st.t, st.x, st.tau, st.terms)

    def record(t: float, x: np.ndarray) -> None:
        rec.add(t, x, st.tau, st.terms)

    tol = np.array([sc.config.simulation.rtol, sc.config.simulation.atol])
    if kernel is None:
        free_phase(st, plant, clock, i, i1, tol, stats, record)
    else:
        kernel.free(st, plant, clock, i, i1, stats, record)


def _loop(sc: Scenario, rec: _Recorder, st: LoopState, bar=None, loop: str = "compiled") -> None:
    """Sample and hold over the whole run: chunks of steps in the compiled loop where it
    applies (:mod:`capture_ctrl.compiled_loop`), the other steps in :func:`_step`; a free
    phase as one (``simulation.integrator = "dop853"``)."""
    sim = sc.config.simulation
    total = sc.n_steps + (1 if sim.t_end - sc.n_steps * sim.dt > 1e-12 else 0)
    kernel = CompiledLoop(sc, rec) if loop == "compiled" and not sc.python_only else None
    plant, clock = _PlanarPlant(sc), _clock(sc)
    done = st.steps
    controlled = st.ctrl is not None or sc.identified
    i = 0
    while i < total:
        end = phase_end(clock, i, total, controlled) if sim.integrator == "dop853" else i
        if end > i:
            _free(sc, rec, st, plant, clock, i, end, sc.free_stats, kernel)
            done["free"] = done.get("free", 0) + end - i
            if bar is not None:
                bar.update(min(end - i, bar.total - bar.n))
            i = end
            continue
        if kernel is not None and kernel.usable(st):
            j = min(total, i + CHUNK)
            result = kernel.run(st, i, j)
            stop = j if result == DONE else kernel.spec.stop
            done["compiled"] += stop - i + (result == STATE)
            if bar is not None:
                bar.update(min(stop - i, bar.total - bar.n))
            i = stop
            if result == STATE:
                _check_state(st.t, st.x, sim)  # raises its error
                i += 1
                continue
            if result == ERROR:
                raise SimulationError(f"t = {st.t:.4f} s: a generated function reported an error in the compiled loop")
            if result == DONE:
                continue
        _step(sc, rec, st, i, plant, clock)  # what the kernel declined, or every step of the Python loop
        done["python"] += 1
        i += 1
        if bar is not None and i % 500 == 0:
            bar.update(min(500, bar.total - bar.n))
    st.t = sim.t_end
    rec.add(st.t, st.x, st.tau, st.terms)


def simulate(config: Config, model: Model | None = None, *, ctrl_model: PlanarModel | None = None,
             progress: bool = False, check: bool = True, trace: list | None = None,
             loop: str | None = None, plan=None) -> SimResult:  # fmt: skip
    """Run the scenario of ``config`` and return its sampled trajectory.

    Parameters
    ----------
    config : Config
    model : Model, optional
        The plant's compiled model (loaded if omitted; its parameters are replaced by
        ``config.robot``).
    ctrl_model : PlanarModel, optional
        The controller's model, when it should differ from the default (see
        :func:`prepare`).
    progress : bool
        Show a progress bar.
    check : bool
        Raise :class:`SimulationError` when the run stops early (default). With
        ``check=False`` the partial result is returned instead, with
        ``result.success`` false and the reason in ``result.message``: the one way for
        every caller to run and keep what was computed.
    trace : list, optional
        Receives one row ``[t, q, qfd, X, X_dot, tau]`` per control period (the
        controller's inputs and output; :mod:`capture_ctrl.export` replays them). A traced
        run takes the Python loop.
    loop : {"compiled", "python"}, optional
        ``"compiled"`` (the default, unless ``$CAPTURE_CTRL_LOOP`` says otherwise) runs
        the plant steps, the sensor, a built-in controller and the recorder in compiled
        code (:mod:`capture_ctrl.compiled_loop`), in chunks, handing to the Python loop
        the steps it cannot take; ``"python"`` runs every step in Python, the reference
        (the same trajectory). A spatial robot's run records its samples in Python
        (:class:`capture_ctrl.compiled_loop.SpatialLoop`).
    plan : CapturePlan, optional
        Capture as planned (issue 39, :mod:`capture_ctrl.approach`): the plan's approach
        on the plant first, its contact and impact, then the run from there; ``t`` is
        negative over the approach (planar robots).

    Returns
    -------
    SimResult

    Raises
    ------
    SimulationError
        (``check=True`` only) the run stopped (singular configuration, divergence,
        closure, a planned capture missed); ``exc.result`` holds the trajectory up to
        that point.
    Interrupted
        SIGINT (or SIGTERM, where the caller turns it into :class:`Interrupted`)
        arrived; ``exc.result`` holds the trajectory up to that point.
    ConfigError, UnreachablePoseError, RiccatiError, CodegenError
        Bad input, found before the run starts.

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> r = cc.simulate(cc.load_config().with_changes({"simulation": {"t_end": 2.5}}))
    >>> r.status, r.q.shape, float(r.t[-1])
    ('complete', (251, 9), 2.5)
    """
    loop = default_loop() if loop is None else loop
    if loop not in LOOPS:
        raise ConfigError(f"loop = {loop!r} (or $CAPTURE_CTRL_LOOP): it must be one of {', '.join(LOOPS)}")
    if plan is not None:
        return _simulate_plan(config, plan, model, check=check, progress=progress, trace=trace, loop=loop)
    if getattr(config.robot, "dimension", 2) == 3:  # a spatial robot: its capture and free motion
        from .simulate3d import check_budget, simulate_spatial

        check_budget(config)  # before a build
        model = model or load_model(config.robot)
        return simulate_spatial(
            config,
            model,  # type: ignore[arg-type]  # a spatial robot's model (load_model dispatches on the dimension)
            check=check,
            progress=progress,
            trace=trace,
            loop=loop,
        )
    t_wall = time.perf_counter()
    sc = prepare(config, None if model is None else _planar(model), ctrl_model)
    if trace is not None and sc.controller is not None:
        sc.controller.trace = trace
    rec = _Recorder(sc)
    st = LoopState(t=0.0, x=np.concatenate([sc.q_capture, sc.impact.qd_post]), tau=np.zeros(sc.model.n),
                    ctrl=sc.controller)  # fmt: skip
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sc.n_steps, unit="step", desc=f"simulate {config.controller.name}", mininterval=0.5)
    status, message, interrupt, error = "complete", "", None, None
    try:
        log.info("run started: %d plant steps to t = %g s (a signal from here on keeps the partial result)",
                 sc.n_steps, config.simulation.t_end)  # fmt: skip
        _loop(sc, rec, st, bar, "python" if trace is not None else loop)
    except SimulationError as exc:
        status, message, error = "incomplete", str(exc), exc
    except np.linalg.LinAlgError as exc:
        status, message = "incomplete", f"t = {st.t:.4f} s: linear solve failed in the controller ({exc})"
        error = SimulationError(message)
    except KeyboardInterrupt as exc:
        interrupt = getattr(exc, "signum", signal.SIGINT)
        status = "incomplete"
        message = f"t = {st.t:.4f} s: interrupted by {signal.Signals(interrupt).name}"
    finally:
        if bar is not None:
            bar.close()
    if status != "complete" and np.all(np.isfinite(st.x)) and rec.last_t < st.t:
        try:
            rec.add(st.t, st.x, st.tau, st.terms)  # the state where it stopped
        except SimulationError:
            pass
    meta = _meta(sc, status, message, time.perf_counter() - t_wall, st.ctrl)
    meta["columns"] = columns(sc.model.robot_labels(), sc.model.n_f)
    meta["loop"] = st.steps  # plant steps run by each loop
    meta["integrator"] = integrator_meta(config.simulation, sc.free_stats)
    identification = getattr(st.ctrl, "identification", None)
    if identification:
        meta["identification"] = identification
    if sc.saturation is not None:
        meta["saturation"] = sc.saturation.record()
    arrays = rec.arrays()
    meta["limits"] = crossed(config.robot.joint_limits(), sc.model.joint_names, arrays["t"], arrays["q"][:, 3:],
                             arrays["qd"][:, 3:], arrays["tau"][:, 3:])  # fmt: skip
    result = SimResult(**arrays, meta=meta)
    net = meta.get("rfnn") or {}
    if net.get("err_bound_rel", 0.0) > net.get("tolerance", math.inf):
        log.warning(f"the network's certified bound {net['err_bound_rel']:.3g} of max |W^T Phi| exceeds "
                    f"controller.rfnn_tolerance = {net['tolerance']:g} ({net['saturated']} saturated periods): raise "
                    "controller.rfnn_max_rank")  # fmt: skip
    if interrupt is not None:
        raise Interrupted(interrupt, result) from None
    if check and error is not None:
        error.result = result
        raise error
    return result


def _simulate_plan(config, plan, model=None, *, check: bool = True, **kwargs):
    """The approach of ``plan`` (:func:`capture_ctrl.approach.execute`), then :func:`simulate` from
    its contact: one :class:`SimResult`, ``t`` from the approach's start (negative) through
    the contact (0) to ``simulation.t_end``; ``meta["approach"]`` the plan and the contact,
    ``meta["config"]`` the config from the contact on (:func:`capture_ctrl.approach.contact_config`).

    Parameters
    ----------
    config : Config
    plan : CapturePlan
    model : PlanarModel, optional
    check : bool
        Raise when the run stops early (:func:`capture_ctrl.simulate`).
    **kwargs
        For :func:`simulate` (``progress``, ``loop``, ``trace``).

    Raises
    ------
    CaptureMissedError
        (``check=True``) the hands missed their grips; ``exc.result`` holds the approach
        (``t`` from the planned contact).
    SimulationError, Interrupted
        As :func:`capture_ctrl.simulate`; ``exc.result`` holds the approach and the run.
    ConfigError, PlanError
        A plan of another robot; a contact on another elbow branch.
    """
    from .approach import approach_rows, check_plan, contact_config, execute, limits, record

    check_plan(plan, config.robot)  # before a build
    model = load_model(config.robot) if model is None else model.with_params(config.robot)
    try:
        ap = execute(plan, config, model)
    except CaptureMissedError as exc:
        rows = approach_rows(exc.approach, model, model.X(plan.q[-1]), model.n_f, last=True, origin=plan.t_c)
        meta = {"status": "incomplete", "message": str(exc), "package_version": __version__,
                "scenario": config.name, "controller": config.controller.name, "config": config.as_tables(),
                "robot": config.robot.as_dict(), "structure": config.robot.structure.slug,
                "columns": columns(model.robot_labels(), model.n_f),
                "approach": record(plan, config, exc.approach, None)}  # fmt: skip
        meta["limits"] = limits(config, model, rows)
        exc.result = SimResult(**rows, meta=meta)
        if check:
            raise
        return exc.result
    after, snap = contact_config(config, ap.q[-1], ap.qd[-1], ap.target[-1])
    caught: SimulationError | Interrupted | None = None
    try:
        result = simulate(after, model, check=check, **kwargs)
    except (SimulationError, Interrupted) as exc:
        result, caught = exc.result, exc
    if result is None:  # stopped before its first sample
        raise caught  # type: ignore[misc]  # set with result None
    rows = approach_rows(ap, model, result.X_d[0] if len(result.t) else model.X(ap.q[-1]), result.u_model.shape[1])
    arrays = {k: np.concatenate([rows[k], a]) for k, a in result.arrays().items()}
    meta = {**result.meta, "approach": record(plan, config, ap, snap)}
    meta["limits"] = limits(config, model, arrays)
    merged = SimResult(**arrays, meta=meta)
    if caught is not None:
        caught.result = merged
        raise caught
    return merged


def identify(config: Config, window: tuple[float, float] | None = None, model: Model | None = None) -> tuple:
    """Simulate the free motion of ``config`` (planar or spatial) and identify its target
    from the measured motion.

    Parameters
    ----------
    config : Config
        The scenario; ``scenario.noise_q``, ``noise_qd`` and ``noise_seed`` give the
        measurement noise.
    window : (float, float), optional
        ``(t0, t1)`` [s] within the free motion ``[0, controller.t_on]`` (default: all of it).
    model : Model, optional
        The compiled model (loaded if omitted).

    Returns
    -------
    Identification, dict
        The estimate and a JSON record (estimate, std, 3-sigma intervals, condition
        number, window, noise model, method, truth).

    Raises
    ------
    ConfigError
        A window outside the free motion.
    IdentificationError
        The window does not identify the target.

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> from capture_ctrl.simulate import identify
    >>> est, record = identify(cc.load_config("unknown-target"))
    >>> round(record["mass"], 6), record["truth"]["mass"]
    (50.0, 50.0)
    """
    from .identify import from_measurements, truth

    t_on = config.controller.t_on
    t0, t1 = window if window is not None else (0.0, t_on)
    if not (0.0 <= t0 < t1 <= t_on + 1e-12):
        raise ConfigError(f"--window {t0!r},{t1!r}: it must satisfy 0 <= T0 < T1 <= t_on = {t_on!r} s (free motion, "
                          "when momentum and energy are conserved)")  # fmt: skip
    model = load_model(config.robot) if model is None else model.with_params(config.robot)
    run = simulate(config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": t1}}), model)
    sel = (run.t >= t0 - 1e-12) & (run.t <= t1 + 1e-12)
    sc = config.scenario
    est, method = from_measurements(model, run.q[sel], run.v[sel], sc, (t0, t1))
    noise = {"q": sc.noise_q, "qd": sc.noise_qd, "seed": sc.noise_seed}
    record = {**est.as_dict(), "truth": truth(config.robot), "window": [t0, t1], "method": method, "noise": noise,
              "scenario": config.name}  # fmt: skip
    return est, record


def _meta(sc: Scenario, status: str, message: str, wall: float, ctrl: Controller | None = None) -> dict:
    cfg, imp, ctrl = sc.config, sc.impact, ctrl or sc.controller
    meta = {
        "status": status,
        "message": message,
        "package_version": __version__,
        "library_hash": sc.model.hash,
        "scenario": cfg.name,
        "controller": cfg.controller.name,
        "config": (sc.given or cfg).as_tables(),
        "params": cfg.params.as_dict() if cfg.params is not None else None,  # the paper's flat keys, if its kind
        "robot": cfg.robot.as_dict(),
        "structure": cfg.robot.structure.slug,
        "X_d": sc.X_d.tolist(),
        "impact": {
            "qfd_post": imp.qfd.tolist(),
            "ql_dot_post": imp.ql_dot_post.tolist(),
            "invariants_pre": imp.invariants_pre.tolist(),
            "invariants_post": imp.invariants_post.tolist(),
            "energy_loss_J": imp.energy_loss,
            "energy_loss_fraction": imp.energy_loss_fraction,
            "hand_impulses": imp.hand_impulses.tolist(),
            "target_impulse": imp.target_impulse.tolist(),
            "qd_pre": imp.qd_pre.tolist(),
            "base_twist_post": imp.qd_post[:3].tolist(),
        },
        "wall_time_s": wall,
    }
    if sc.model.structure.n_constraints:
        labels = sc.model.robot.q_labels()
        meta["partition"] = {
            "dependent": [labels[i] for i in sc.model.dependent],
            "changes": [{"t": t, "dependent": dep} for t, dep in getattr(ctrl, "partition_changes", [])],
        }
    hinf = getattr(ctrl, "hinf", None)
    if hinf is not None:
        meta["hinf"] = {"riccati_residual": hinf.residual, "P_eig_min": float(np.linalg.eigvalsh(hinf.P).min())}
    net = getattr(ctrl, "rfnn", None)
    if net is not None:
        meta["rfnn"] = {"algorithm": cfg.controller.rfnn_algorithm, "terms": net.n_terms, "rules": net.n_rules}
        if isinstance(net, LowRankRFNN):  # the bound over every control period, not only the recorded samples
            st = net.stats
            meta["rfnn"].update({
                "err_bound_max": st["bound_max"], "err_bound_rel": st["bound_rel"], "tolerance": net.tolerance,
                "max_abs_output": st["ref"], "ranks": [st["r1"], st["r2"]], "peak_ranks": [st["r1_max"], st["r2_max"]],
                "capacity": net.cap,
                "recompressions": st["recompressions"], "saturated": st["saturated"],
            })  # fmt: skip
    return meta
