"""Task-space controllers of section III and their baselines.

All of them compute ``tau_bar`` (generalized forces on q_f) and distribute it over the
nine actuators by eq. 25 and eq. 47. A controller sees only its own model (the
nominal one, ``model_scale`` times the compiled model at the controller's parameters,
or the true one for ``computed-torque-exact``) and the measurement its sensor gives;
it neither owns nor reads the plant.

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

from .config import ControllerSettings
from .hinf import HinfDesign, design_hinf
from .model import Model
from .rfnn import RFNN, bind_kernel
from .sensor import Measurement
from .trajectory import Reference

__all__ = ["ControlOutput", "ControlTerms", "Controller", "law_settings", "make_controller"]


@dataclass
class ControlTerms:
    """The terms of eq. 34 at one sample, for diagnostics."""

    model: np.ndarray = field(default_factory=lambda: np.zeros(6))  # M_hat v + H_hat X_dot
    rfnn: np.ndarray = field(default_factory=lambda: np.zeros(6))  # W^T Phi
    mu: np.ndarray = field(default_factory=lambda: np.zeros(6))  # eq. 38
    w_norm: float = 0.0  # ||W||_F after the update


@dataclass(frozen=True)
class ControlOutput:
    """What :meth:`Controller.step` returns: the input to hold and the terms that made it."""

    tau: np.ndarray  # (9,) [N, N, N m, N m x 6]
    terms: ControlTerms


class Controller:
    """Sampled task-space controller; ``step(t, y)`` returns a :class:`ControlOutput`.

    Parameters
    ----------
    settings : ControllerSettings
        The ``[controller]`` table.
    model : Model
        The controller's own model (nominal, or the true one for
        ``computed-torque-exact``); ``settings.model_scale`` scales it except for
        ``computed-torque-exact``.
    reference : Reference
        The desired output X_d(t) and its derivatives.
    q_capture : (9,) array
        Capture pose (for ``pd``'s constant gain matrix).
    max_condition : float
        Largest condition number of the model's G_R, J_lL, J_0, M_bar it accepts.
    """

    def __init__(self, settings: ControllerSettings, model: Model, reference: Reference, q_capture,
                 max_condition: float = 1e8):  # fmt: skip
        c = settings
        self.name = c.name
        self.settings = settings
        self.K_p, self.K_v = np.asarray(c.K_p), np.asarray(c.K_v)
        self.E = np.asarray(c.E)
        self.reference = reference
        self.dt = c.period
        self.max_condition = max_condition
        self.use_rfnn = c.name in ("rfnn-hinf", "rfnn-only")
        self.use_mu = c.name in ("rfnn-hinf", "mu-only")
        self.exact = c.name == "computed-torque-exact"
        self.scale = 1.0 if self.exact else c.model_scale
        self.model = model
        self._ctrl = model.fn("ctrl_model")
        self.hinf: HinfDesign | None = None
        if self.use_rfnn or self.use_mu:
            self.hinf = design_hinf(c.K_p, c.K_v, c.Q, c.Gamma, c.omega)
        self.rfnn: RFNN | None = None
        if self.use_rfnn:
            self.rfnn = RFNN(12, c.centres, c.widths, 6, c.Lambda, bind_kernel(model.library), c.recurrence,
                             c.leakage, c.max_weight_norm)  # fmt: skip
        self.pd_gain = c.model_scale * model.M_bar_X(q_capture) if c.name == "pd" else None
        self._law = model.fn("control_law")
        self._settings = law_settings(
            self.K_p, self.K_v, 1.0 if self.pd_gain is not None else self.scale, self.use_mu, self.E,
            self.hinf.gain if self.hinf else None, self.hinf.BtP if self.hinf else None,
        )  # fmt: skip
        self._zeros6, self._zeros36 = np.zeros(6), np.zeros(36)

    def step(self, t: float, y: Measurement) -> ControlOutput:
        """The input over the next sample period for the measurement ``y`` at time ``t``.

        Parameters
        ----------
        t : float
            Sample time [s].
        y : Measurement
            The state at which the controller evaluates its model, and the measured
            output X, X_dot.

        Returns
        -------
        ControlOutput

        Raises
        ------
        SingularConfigurationError
            The controller's own model is ill-conditioned at ``y.q``.
        """
        _, _, M_X, H_X, Omega, guards = self._ctrl.into(y.q, y.qfd, self.model.p)
        if not guards.max() <= self.max_condition:  # a bound; NaN also fails
            self.model.check_condition(t, y.q, self.max_condition)
        X_d, X_d_dot, X_d_ddot = self.reference(t)
        err = np.concatenate([X_d - y.X, X_d_dot - y.X_dot])  # Y = [e; e_dot] (eq. 36)
        terms = ControlTerms()
        w_phi, mu_ = self._zeros6, None
        if self.rfnn is not None:
            mu_ = self.rfnn.memberships(err)
            w_phi = terms.rfnn = self.rfnn.output(mu_).copy()  # W^T Phi, eq. 22
        if self.pd_gain is not None:  # constant gains: M_X := the frozen matrix, no H term
            M_flat, H_flat, X_d_ddot = self.pd_gain.ravel(order="F"), self._zeros36, self._zeros6
        else:
            M_flat, H_flat = M_X.ravel(order="F"), H_X.ravel(order="F")
        tau, u_model, u_mu, g = self._law.into(M_flat, H_flat, Omega.ravel(order="F"), y.X_dot, err, X_d_ddot,
                                               w_phi, self._settings)  # fmt: skip
        terms.model, terms.mu = u_model.copy(), u_mu.copy()
        if mu_ is not None:
            self.rfnn.update(mu_, g, self.dt, out=w_phi)  # eq. 40
            terms.w_norm = self.rfnn.weight_norm()
        return ControlOutput(tau=tau.copy(), terms=terms)


def law_settings(K_p, K_v, scale: float, use_mu: bool, E, mu_gain=None, BtP=None) -> np.ndarray:
    """The ``settings`` vector of the generated ``control_law`` (layout ``LAW_SETTINGS``).

    Parameters
    ----------
    K_p, K_v : (6,) arrays
        Diagonals of the gains of eq. 34.
    scale : float
        Nominal model factor (``M_X_hat = scale M_X``).
    use_mu : bool
        Whether the H-infinity term of eq. 38 is on.
    E : (6,) array
        Diagonal of eq. 47's weight.
    mu_gain, BtP : (6, 12) arrays, optional
        ``Gamma^-1 B^T P`` and ``B^T P`` of the H-infinity design (zeros if omitted).

    Returns
    -------
    ndarray, shape (N_LAW_SETTINGS,)
    """
    out = np.zeros(N_LAW_SETTINGS)
    values = {"K_p": K_p, "K_v": K_v, "scale": [scale], "use_mu": [1.0 if use_mu else 0.0], "E": E,
              "mu_gain": np.zeros((6, 12)) if mu_gain is None else mu_gain,
              "BtP": np.zeros((6, 12)) if BtP is None else BtP}  # fmt: skip
    for name, (off, n) in LAW_SETTINGS.items():
        out[off : off + n] = np.ravel(values[name], order="F")
    return out


def make_controller(settings: ControllerSettings, model: Model, reference: Reference, q_capture,
                    max_condition: float = 1e8) -> Controller | None:  # fmt: skip
    """The controller named by ``settings.name`` (None for ``none``); see :class:`Controller`.

    Parameters
    ----------
    settings : ControllerSettings
        The ``[controller]`` table.
    model : Model
        The controller's own model.
    reference : Reference
        Desired output.
    q_capture : (9,) array
        Capture pose.
    max_condition : float
        Largest accepted condition number.
    """
    if settings.name == "none":
        return None
    return Controller(settings, model, reference, q_capture, max_condition)
