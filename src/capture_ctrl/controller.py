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

from capture_ctrl_core.layout import N_TASK, law_settings_layout

from .config import ControllerSettings, fit
from .errors import ConfigError
from .hinf import HinfDesign, design_hinf
from .kinds import TaskSpaceLaw, law_of, make_controller
from .model import PlanarModel
from .rfnn import RFNN, LowRankRFNN, make_network
from .sensor import Measurement
from .trajectory import Reference

__all__ = ["ControlOutput", "ControlTerms", "Controller", "law_settings", "make_controller"]

#: Condition bound of the partition's dependent block A_d (the paper's G_R) above which the
#: controller takes other dependent joints (pivoted QR of A_w), and below which it returns
#: to the robot's own partition (the paper's for its robot).
PARTITION_SWITCH, PARTITION_RETURN = 1e3, 1e2


@dataclass
class ControlTerms:
    """The terms of eq. 34 at one sample, for diagnostics (each n_f; empty: not reported)."""

    model: np.ndarray = field(default_factory=lambda: np.zeros(0))  # M_hat v + H_hat X_dot (n_f)
    rfnn: np.ndarray = field(default_factory=lambda: np.zeros(0))  # W^T Phi (n_f)
    mu: np.ndarray = field(default_factory=lambda: np.zeros(0))  # eq. 38 (n_f)
    w_norm: float = 0.0  # ||W||_F after the update
    rfnn_bound: np.ndarray | None = None  # certified |W^T Phi - exact| per output (low-rank network)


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
    model : PlanarModel
        The controller's own model (nominal, or the true one for
        ``computed-torque-exact``); ``settings.model_scale`` scales it except for
        ``computed-torque-exact``.
    reference : Reference
        The desired output X_d(t) and its derivatives.
    q_capture : (n,) array
        Capture pose (for ``pd``'s constant gain matrix and the null-space posture).
    max_condition : float
        Largest condition number of the model's G_R, J_lL, J_0, M_bar it accepts.
    law : type, optional
        The :class:`~capture_ctrl.kinds.TaskSpaceLaw` whose terms it runs (default: that of
        ``settings.name``).

    Notes
    -----
    With more than 6 degrees of freedom (a redundant robot) the law is eq. 34 written
    with the dynamically consistent inverse of J_0 (``M_X = J_0^T Lambda``, n_f x 6) plus
    a null-space term that damps the internal motion toward the capture posture; the
    RFNN then has n_f outputs. With fewer than 6 the task X cannot be controlled and the
    controller is refused.
    """

    def __init__(self, settings: ControllerSettings, model: PlanarModel, reference: Reference, q_capture,
                 max_condition: float = 1e8, law: type[TaskSpaceLaw] | None = None):  # fmt: skip
        c = settings
        law = law or law_of(c.name)
        nf, nj = model.n_f, model.n - 3
        if nf < N_TASK:
            raise ConfigError(
                f"controller {c.name}: the closed chain has {nf} degrees of freedom, fewer than the 6 of the task "
                f"X = [base pose; target pose]; this robot ({model.structure.slug}) cannot be controlled this way"
            )
        self.name = c.name
        self.settings = settings
        self.identification: dict | None = None  # set when the model was identified at t_on
        self.redundant = nf > N_TASK
        self.K_p, self.K_v = np.asarray(c.K_p), np.asarray(c.K_v)
        self.E = fit("controller.E", c.E, nj)
        self.reference = reference
        self.dt = c.period
        self.max_condition = max_condition
        self.use_rfnn, self.use_mu, self.scale, frozen = law.terms(c)
        self.model = model
        self._ctrl = model.fn("ctrl_model")
        self.hinf: HinfDesign | None = None
        if self.use_rfnn or self.use_mu:
            self.hinf = design_hinf(c.K_p, c.K_v, c.Q, c.Gamma, c.omega)
        self.rfnn: RFNN | LowRankRFNN | None = make_network(c, nf, model.library) if self.use_rfnn else None
        self.q_capture = np.asarray(q_capture, dtype=float)
        self._default = model.default_partition.ravel(order="F")
        self._set_partition(model.default_partition)
        #: ``[t, dependent coordinates]`` each time the partition changed during the run.
        self.partition_changes: list[tuple[float, list[str]]] = []
        self.pd_gain = None
        if frozen:  # pd: the nominal model's matrices frozen at the capture pose
            if self.redundant:
                M_X, _, MXp, N_M = (np.array(a) for a in self._ctrl.into(q_capture, np.zeros(nf), self._part,
                                                                          model.p)[2:-2])  # fmt: skip
                self.pd_gain = [c.model_scale * M_X, np.zeros(nf), MXp / c.model_scale, c.model_scale * N_M]
            else:
                self.pd_gain = [c.model_scale * model.M_bar_X(q_capture), np.zeros((N_TASK, N_TASK))]
        self._law = model.fn("control_law")
        self._settings = law_settings(
            self.K_p, self.K_v, 1.0 if self.pd_gain is not None else self.scale, self.use_mu, self.E,
            self.hinf.gain if self.hinf else None, self.hinf.BtP if self.hinf else None,
            K_null=(c.null_K_p, c.null_K_v) if self.redundant else None,
        )  # fmt: skip
        self._zeros_task, self._zeros_nf = np.zeros(N_TASK), np.zeros(nf)
        #: When a list, each step appends ``[t, q, qfd, X, X_dot, tau]`` (the replay of an export).
        self.trace: list | None = None

    def _set_partition(self, partition: np.ndarray) -> None:
        self._part = np.asarray(partition, dtype=float).ravel(order="F")
        st = self.model.structure
        self._indep = list(st.independent_of(st.dependent_of(partition)))

    def _model_at(self, q, qd) -> list[np.ndarray]:
        return self._ctrl.into(q, qd[self._indep], self._part, self.model.p)

    def _evaluate_model(self, t: float, q, qd) -> list[np.ndarray]:
        """``ctrl_model`` at ``(q, qd)`` in a partition whose dependent joints follow from the
        others: the robot's own while it is well-conditioned, else the best one (pivoted QR
        of the weld Jacobian), with hysteresis. eq. 31's model terms and eq. 47's torques are
        the same in any valid partition (tested); the coordinates of tau_bar change."""
        st = self.model.structure
        if st.n_constraints and not np.array_equal(self._part, self._default):
            home = self._ctrl.into(q, qd[list(self.model.independent)], self._default, self.model.p)
            if home[-1][0] <= PARTITION_RETURN:
                self._change_partition(t, self.model.default_partition)
        out = self._model_at(q, qd)
        if st.n_constraints and not out[-1][0] <= PARTITION_SWITCH:
            self._change_partition(t, self.model.best_partition(q))
            out = self._model_at(q, qd)
        return out

    def _change_partition(self, t: float, partition: np.ndarray) -> None:
        if np.array_equal(np.ravel(partition, order="F"), self._part):
            return
        self._set_partition(partition)
        labels = self.model.robot.q_labels()
        self.partition_changes.append((t, [labels[i] for i in self.model.structure.dependent_of(partition)]))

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
        model_out = self._evaluate_model(t, y.q, y.qd)
        Omega, guards = model_out[-2], model_out[-1]
        qfd = y.qd[self._indep]
        if not guards.max() <= self.max_condition:  # a bound; NaN also fails
            self.model.check_condition(t, y.q, self.max_condition, self._part.reshape((self.model.n - 3,) * 2,
                                                                                       order="F"))  # fmt: skip
        X_d, X_d_dot, X_d_ddot = self.reference(t)
        err = np.concatenate([X_d - y.X, X_d_dot - y.X_dot])  # Y = [e; e_dot] (eq. 36)
        terms = ControlTerms(rfnn=self._zeros_nf.copy())
        w_phi, mu_ = self._zeros_nf, None
        if self.rfnn is not None:
            mu_ = self.rfnn.memberships(err)
            w_phi = terms.rfnn = self.rfnn.output(mu_)  # W^T Phi, eq. 22
            if isinstance(self.rfnn, LowRankRFNN):
                terms.rfnn_bound = self.rfnn.bound.copy()
        mats = list(model_out[2:-2])  # M_X, H_X (square) or M_X, h_X, M_X_pinv, N_M (redundant)
        if self.pd_gain is not None:  # constant gains: the frozen matrices, no velocity term
            if self.redundant:  # ... projected on the current task space, and the current null space
                task = mats[0] @ mats[2]  # M_X M_X^#: the projector onto task forces, at this state
                mats = [task @ self.pd_gain[0], self.pd_gain[1], self.pd_gain[2], self.settings.model_scale * mats[3]]
            else:
                mats = self.pd_gain
            X_d_ddot = self._zeros_task
        flat = [a.ravel(order="F") for a in mats]
        O_flat = Omega.ravel(order="F")
        if self.redundant:
            e_null = y.q[self._indep] - self.q_capture[self._indep]
            e_null[3:] = np.arctan2(np.sin(e_null[3:]), np.cos(e_null[3:]))  # joint angles modulo 2 pi
            args = (*flat, O_flat, err, X_d_ddot, w_phi, e_null, qfd, self._settings)
        else:
            args = (*flat, O_flat, y.X_dot, err, X_d_ddot, w_phi, self._settings)
        tau, u_model, u_mu, g = self._law.into(*args)
        terms.model, terms.mu = u_model.copy(), u_mu.copy()
        if mu_ is not None and self.rfnn is not None:
            self.rfnn.update(mu_, g, self.dt, out=w_phi)  # eq. 40
            terms.w_norm = self.rfnn.weight_norm()
        if self.trace is not None:
            self.trace.append(np.concatenate([[t], y.q, y.qd[list(self.model.independent)], y.X, y.X_dot, tau]))
        return ControlOutput(tau=tau.copy(), terms=terms)


def law_settings(K_p, K_v, scale: float, use_mu: bool, E, mu_gain=None, BtP=None, K_null=None,
                 frozen: bool | None = None) -> np.ndarray:  # fmt: skip
    """The ``settings`` vector of the generated ``control_law`` (``layout.law_settings_layout``).

    Parameters
    ----------
    K_p, K_v : (n_x,) arrays
        Diagonals of the gains of eq. 34 (one per task output).
    scale : float
        Nominal model factor (``M_X_hat = scale M_X``).
    use_mu : bool
        Whether the H-infinity term of eq. 38 is on.
    E : (n - 3,) array
        Diagonal of eq. 47's weight, one entry per joint.
    mu_gain, BtP : (n_x, 2 n_x) arrays, optional
        ``Gamma^-1 B^T P`` and ``B^T P`` of the H-infinity design (zeros if omitted).
    K_null : (2,) array, optional
        Null-space stiffness and damping of a redundant robot.
    frozen : bool, optional
        The law of a spatial robot (given: its ``frozen`` flag, pd's frozen gains).

    Returns
    -------
    ndarray
    """
    nx = len(K_p)
    layout, size = law_settings_layout(len(E), redundant=K_null is not None, n_task=nx, spatial=frozen is not None)
    out = np.zeros(size)
    values = {"K_p": K_p, "K_v": K_v, "scale": [scale], "use_mu": [1.0 if use_mu else 0.0], "E": E,
              "mu_gain": np.zeros((nx, 2 * nx)) if mu_gain is None else mu_gain,
              "BtP": np.zeros((nx, 2 * nx)) if BtP is None else BtP, "K_null": K_null,
              "frozen": [float(bool(frozen))]}  # fmt: skip
    for name, (off, n) in layout.items():
        out[off : off + n] = np.ravel(values[name], order="F")
    return out


TaskSpaceLaw.implementations[2] = Controller
