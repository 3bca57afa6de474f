"""The capture scenario: inverse kinematics, impact, free motion, sampled closed loop.

The plant is eq. 17 driven by ``U tau``, integrated by the generated RK4 step (which
projects the right arm back onto the weld manifold after every step, so the closure
residual stays at rounding level). The controller samples the state at its own rate
and holds its input between samples.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ._version import __version__
from .capture import capture_pose
from .config import Config
from .controller import Controller, check_condition, make_controller
from .errors import ConfigError, DivergenceError, SimulationError
from .impact import ImpactResult, capture_impact
from .model import Model, load_model
from .results import SimResult
from .trajectory import Reference

__all__ = ["Scenario", "prepare", "simulate"]


def _divisor(big: float, small: float, what: str) -> int:
    n = round(big / small)
    if n < 1 or abs(n * small - big) > 1e-9 * big:
        raise ConfigError(f"{what}: {big:g} s must be a whole multiple of simulation.dt = {small:g} s")
    return n


@dataclass(frozen=True)
class Scenario:
    """Everything fixed before the run starts."""

    config: Config
    model: Model
    q_capture: np.ndarray  # (9,)
    X_d: np.ndarray  # (6,) the capture pose
    reference: Reference
    impact: ImpactResult
    controller: Controller | None


def prepare(config: Config, model: Model | None = None, ctrl_model: Model | None = None) -> Scenario:
    """Capture pose, impact, reference and controller for ``config`` (raises on bad input).

    The controller's model is ``ctrl_model`` if given, else the plant's library at
    ``config.controller_params`` (the scenario's load errors, if any).
    """
    model = model.with_params(config.params) if model is not None else load_model(config.params)
    pose = capture_pose(config.params, config.capture)
    impact = capture_impact(model, pose.q, config.capture.q_dot, config.capture.load_velocity)
    X_d = model.X(pose.q)
    sc = config.scenario
    moving = sc.reference == "quintic"
    reference = Reference(X_d, np.asarray(sc.move) if moving else np.zeros(6), sc.move_start, sc.move_duration)
    if ctrl_model is None and config.controller_params != config.params:
        ctrl_model = model.with_params(config.controller_params)
    ctrl = make_controller(config, model, reference, pose.q, ctrl_model)
    return Scenario(config, model, pose.q, X_d, reference, impact, ctrl)


class _Recorder:
    def __init__(self, n: int):
        self.n = 0
        z = lambda *s: np.zeros((n, *s))  # noqa: E731
        self.a = {"t": z(), "q": z(9), "qd": z(9), "X": z(6), "X_dot": z(6), "X_d": z(6), "tau": z(9), "closure": z(),
                  "invariants": z(4), "u_model": z(6), "u_rfnn": z(6), "u_mu": z(6), "w_norm": z()}  # fmt: skip

    def add(self, model: Model, outputs, t, x, tau, terms, X_d) -> None:
        q, qfd = x[:9], x[9:]
        X, X_dot, weld, inv = outputs.into(q, qfd, model.p)
        k, a = self.n, self.a
        a["t"][k], a["q"][k], a["X"][k], a["X_dot"][k], a["tau"][k] = t, q, X, X_dot, tau
        a["X_d"][k] = X_d
        a["closure"][k], a["invariants"][k] = np.linalg.norm(weld), inv
        a["qd"][k] = model.qd_full(q, qfd)[0]
        if terms is not None:
            a["u_model"][k], a["u_rfnn"][k], a["u_mu"][k] = terms.model, terms.rfnn, terms.mu
            a["w_norm"][k] = terms.w_norm
        self.n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: v[: self.n].copy() for k, v in self.a.items()}


def _check_state(t: float, x: np.ndarray, sim) -> None:
    if not np.all(np.isfinite(x)):
        i = int(np.flatnonzero(~np.isfinite(x))[0])
        raise DivergenceError(
            f"t = {t:.4f} s: the state is not finite ({'q' if i < 9 else 'qf_dot'}[{i % 9}] = {x[i]})"
        )
    pos = np.abs(x[:2]).max()
    if pos > sim.max_position:
        raise DivergenceError(
            f"t = {t:.4f} s: base position |x0|, |y0| = {pos:.4g} m exceeds "
            f"simulation.max_position = {sim.max_position:g} m"
        )
    rate = np.abs(x[9:]).max()
    if rate > sim.max_rate:
        raise DivergenceError(f"t = {t:.4f} s: |qf_dot| = {rate:.4g} exceeds simulation.max_rate = {sim.max_rate:g}")


def simulate(
    config: Config, model: Model | None = None, *, ctrl_model: Model | None = None, progress: bool = False,
) -> SimResult:  # fmt: skip
    """Run the scenario of ``config`` and return its sampled trajectory.

    Parameters
    ----------
    config : Config
    model : Model, optional
        The plant's compiled model (loaded if omitted; its parameters are replaced by
        ``config.params``).
    ctrl_model : Model, optional
        The controller's model, when it should differ from the plant's (default: same).
    progress : bool
        Show a progress bar.

    Raises
    ------
    SimulationError
        The run stopped (singular configuration, divergence); ``exc.result`` holds the
        trajectory up to that point, marked incomplete with the reason in ``meta``.
    """
    t_wall = time.perf_counter()
    sc = prepare(config, model, ctrl_model)
    sim, c = config.simulation, config.controller
    dt = sim.dt
    n_sub = _divisor(c.period, dt, "controller period 1/controller.rate")
    n_samp = _divisor(1.0 / sim.sample_rate, dt, "output period 1/simulation.sample_rate")
    n_steps = int(math.floor(sim.t_end / dt + 1e-9))
    last = sim.t_end - n_steps * dt  # a final partial step lands exactly on t_end
    rec = _Recorder(n_steps // n_samp + 3)
    m = sc.model
    step, outputs, guards = m.fn("step"), m.fn("outputs"), m.fn("guards")
    x = np.concatenate([sc.q_capture, sc.impact.qfd])
    tau = np.zeros(9)
    h = np.array([dt])
    d = config.scenario.disturbance
    ctrl = sc.controller
    terms = ctrl.terms if ctrl else None
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n_steps, unit="step", desc=f"simulate {c.name}", leave=False, mininterval=0.5)
    t = 0.0
    status, message = "complete", ""
    try:
        for i in range(n_steps + (1 if last > 1e-12 else 0)):
            t = i * dt
            if i % n_sub == 0:
                q, qfd = x[:9], x[9:]
                if not guards.into(q, qfd, m.p)[0].max() <= sim.max_condition:  # the plant's (a bound; NaN fails)
                    check_condition(m, t, q, qfd, sim.max_condition)
                if ctrl is not None and t >= c.t_on - 1e-12:
                    tau = ctrl.step(t, q, qfd)  # checks its own model's matrices
            if i % n_samp == 0:
                rec.add(m, outputs, t, x, tau, terms, sc.reference(t)[0])
            if i == n_steps:
                h[0] = last
            x = step.into(x, tau, m.p, h, d)[0].copy()
            _check_state(t + h[0], x, sim)
            if bar is not None and i % 500 == 0:
                bar.update(min(500, n_steps - bar.n))
        t = sim.t_end
        rec.add(m, outputs, t, x, tau, terms, sc.reference(t)[0])
    except (SimulationError, np.linalg.LinAlgError) as exc:
        status, message = "incomplete", str(exc)
        if isinstance(exc, np.linalg.LinAlgError):
            message = f"t = {t:.4f} s: linear solve failed in the controller ({exc})"
        if np.all(np.isfinite(x)):
            rec.add(m, outputs, t, x, tau, terms, sc.reference(t)[0])
        error: Exception = exc if isinstance(exc, SimulationError) else SimulationError(message)
    finally:
        if bar is not None:
            bar.close()
    result = SimResult(**rec.arrays(), meta=_meta(sc, status, message, time.perf_counter() - t_wall))
    if status != "complete":
        error.result = result  # type: ignore[attr-defined]
        raise error
    return result


def _meta(sc: Scenario, status: str, message: str, wall: float) -> dict:
    cfg, imp, ctrl = sc.config, sc.impact, sc.controller
    meta = {
        "status": status,
        "message": message,
        "package_version": __version__,
        "library_hash": sc.model.hash,
        "scenario": cfg.name,
        "controller": cfg.controller.name,
        "config": cfg.as_tables(),
        "params": cfg.params.as_dict(),
        "X_d": sc.X_d.tolist(),
        "impact": {
            "qfd_post": imp.qfd.tolist(),
            "ql_dot_post": imp.ql_dot_post.tolist(),
            "invariants_pre": imp.invariants_pre.tolist(),
            "invariants_post": imp.invariants_post.tolist(),
            "energy_loss_J": imp.energy_loss,
            "energy_loss_fraction": imp.energy_loss_fraction,
        },
        "wall_time_s": wall,
    }
    if ctrl is not None and ctrl.hinf is not None:
        meta["hinf"] = {
            "riccati_residual": ctrl.hinf.residual,
            "P_eig_min": float(np.linalg.eigvalsh(ctrl.hinf.P).min()),
        }
    if ctrl is not None and ctrl.rfnn is not None:
        meta["rfnn"] = {"terms": ctrl.rfnn.n_terms, "rules": ctrl.rfnn.n_rules}
    return meta
