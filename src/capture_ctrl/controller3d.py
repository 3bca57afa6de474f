"""The controller of section III for spatial robots (issue 27): eq. 28-47 on SE(3) x SE(3).

The task is ``X = [p_0; a_0; p_l; a_l]`` (12): the base's and the target's world positions
and attitude coordinates ``a = 2 eps``, ``eps`` the vector part of the quaternion of the turn
``R R_c^T`` from the capture attitude ``R_c`` (world axes; ``a = 2 sin(theta/2) u`` is the
rotation vector to second order, and ``theta = 2 asin(|a| / 2)``). The chart is regular
while ``theta < pi``; its rate is ``a_dot = (cos(theta/2) I - [eps]_x) w`` for the world
angular velocity ``w`` (``J_X`` of the generated ``task``), so ``e = X_d - X`` obeys
eq. 23-25 and 35-37 exactly, with 12 outputs.

Eq. 31 in 3D, written so that it does not depend on a partition of the closed chain: with
``N`` a basis of the welds' rates and ``a_p`` the acceleration that keeps them closed,
``M_bar = N^T M_t N`` and ``J_0 = J_X N``,

- ``M_X = (J_0 M_bar^-1 J_0^T)^-1`` (12 x 12): the task-space inertia (``M_bar J_0^-1`` in
  the paper's coordinates when ``n_f = 12``; the dynamically consistent one when ``n_f > 12``);
- ``H_X X_dot = M_X (J_0 M_bar^-1 N^T (h_t + M_t a_p) - J_X a_p - dX)``: the velocity terms,
  one vector (as for the planar redundant robot);
- a task force ``F`` (eq. 34) acts through ``N^T tau = J_0^T F`` plus, for ``n_f > 12``, the
  null-space term ``(I - J_0^T Jbar^T) N^T tau_0`` toward the capture posture;
- eq. 47: ``tau = E N (N^T E N)^-1 N^T tau``, the E-weighted minimum-norm input (base wrench
  6, then the joints). The welds' internal forces have no base component, so the base wrench
  is the task's, as in the paper.

Each of these is invariant under ``N -> N T``, so the law is smooth wherever the chain is.

The network. The paper's rule base over 24 inputs would be 3^24 rules; the law keeps the
paper's rule base per subsystem: one network for the base (inputs ``[e; e_dot]`` of its 6
outputs, 3^12 rules) and one for the target, each with its certified bound per output
(docs/rfnn.md, "In 3D").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import ControllerSettings, fit
from .controller import ControlOutput, ControlTerms, law_settings
from .errors import ConfigError, SingularConfigurationError
from .hinf import HinfDesign, design_hinf
from .kinds import TaskSpaceLaw, law_of
from .rfnn import LowRankRFNN, make_network
from .sensor import Measurement
from .trajectory import Reference

__all__ = ["N_TASK_3D", "SUBSYSTEMS", "SpatialController", "TaskSpace", "task_space"]

#: Outputs of the spatial task ``X = [base pose; target pose]``.
N_TASK_3D = 12

#: The subsystems of the network: each gets the errors and rates of its 6 outputs.
SUBSYSTEMS = (("base", slice(0, 6)), ("target", slice(6, 12)))

#: ``cos(theta / 2)`` below which an attitude is too far from its reference for the chart
#: (theta > 2 acos(0.05) = 174 degrees).
CHART_LIMIT = 0.05


@dataclass(frozen=True)
class TaskSpace:
    """Eq. 29 and 31 in 3D at one state (true parameters, no nominal scaling)."""

    X: np.ndarray  # (12,)
    X_dot: np.ndarray  # (12,)
    M_X: np.ndarray  # (12, 12) task-space inertia
    h_X: np.ndarray  # (12,) H_X X_dot
    J0: np.ndarray  # (12, n_f) J_X N
    Y: np.ndarray  # (n_f, 12) M_bar^-1 J_0^T
    N: np.ndarray  # (nv, n_f) basis of the welds' rates
    M_t: np.ndarray  # (nv, nv) robot + target
    M_X_inv: np.ndarray  # (12, 12)
    cos_half: np.ndarray  # (2,) of the base's and the target's turn from the reference


def task_space(outputs) -> TaskSpace:
    """:class:`TaskSpace` from the outputs of the generated ``task`` function.

    Parameters
    ----------
    outputs : sequence of arrays
        ``X, X_dot, J_X, dX, cos_half, M_t, h_t, N, a_p``.
    """
    X, X_dot, J_X, dX, cos_half, M_t, h_t, N, a_p = outputs
    M_bar = N.T @ M_t @ N
    J0 = J_X @ N
    Y = np.linalg.solve(M_bar, J0.T)
    M_X_inv = J0 @ Y
    M_X_inv = (M_X_inv + M_X_inv.T) / 2
    M_X = np.linalg.inv(M_X_inv)
    h_X = M_X @ (Y.T @ (N.T @ (h_t + M_t @ a_p)) - J_X @ a_p - dX)
    return TaskSpace(X.copy(), X_dot.copy(), M_X, h_X, J0, Y, N.copy(), M_t.copy(), M_X_inv, cos_half.copy())


def reference_rotations(model, q_capture) -> np.ndarray:
    """The generated ``task``'s ``ref`` (18): the base's and the target's capture attitudes,
    column-major.

    Parameters
    ----------
    model : SpatialModel
    q_capture : (nq,) array
    """
    from .robot3d import quat_matrix

    q_l = model.target_pose(q_capture)
    return np.r_[quat_matrix(q_capture[3:7]).ravel(order="F"), quat_matrix(q_l[3:7]).ravel(order="F")]


class SpatialController:
    """The sampled task-space controller of a spatial robot; ``step(t, y)`` as
    :class:`capture_ctrl.controller.Controller` (same kinds, same settings: gains of 6
    entries are spread to the 12 outputs when equal, ``Q`` to 24).

    Parameters
    ----------
    settings : ControllerSettings
    model : SpatialModel
        The controller's own model (nominal numbers; ``model_scale`` scales it except for
        ``computed-torque-exact``).
    reference : Reference
        ``X_d(t)`` in the task's coordinates (12).
    q_capture : (nq,) array
        The capture pose (the chart's centre, ``pd``'s frozen gains, the null-space posture).
    max_condition : float
        Largest condition number of ``M_X`` accepted.
    law : type, optional
        The :class:`~capture_ctrl.kinds.TaskSpaceLaw` whose terms it runs (default: that of
        ``settings.name``).
    """

    def __init__(self, settings: ControllerSettings, model, reference: Reference, q_capture,
                 max_condition: float = 1e8, law: type[TaskSpaceLaw] | None = None):  # fmt: skip
        c = settings
        law = law or law_of(c.name)
        if model.n_f < N_TASK_3D:
            raise ConfigError(
                f"controller {c.name}: the closed chain has {model.n_f} degrees of freedom, fewer than the 12 of the "
                f"task X = [base pose; target pose]; this robot ({model.structure.slug}) cannot be controlled this way"
            )
        self.name, self.settings, self.model, self.reference = c.name, c, model, reference
        self.dt, self.max_condition = c.period, max_condition
        self.use_rfnn, self.use_mu, self.scale, frozen = law.terms(c)
        self.K_p, self.K_v = fit("controller.K_p", c.K_p, N_TASK_3D), fit("controller.K_v", c.K_v, N_TASK_3D)
        self.redundant = model.n_f > N_TASK_3D
        self.E = np.r_[np.ones(6), fit("controller.E", c.E, model.nv - 6)]
        self.q_capture = np.asarray(q_capture, dtype=float)
        self.ref = reference_rotations(model, self.q_capture)
        self._task = model.fn("task")
        self.hinf: HinfDesign | None = None
        if self.use_rfnn or self.use_mu:
            self.hinf = design_hinf(self.K_p, self.K_v, fit("controller.Q", c.Q, 2 * N_TASK_3D),
                                    fit("controller.Gamma", c.Gamma, N_TASK_3D), c.omega)  # fmt: skip
        self.networks = [make_network(c, 6, model.library) for _ in SUBSYSTEMS] if self.use_rfnn else []
        self.pd_gain = None
        if frozen:
            self.pd_gain = self.scale * self.task_space(self.q_capture, np.zeros(model.nv)).M_X
        self._law = model.fn("control_law")
        self._frozen = np.zeros((N_TASK_3D, N_TASK_3D)) if self.pd_gain is None else self.pd_gain
        self._frozen = self._frozen.ravel(order="F").copy()
        self._settings = law_settings(
            self.K_p, self.K_v, self.scale, self.use_mu, self.E[6:], self.hinf.gain if self.hinf else None,
            self.hinf.BtP if self.hinf else None, K_null=(c.null_K_p, c.null_K_v) if self.redundant else None,
            frozen=self.pd_gain is not None,
        )  # fmt: skip
        self._e_null = np.zeros(model.nv)
        self.trace: list | None = None

    def task_space(self, q, v) -> TaskSpace:
        """Eq. 31 in 3D at ``(q, v)`` (the controller's model, unscaled).

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        return task_space(self._task.into(q, v, self.ref, self.model.c))

    def _check(self, t: float, ts: TaskSpace) -> None:
        if not ts.cos_half.min() > CHART_LIMIT:
            body = ("base", "target")[int(np.argmin(ts.cos_half))]
            angle = 2 * np.degrees(np.arccos(np.clip(ts.cos_half.min(), -1, 1)))
            raise SingularConfigurationError(
                f"t = {t:.4f} s: the {body} has turned {angle:.1f} degrees from its capture attitude, beyond the "
                f"task's chart (at most {2 * np.degrees(np.arccos(CHART_LIMIT)):.0f} degrees)"
            )
        ev = np.linalg.eigvalsh(ts.M_X_inv)
        cond = ev[-1] / ev[0] if ev[0] > 0 else np.inf
        if not cond <= self.max_condition:
            raise SingularConfigurationError(
                f"t = {t:.4f} s: the task-space inertia M_X has condition number {cond:.3g} > "
                f"simulation.max_condition = {self.max_condition:g}: the task is singular at this posture"
            )

    def step(self, t: float, y: Measurement) -> ControlOutput:
        """The input ``tau`` (nv: base force and torque in the base frame, then the joint
        torques) over the next sample period (eq. 34, 38, 40, 47: the generated
        ``control_law``).

        Parameters
        ----------
        t : float
            Sample time [s].
        y : Measurement
            The state ``(q, qd = v)`` and the measured output ``X``, ``X_dot`` (12 each).

        Returns
        -------
        ControlOutput

        Raises
        ------
        SingularConfigurationError
            The attitude left the task's chart, or ``M_X`` is ill-conditioned.
        """
        out = self._task.into(y.q, y.qd, self.ref, self.model.c)
        if not out[4].min() > CHART_LIMIT:
            self._check(t, task_space(out))
        X_d, X_d_dot, X_d_ddot = self.reference(t)
        e, e_dot = X_d - y.X, X_d_dot - y.X_dot
        err = np.concatenate([e, e_dot])  # Y = [e; e_dot] (eq. 36)
        terms = ControlTerms(rfnn=np.zeros(N_TASK_3D))
        mus = []
        for net, (_, sl) in zip(self.networks, SUBSYSTEMS):
            mu_ = net.memberships(np.concatenate([e[sl], e_dot[sl]]))
            terms.rfnn[sl] = net.output(mu_)  # W^T Phi per subsystem (eq. 22)
            mus.append(mu_)
        if self.networks and isinstance(self.networks[0], LowRankRFNN):
            terms.rfnn_bound = np.concatenate([net.bound for net in self.networks])
        self._e_null[6:] = y.q[7:] - self.q_capture[7:]
        self._e_null[6:] = np.arctan2(np.sin(self._e_null[6:]), np.cos(self._e_null[6:]))  # joint angles modulo 2 pi
        M_t, h_t, N, a_p, J_X, dX = (out[i].ravel(order="F") for i in (5, 6, 7, 8, 2, 3))  # column-major, no copy
        tau, u_model, u_mu, g, _, guard = self._law.into(M_t, h_t, N, a_p, J_X, dX, err, X_d_ddot, terms.rfnn,
                                                         self._e_null, y.qd, self._frozen, self._settings)  # fmt: skip
        if not guard[0] <= self.max_condition:  # an upper bound; the exact value only if needed (NaN fails too)
            self._check(t, task_space(out))
        terms.model, terms.mu = u_model.copy(), u_mu.copy()
        for net, mu_, (_, sl) in zip(self.networks, mus, SUBSYSTEMS):
            net.update(mu_, g[sl], self.dt)  # eq. 40
        if self.networks:
            terms.w_norm = float(np.sqrt(sum(net.weight_norm() ** 2 for net in self.networks)))
        if self.trace is not None:
            self.trace.append(np.concatenate([[t], y.q, y.qd, y.X, y.X_dot, tau]))
        return ControlOutput(tau=tau.copy(), terms=terms)


TaskSpaceLaw.implementations[3] = SpatialController
