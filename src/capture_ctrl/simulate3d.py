"""A spatial robot's run: the capture, the free motion, then the sampled closed loop of
section III in 3D (:mod:`capture_ctrl.controller3d`), as :func:`capture_ctrl.simulate`
runs a planar one: the plant steps by the generated RK4 + weld projection with the input
held over each control period, the sensor adds its seeded noise, the guards stop a run
that diverges or comes apart and the partial result is kept.
"""

from __future__ import annotations

import dataclasses
import signal
import time

import numpy as np

from ._version import __version__
from .compiled_loop import DONE, ERROR, STATE, FreeKernel, SpatialLoop, runs_compiled3d
from .config import fit
from .controller3d import N_TASK_3D, SpatialController, reference_rotations
from .errors import ClosureError, ConfigError, DivergenceError, Interrupted, LimitError, SimulationError
from .kinds import controller_kind, make_controller
from .limits import Saturation, crossed, limit_message
from .loop import FreeStats, GeneratedPair, LoopState, Schedule, free_phase, integrator_meta, phase_end, reference_step
from .results import SPATIAL_ARRAYS, SimResult, spatial_columns
from .rfnn import LowRankRFNN
from .robot3d import quat_from_matrix
from .sensor import Sensor
from .spatial import SpatialModel, capture_state
from .trajectory import Reference

__all__ = ["simulate_spatial"]


def _steps(big: float, small: float, what: str) -> int:
    n = round(big / small) if big / small < 1e18 else 0
    if n < 1 or abs(n * small - big) > 1e-9 * big:
        raise ConfigError(f"{what}: {big:g} s must be a whole multiple of simulation.dt = {small:g} s")
    return n


def check_budget(config) -> tuple[int, int, int]:
    """The plant steps, the steps per output sample and per control period of a spatial
    run; refused, with the numbers, when over ``simulation.max_steps`` or ``max_memory``, or
    when the controller needs more degrees of freedom than the chain has.

    Parameters
    ----------
    config : SpatialConfig
    """
    sim, c, st = config.simulation, config.controller, config.robot.structure
    kind = controller_kind(c.name)
    if kind.law is not None and st.n_f < N_TASK_3D:
        raise ConfigError(
            f"controller {c.name}: the closed chain of this robot ({st.slug}) has {st.n_f} degrees of freedom, "
            "fewer than the 12 of the task X = [base pose; target pose]; use controller none (--no-control)"
        )
    n_steps = _steps(sim.t_end, sim.dt, "simulation.t_end")
    if n_steps > sim.max_steps:
        raise ConfigError(f"simulation.t_end / simulation.dt = {n_steps} plant steps exceeds simulation.max_steps = "
                          f"{sim.max_steps:.3g} (raise it to run this)")  # fmt: skip
    every = _steps(1.0 / sim.sample_rate, sim.dt, "output period 1/simulation.sample_rate")
    n_sub = _steps(c.period, sim.dt, "controller period 1/controller.rate")
    width = 2 * st.nq + 3 * st.nv + 7 * 12 + 23  # the recorded columns (SPATIAL_ARRAYS)
    mb = (n_steps // every + 2) * width * 8 / 2**20
    if mb > sim.max_memory:
        raise ConfigError(f"the run would need about {mb:.4g} MB of recorded samples, more than simulation.max_memory "
                          f"= {sim.max_memory:g} MB (lower simulation.t_end or sample_rate, or raise it)")  # fmt: skip
    return n_steps, every, n_sub


def _deferred(config) -> bool:
    """Whether the controller is built at ``t_on`` on the target identified from the free
    motion (``controller.model = "identified"``), as in a planar run."""
    kind = controller_kind(config.controller.name)
    return config.controller.model == "identified" and kind.acts and not kind.exact_model


def _controller(config, model: SpatialModel, q0: np.ndarray, robot=None) -> SpatialController | None:
    """The run's controller: a built-in one (:class:`SpatialController`), or a user's of
    :func:`capture_ctrl.kinds.register_controller`, made as in a planar run (its model the
    controller's, a :class:`capture_ctrl.Model` of dimension 3; ``robot``: the identified
    one, at scale 1)."""
    c = config.controller
    kind = controller_kind(c.name)
    if not kind.acts:
        return None
    if c.rfnn_algorithm == "auto":
        c = dataclasses.replace(c, rfnn_algorithm=config.network_form)
    own_robot = config.controller_robot if robot is None else robot
    own = model if own_robot == config.robot else model.with_params(own_robot)
    if kind.exact_model:
        own = model
    ref = reference(config, model, q0)
    return make_controller(c, own, ref, q0, config.simulation.max_condition)  # a user's class: the Python loop


class _SpatialPlant:
    """The spatial plant as :class:`capture_ctrl.loop.Plant`: the free-flyer state ``[q; v]``
    stepped by the generated RK4 + weld projection, its task as the measured output, the
    rates' bound after a step (no guard before a period: the law's own bound is checked)."""

    def __init__(self, model: SpatialModel, sim, ref: np.ndarray, d: np.ndarray):
        self.model, self.sim, self.ref, self.d = model, sim, ref, d
        self._step, self._task = model.fn("step"), model.fn("task")
        self.pair = GeneratedPair(model, model.c, d)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return x[: self.model.nq], x[self.model.nq :]

    def step(self, x: np.ndarray, tau: np.ndarray, h: float) -> np.ndarray:
        return self._step.into(x, tau, self.model.c, h, self.d)[0].copy()

    def free_step(self, x: np.ndarray, tau: np.ndarray, h: float, tol: np.ndarray):
        return self.pair.free_step(x, tau, h, tol)

    def dense(self, x: np.ndarray, F: np.ndarray, theta: float) -> np.ndarray:
        return self.pair.dense(x, F, theta)

    def outputs(self, x: np.ndarray):
        q, v = self.split(x)
        return self._task.into(q, v, self.ref, self.model.c)[:2]

    def guard(self, t: float, x: np.ndarray) -> None:
        return None

    def check(self, t: float, x: np.ndarray) -> None:
        nq = self.model.nq
        if not np.all(np.isfinite(x)):
            i = int(np.flatnonzero(~np.isfinite(x))[0])
            raise DivergenceError(f"t = {t:.4f} s: the state is not finite ({'q' if i < nq else 'v'}"
                                  f"[{i if i < nq else i - nq}] = {x[i]})")  # fmt: skip
        i = int(np.argmax(np.abs(x[nq:])))
        if abs(x[nq + i]) > self.sim.max_rate:
            raise DivergenceError(f"t = {t:.4f} s: |v[{i}]| = {abs(x[nq + i]):.4g} exceeds simulation.max_rate "
                                  f"= {self.sim.max_rate:g}")  # fmt: skip


def reference(config, model: SpatialModel, q0: np.ndarray) -> Reference:
    """``X_d(t)``: the capture pose, or the quintic move of ``scenario.move`` (12, in the
    task's coordinates) from it.

    Parameters
    ----------
    config : SpatialConfig
    model : SpatialModel
    q0 : (nq,) array
        The capture pose.
    """
    sc = config.scenario
    X_0 = model.fn("task")(q0, np.zeros(model.nv), reference_rotations(model, q0), model.c)[0]
    move = fit("scenario.move", sc.move, N_TASK_3D) if sc.reference == "quintic" else np.zeros(N_TASK_3D)
    return Reference(X_0, move, sc.move_start, sc.move_duration)


def simulate_spatial(config, model: SpatialModel, check: bool = True, progress: bool = False,
                     trace: list | None = None, loop: str = "compiled") -> SimResult:  # fmt: skip
    """The capture, the free motion to ``controller.t_on`` and the controller to
    ``simulation.t_end`` of a spatial robot (``controller.name = "none"``: free motion only).

    Parameters
    ----------
    config : SpatialConfig
        The scenario (``capture_ctrl.config.SpatialConfig``).
    model : SpatialModel
        The robot's compiled model (its numbers are replaced by ``config.robot``'s).
    check : bool
        Raise when the run stops early (default); with False return the partial result.
    progress : bool
        Show a progress bar.
    trace : list, optional
        Receives one row ``[t, q, v, X, X_dot, tau]`` per control period (the controller's
        inputs and output; :mod:`capture_ctrl.export` replays them). A traced run takes the
        Python loop.
    loop : {"compiled", "python"}
        The plant steps and control periods between two samples in compiled code
        (:class:`capture_ctrl.compiled_loop.SpatialLoop`; the samples are recorded here),
        or every step in Python (the reference, the same trajectory).

    Raises
    ------
    SimulationError
        (``check=True``) the run stopped; ``exc.result`` holds it up to there.
    Interrupted
        SIGINT or SIGTERM; ``exc.result`` holds the run up to there.
    ConfigError, UnreachablePoseError, RiccatiError
        Bad input, before the run starts.
    """
    wall = time.perf_counter()
    model = model.with_params(config.robot)
    sim, c = config.simulation, config.controller
    n_steps, every, n_sub = check_budget(config)
    q0 = capture_state(model, config.capture)
    v0, tw0 = model.impact_full(q0, np.zeros(model.nv), config.capture.target_twist)
    deferred = _deferred(config)
    ctrl = None if deferred else _controller(config, model, q0)
    if ctrl is not None and trace is not None:
        ctrl.trace = trace  # runs_compiled3d: the Python loop
    sc = config.scenario
    sensor = Sensor(fit("scenario.noise_X", sc.noise_X, 12), fit("scenario.noise_X_dot", sc.noise_X_dot, 12),
                    sc.noise_seed)  # fmt: skip
    n_samples = n_steps // every + 2 + (n_steps % every != 0)  # and the state where a run stopped
    widths = {"q": model.nq, "v": model.nv, "target_q": 7, "target_twist": 6, "invariants": 7, "tau": model.nv}
    rec = {k: np.zeros(n_samples) if k in ("t", "closure", "w_norm") else np.zeros((n_samples, widths.get(k, 12)))
           for k in SPATIAL_ARRAYS}  # fmt: skip
    step, target, inv, weld, task = (model.fn(n) for n in ("step", "target", "invariants", "weld", "task"))
    ref = reference_rotations(model, q0)
    X_ref = ctrl.reference if isinstance(ctrl, SpatialController) else reference(config, model, q0)
    d = config.disturbance()
    p, h = model.c, sim.dt
    tau, terms = np.zeros(model.nv), None
    x = np.r_[q0, v0]
    prev_quat = None
    status, message, k_s, signum = "complete", "", 0, None
    limits = config.robot.joint_limits()
    error: SimulationError | None = None

    def record(t: float, x: np.ndarray, tau: np.ndarray, terms) -> None:
        nonlocal k_s, prev_quat
        q, v = x[: model.nq], x[model.nq :]
        p_l, R_l, tw = target.into(q, v, p)
        quat = quat_from_matrix(R_l)
        if prev_quat is not None and quat @ prev_quat < 0:  # one continuous quaternion along the run
            quat = -quat
        prev_quat = quat
        X, X_dot = task.into(q, v, ref, p)[:2]
        row = {"t": t, "q": q, "v": v, "target_q": np.r_[p_l, quat], "target_twist": tw, "X": X, "X_dot": X_dot,
               "X_d": X_ref(t)[0], "invariants": inv.into(q, v, p)[0],
               "closure": np.linalg.norm(weld.into(q, p)[0]) if model.structure.n_constraints else 0.0}  # fmt: skip
        for k, val in row.items():
            rec[k][k_s] = val
        hold(k_s, tau, terms)
        k_s += 1
        if not rec["closure"][k_s - 1] <= sim.max_closure:
            raise ClosureError(f"t = {t:.4f} s: the weld residual {rec['closure'][k_s - 1]:.3g} exceeds "
                               f"simulation.max_closure = {sim.max_closure:g} (m and rad): the closed chain came "
                               "apart")  # fmt: skip
        stop_at_limits(k_s - 1, ("lower", "upper", "velocity"))

    def stop_at_limits(row: int, kinds: tuple[str, ...]) -> None:  # simulation.limits = "stop", at a sample
        if sim.limits != "stop" or not limits:
            return
        s = slice(row, row + 1)
        for hit in crossed(limits, model.joint_names, rec["t"][s], rec["q"][s, 7:], rec["v"][s, 6:], rec["tau"][s, 6:]):
            if hit["kind"] in kinds:
                raise LimitError(limit_message(hit))

    def hold(row: int, tau: np.ndarray, terms) -> None:  # the input held from the row's sample on, and its terms
        rec["tau"][row] = tau
        stop_at_limits(row, ("effort",))
        if terms is not None:
            for name, v in (("u_model", terms.model), ("u_rfnn", terms.rfnn), ("u_mu", terms.mu)):
                if v.size:  # a controller that does not report a term leaves it zero
                    rec[name][row] = v
            rec["w_norm"][row] = terms.w_norm
            if terms.rfnn_bound is not None:
                rec["rfnn_err_bound"][row] = terms.rfnn_bound

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", desc=f"simulate {c.name} ({model.structure.slug})", mininterval=0.5)
    st = LoopState(t=0.0, x=x, tau=tau, terms=terms, ctrl=ctrl)

    saturation = Saturation(limits, model.joint_names, model.nv) if c.saturate else None

    def make_kernel() -> SpatialLoop | None:  # saturation: the Python loop (the kernel does not clip)
        ctrl = st.ctrl
        return SpatialLoop(model, ctrl, sensor, config, ref, d, n_sub) if loop == "compiled" and \
            runs_compiled3d(ctrl) and saturation is None else None  # fmt: skip

    kernel = make_kernel()
    # the first control period (a deferred controller is built there, from the samples before it)
    k_on = next((k for k in range(0, n_steps + 1, n_sub) if k * h >= c.t_on - 1e-12), n_steps + 1)

    def identify_target() -> None:  # controller.model = "identified": the controller from the free motion
        nonlocal kernel
        from .identify import from_measurements, identified_robot

        est, method = from_measurements(model, rec["q"][:k_s], rec["v"][:k_s], sc, (0.0, rec["t"][k_s - 1]))
        st.ctrl = _controller(config, model, q0, identified_robot(config.robot, est))
        st.identification = {**est.as_dict(), "method": method, "samples": k_s}
        if st.ctrl is not None and trace is not None:
            st.ctrl.trace = trace
        kernel = make_kernel()

    plant = _SpatialPlant(model, sim, ref, d)
    clock = Schedule(h, n_steps, n_sub, every, c.t_on, n_steps * h)
    free_stats = FreeStats()

    def python_step(k: int) -> None:  # the reference (capture_ctrl.loop); Python records the samples
        reference_step(k, st, plant, sensor, clock, c.name, saturation)

    def advance(k: int, k1: int) -> None:  # plant steps k to k1: in the kernel, and what it declines in Python
        if deferred and st.ctrl is None and k < k_on < k1:
            advance(k, k_on)
            k = k_on
        if deferred and st.ctrl is None and k == k_on:
            identify_target()
        while k < k1:
            if kernel is not None:
                result = kernel.run(st, k, k1)
                stop = k1 if result == DONE else kernel.spec.stop
                st.steps["compiled"] += stop - k + (result == STATE)
                k = stop
                if result == STATE:
                    plant.check(st.t, st.x)  # raises its error
                    k += 1
                elif result == ERROR:
                    raise SimulationError(f"t = {st.t:.4f} s: a generated function reported an error in the "
                                          "compiled loop")  # fmt: skip
            while k < k1 and (kernel is None or k == kernel.spec.stop):  # what the kernel declined, or all
                python_step(k)
                st.steps["python"] += 1
                k += 1

    free = FreeKernel(model, p, d, 0, sim) if loop == "compiled" and saturation is None else None
    controlled = ctrl is not None or deferred

    def free_phase_to(k: int, k1: int) -> None:  # steps k to k1 as a free phase (capture_ctrl.loop.free_phase)
        def at_sample(t: float, x: np.ndarray) -> None:
            record(t, x, st.tau, st.terms)

        tol = np.array([sim.rtol, sim.atol])
        if free is None:
            free_phase(st, plant, clock, k, k1, tol, free_stats, at_sample)
        else:
            free.run(st, plant, clock, k, k1, free_stats, at_sample)
        st.steps["free"] = st.steps.get("free", 0) + k1 - k

    try:
        record(0.0, x, tau, terms)
        k = 0
        while k < n_steps:
            end = phase_end(clock, k, n_steps, controlled) if sim.integrator == "dop853" else k
            if end > k:
                free_phase_to(k, end)
                k = end
                if k % every == 0 or k == n_steps:
                    record(st.t, st.x, st.tau, st.terms)
                if bar is not None:
                    bar.update(min(k - bar.n, n_steps - bar.n))
                continue
            k1 = min(n_steps, (k // every + 1) * every)  # to the next sample
            advance(k, k + 1)  # the step from the last sample on decides the input held from it (docs/results.md)
            if k % every == 0:  # (a free phase may end between two samples)
                hold(k_s - 1, st.tau, st.terms)
            advance(k + 1, k1)
            k = k1
            if k % every == 0 or k == n_steps:
                record(st.t, st.x, st.tau, st.terms)
            if bar is not None:
                bar.update(min(k1 - bar.n, n_steps - bar.n))
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        status, message = "incomplete", f"t = {st.t:.4f} s: interrupted by {signal.Signals(signum).name}"
    except SimulationError as exc:
        status, message, error = "incomplete", str(exc), exc
    except np.linalg.LinAlgError as exc:
        status, message = "incomplete", f"t = {st.t:.4f} s: linear solve failed in the controller ({exc})"
        error = SimulationError(message)
    finally:
        if bar is not None:
            bar.close()
    if status != "complete" and np.all(np.isfinite(st.x)) and st.t > rec["t"][k_s - 1]:
        try:
            record(st.t, st.x, st.tau, st.terms)  # the state where it stopped, as in a planar run
        except SimulationError:
            pass
    meta = {"status": status, "message": message, "dimension": 3, "package_version": __version__,
            "library_hash": model.hash, "scenario": config.name, "controller": c.name,
            "structure": model.structure.slug, "robot": config.robot.as_dict(), "config": config.as_tables(),
            "joint_names": model.joint_names, "columns": spatial_columns(config.robot),
            "impact": _impact_meta(config, model, q0, v0, tw0),
            "X_d": X_ref.X0.tolist(), **_controller_meta(st.ctrl, config), "loop": st.steps,
            "integrator": integrator_meta(sim, free_stats),
            "wall_time_s": time.perf_counter() - wall}  # fmt: skip
    if st.identification is not None:
        meta["identification"] = st.identification
    if saturation is not None:
        meta["saturation"] = saturation.record()
    arrays = {k: a[:k_s] for k, a in rec.items()}
    meta["limits"] = crossed(config.robot.joint_limits(), model.joint_names, arrays["t"], arrays["q"][:, 7:],
                             arrays["v"][:, 6:], arrays["tau"][:, 6:])  # fmt: skip
    res = SimResult(**arrays, meta=meta)
    if signum is not None:
        raise Interrupted(signum, res) from None
    if check and error is not None:
        error.result = res
        raise error
    return res


def _controller_meta(ctrl: SpatialController | None, config) -> dict:
    """The H-infinity design and the networks' bounds and ranks (per subsystem) of a run."""
    if ctrl is None:
        return {}
    out: dict = {}
    hinf = getattr(ctrl, "hinf", None)  # a user's controller may have neither
    if hinf is not None:
        out["hinf"] = {"riccati_residual": hinf.residual, "P_eig_min": float(np.linalg.eigvalsh(hinf.P).min())}
    if getattr(ctrl, "networks", None):
        form = config.network_form
        net: dict = {"algorithm": form, "subsystems": ["base", "target"], "rules": ctrl.networks[0].n_rules,
                     "terms": sum(n.n_terms for n in ctrl.networks)}  # fmt: skip
        if all(isinstance(n, LowRankRFNN) for n in ctrl.networks):
            st = [n.stats for n in ctrl.networks]
            net.update({"err_bound_max": max(s["bound_max"] for s in st),
                        "err_bound_rel": max(s["bound_rel"] for s in st), "tolerance": ctrl.networks[0].tolerance,
                        "max_abs_output": [s["ref"] for s in st],
                        "peak_ranks": [[s["r1_max"], s["r2_max"]] for s in st],
                        "capacity": ctrl.networks[0].cap, "saturated": sum(s["saturated"] for s in st)})  # fmt: skip
        out["rfnn"] = net
    return out


def _impact_meta(config, model, q0: np.ndarray, v0: np.ndarray, tw0: np.ndarray) -> dict:
    """``meta["impact"]``: the rates after it, the impulses and the energy lost (the robot
    at rest before it, as the planar record). The hands' impulses ``[force; moment]`` (world,
    at each hand's origin) solve ``M v+ = sum J_k^T Lambda_k``; the target takes the opposite."""
    from .predict import predict_target

    grips = [k for k, a in enumerate(config.robot.arms) if a.grip is not None]
    frames = [model.hand(k, q0) for k in grips]
    J = np.vstack([f[2] for f in frames])
    hands = np.linalg.lstsq(J.T, model.M(q0) @ v0, rcond=None)[0].reshape(-1, 6)
    force = hands[:, :3].sum(axis=0)
    moment = sum(h[3:] + np.cross(f[0], h[:3]) for h, f in zip(hands, frames))
    before = float(predict_target(config, [0.0]).energy()[0])
    lost = before - float(model.invariants(q0, v0)[0])
    return {"v_plus": v0.tolist(), "target_twist_plus": tw0.tolist(), "q_capture": q0.tolist(),
            "hand_impulses": hands.tolist(), "target_impulse": np.r_[-force, -moment].tolist(),
            "energy_before_J": before, "energy_loss_J": lost, "energy_loss_fraction": lost / before if before else 0.0,
            "base_twist_post": v0[:6].tolist()}  # fmt: skip
