"""Task-space controllers of section III and their baselines.

All of them compute ``tau_bar`` (generalized forces on q_f) and distribute it over the
nine actuators by eq. 25 and eq. 47. The controller only sees its own model: the
nominal one (``model_scale`` times the compiled model at the controller's parameters),
or the true one for ``computed-torque-exact``.

=========================  ==========================================================
``rfnn-hinf``              eq. 34: computed torque on the nominal model + RFNN + mu
``no-compensation``        eq. 34 without W^T Phi and mu (the paper's Figs. 10-14)
``mu-only``                eq. 34 without W^T Phi
``rfnn-only``              eq. 34 without mu
``computed-torque-exact``  eq. 34 on the true model, no RFNN, no mu (ideal baseline)
``pd``                     tau_bar = M_X_hat(capture) (K_p e + K_v e_dot): constant gains
``none``                   no input (free motion)
=========================  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from capture_ctrl_codegen.layout import LAW_SETTINGS, N_LAW_SETTINGS

from .config import Config
from .errors import SingularConfigurationError
from .hinf import HinfDesign, design_hinf
from .model import Model
from .rfnn import RFNN, bind_kernel
from .trajectory import Reference

__all__ = ["Controller", "ControlTerms", "law_settings", "make_controller"]


@dataclass
class ControlTerms:
    """The terms of eq. 34 at the last sample, for diagnostics."""

    model: np.ndarray = field(default_factory=lambda: np.zeros(6))  # M_hat v + H_hat X_dot
    rfnn: np.ndarray = field(default_factory=lambda: np.zeros(6))  # W^T Phi
    mu: np.ndarray = field(default_factory=lambda: np.zeros(6))  # eq. 38
    w_norm: float = 0.0  # ||W||_F after the update


class Controller:
    """Sampled task-space controller; ``step(t, q, qfd)`` returns tau (9,).

    Parameters
    ----------
    config : Config
    plant : Model
        The true model; used only to read the measured output X, X_dot.
    reference : Reference
        The desired output X_d(t) and its derivatives.
    q_capture : (9,) array
        Capture pose (for ``pd``'s constant gain matrix).
    ctrl_model : Model, optional
        The controller's model (default: the plant's library and parameters).
    """

    def __init__(self, config: Config, plant: Model, reference: Reference, q_capture, ctrl_model: Model | None = None):
        c = config.controller
        self.name = c.name
        self.config = config
        self.K_p, self.K_v = np.asarray(c.K_p), np.asarray(c.K_v)
        self.E = np.asarray(c.E)
        self.reference = reference
        sc = config.scenario
        self._noise = (np.asarray(sc.noise_X), np.asarray(sc.noise_X_dot))
        self._noisy = bool(np.any(self._noise[0]) or np.any(self._noise[1]))
        self._rng = np.random.default_rng(sc.noise_seed)
        self.dt = c.period
        self.max_condition = config.simulation.max_condition
        self.use_rfnn = c.name in ("rfnn-hinf", "rfnn-only")
        self.use_mu = c.name in ("rfnn-hinf", "mu-only")
        self.exact = c.name == "computed-torque-exact"
        self.scale = 1.0 if self.exact else c.model_scale
        self.plant = plant
        self.model = plant if (self.exact or ctrl_model is None) else ctrl_model
        self._same_params = self.model.params == plant.params
        self._ctrl = self.model.fn("ctrl_model")
        self._meas = plant.fn("outputs")
        self.hinf: HinfDesign | None = None
        if self.use_rfnn or self.use_mu:
            self.hinf = design_hinf(c.K_p, c.K_v, c.Q, c.Gamma, c.omega)
            self._BtP = self.hinf.BtP
            self._mu_gain = self.hinf.gain
        self.rfnn: RFNN | None = None
        if self.use_rfnn:
            capacity = int((config.simulation.t_end - c.t_on) * c.rate) + 16
            self.rfnn = RFNN(12, c.centres, c.widths, 6, c.Lambda, bind_kernel(self.model.library), c.recurrence,
                             c.leakage, c.max_weight_norm, capacity=max(capacity, 16))  # fmt: skip
        self.pd_gain = None
        if c.name == "pd":
            self.pd_gain = c.model_scale * self.model.M_bar_X(q_capture)
        self.terms = ControlTerms()
        self._law = self.model.fn("control_law")
        self._settings = law_settings(
            self.K_p, self.K_v, 1.0 if self.pd_gain is not None else self.scale, self.use_mu, self.E,
            self._mu_gain if self.hinf else None, self._BtP if self.hinf else None,
        )  # fmt: skip
        self._zeros6, self._zeros36 = np.zeros(6), np.zeros(36)

    def step(self, t: float, q: np.ndarray, qfd: np.ndarray) -> np.ndarray:
        """Control input over the next sample period for the measured state."""
        X, X_dot, M_X, H_X, Omega, guards = self._ctrl.into(q, qfd, self.model.p)
        if not guards.max() <= self.max_condition:  # a bound; NaN also fails
            check_condition(self.model, t, q, qfd, self.max_condition)
        if not self._same_params:  # the measurement comes from the true plant
            X, X_dot = self._meas.into(q, qfd, self.plant.p)[:2]
        if self._noisy:
            X = X + self._rng.normal(0.0, self._noise[0])
            X_dot = X_dot + self._rng.normal(0.0, self._noise[1])
        X_d, X_d_dot, X_d_ddot = self.reference(t)
        y = np.concatenate([X_d - X, X_d_dot - X_dot])
        w_phi, mu_ = self._zeros6, None
        if self.rfnn is not None:
            mu_ = self.rfnn.memberships(y)
            w_phi = self.terms.rfnn = self.rfnn.output(mu_).copy()
        if self.pd_gain is not None:  # constant gains: M_X := the frozen matrix, no H term
            M_flat, H_flat, X_d_ddot = self.pd_gain.ravel(order="F"), self._zeros36, self._zeros6
        else:
            M_flat, H_flat = M_X.ravel(order="F"), H_X.ravel(order="F")
        tau, u_model, u_mu, g = self._law.into(M_flat, H_flat, Omega.ravel(order="F"), X_dot, y, X_d_ddot, w_phi,
                                               self._settings)  # fmt: skip
        self.terms.model, self.terms.mu = u_model.copy(), u_mu.copy()
        if mu_ is not None:
            self.rfnn.update(mu_, g, self.dt, out=w_phi)
            self.terms.w_norm = self.rfnn.weight_norm()
        return tau.copy()


def law_settings(K_p, K_v, scale: float, use_mu: bool, E, mu_gain=None, BtP=None) -> np.ndarray:
    """The ``settings`` vector of the generated ``control_law`` (layout LAW_SETTINGS)."""
    out = np.zeros(N_LAW_SETTINGS)
    values = {"K_p": K_p, "K_v": K_v, "scale": [scale], "use_mu": [1.0 if use_mu else 0.0], "E": E,
              "mu_gain": np.zeros((6, 12)) if mu_gain is None else mu_gain,
              "BtP": np.zeros((6, 12)) if BtP is None else BtP}  # fmt: skip
    for name, (off, n) in LAW_SETTINGS.items():
        out[off : off + n] = np.ravel(values[name], order="F")
    return out


def check_condition(model: Model, t: float, q, qfd, max_condition: float) -> None:
    """Raise if G_R, J_lL, J_0 or M_bar has condition number above ``max_condition``."""
    for name, A in (("G_R", model.G_R(q)), ("J_lL", model.J_lL(q)), ("J_0", model.J_0(q)), ("M_bar", model.M_bar(q))):
        cond = float(np.linalg.cond(A))
        if not np.isfinite(cond) or cond > max_condition:
            raise SingularConfigurationError(
                f"t = {t:.4f} s: {name} is singular or ill-conditioned (condition number {cond:.3g} > "
                f"simulation.max_condition = {max_condition:.3g})"
            )


def make_controller(config: Config, plant: Model, reference: Reference, q_capture,
                    ctrl_model: Model | None = None) -> Controller | None:  # fmt: skip
    """The controller named by ``config.controller.name`` (None for ``none``)."""
    if config.controller.name == "none":
        return None
    return Controller(config, plant, reference, q_capture, ctrl_model)
