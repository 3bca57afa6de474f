"""Executing a planned capture (issue 39): the approach on the plant, the contact, the impact.

:func:`execute` runs a :class:`~capture_ctrl.plan.CapturePlan`'s approach on the compiled
model's free-floating dynamics (eq. 1, ``M qdd + H qd = tau``, the base unactuated, the
scenario's friction and thruster bias acting): the planned torques held over their
intervals plus a joint-space tracking term ``K_p (q_ref - q) + K_d (qd_ref - qd)`` about
the approach that the *controller's* model predicts for those torques (so that with an
exact model and no disturbance the term is exactly zero), clipped to the plan's torque
bounds. Each plan interval is split into equal RK4 steps of at most ``simulation.dt``;
the tracking term is updated at each step and every step is a sample of the result.

The contact is the nearest approach over the plan (the smallest largest distance of a
gripping hand from its grip on the *true* target (``[capture]`` of the config, which a plan made from an
estimate does not know), refined inside its steps. Within ``plan.capture_radius`` the
grippers close: the arms' pose is put on the welds by the capture's inverse kinematics
from the base pose there (its change is ``meta["approach"]["snap_rad"]``), their rates
kept, and the impact (eq. 15) acts on whatever relative velocity is left. Farther, the
capture is missed (:class:`~capture_ctrl.errors.CaptureMissedError`).

:func:`capture_ctrl.simulate` (``plan=``) composes that with the run from the contact: one
result whose ``t`` is negative over the approach, 0 at the contact (:func:`approach_rows`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from .errors import CaptureMissedError, ConfigError, PlanError

__all__ = ["Approach", "approach_rows", "check_plan", "contact_config", "execute", "limits", "record"]

#: A contact pose this far (any joint, rad) from the one the capture's inverse kinematics
#: finds there is on another elbow branch: no gripper pulls an arm across.
BRANCH_GAP = 0.3


@dataclass(frozen=True)
class Approach:
    """The executed approach, from the plan's start to the contact.

    Attributes
    ----------
    t : (K + 1,) array
        Step ends [s] in the plan's clock (from the waiting capture's contact instant);
        the last is the contact.
    q, qd : (K + 1, n) arrays
        The robot's coordinates and rates there (``qd[-1]``: just before the impact).
    tau : (K, n) array
        The generalized forces held over each step (the base's three zero).
    target : (K + 1, 3) array
        The true target's pose ``[x_l, y_l, th_l]`` there.
    rates : (3,) array
        Its (constant) rates.
    miss : float
        The largest distance of a gripping hand from its grip at the contact [m].
    clipped : int
        Steps whose torque the plan's bounds clipped.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    target: np.ndarray
    rates: np.ndarray
    miss: float
    clipped: int

    @property
    def t_contact(self) -> float:
        """The contact instant [s] in the plan's clock."""
        return float(self.t[-1])


def check_plan(plan, robot) -> None:
    """Refuse a plan that is not of ``robot`` (its structure and joints).

    Parameters
    ----------
    plan : CapturePlan
    robot : Robot

    Raises
    ------
    ConfigError
        A spatial robot, or a plan of another structure or joints.
    """
    if getattr(robot, "dimension", 2) != 2:
        raise ConfigError(f"--plan: {robot.structure.slug} is a spatial robot; a spatial plan (capture-ctrl plan) is "
                          "not executed on the plant yet, only planar ones (issue 39)")  # fmt: skip
    if plan.meta.get("structure") != robot.structure.slug or list(plan.meta.get("joints", [])) != list(
        robot.joint_names
    ):
        raise ConfigError(f"--plan: the plan is for {plan.meta.get('structure')} (joints {plan.meta.get('joints')}), "
                          f"the config's robot is {robot.structure.slug}: plan again for this config")  # fmt: skip


class _FreeFloating:
    """``qdd = M^-1 (tau + tau_d - H qd)`` of the compiled model, and its RK4 step."""

    def __init__(self, model, d=None):
        self.model, self.d = model, d

    def qdd(self, q, qd, tau):
        m = self.model
        f = tau - m.H(q, qd) @ qd
        if self.d is not None:
            f = f + m.disturbance(qd, self.d)
        return np.linalg.solve(m.M(q), f)

    def step(self, q, qd, tau, h):
        k1q, k1v = qd, self.qdd(q, qd, tau)
        k2q, k2v = qd + h / 2 * k1v, self.qdd(q + h / 2 * k1q, qd + h / 2 * k1v, tau)
        k3q, k3v = qd + h / 2 * k2v, self.qdd(q + h / 2 * k2q, qd + h / 2 * k2v, tau)
        k4q, k4v = qd + h * k3v, self.qdd(q + h * k3q, qd + h * k3v, tau)
        return (q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q), qd + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))


def _grid(plan, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The steps' starts and sizes: each plan interval split into equal steps <= dt."""
    starts, sizes = [], []
    for k in range(len(plan.tau)):
        t0, t1 = float(plan.t[k]), float(plan.t[k + 1])
        m = max(1, math.ceil((t1 - t0) / dt - 1e-9))
        starts += list(t0 + (t1 - t0) * np.arange(m) / m)
        sizes += [(t1 - t0) / m] * m
    return np.array(starts), np.array(sizes)


def _miss(model, q, pose) -> float:
    """The largest distance of a gripping hand from its grip [m]."""
    e = np.asarray(model.weld(q, pose)).reshape(-1, 3)
    return float(np.hypot(e[:, 0], e[:, 1]).max())


def execute(plan, config, model=None) -> Approach:
    """Run ``plan``'s approach on ``config``'s plant up to the contact (see the module).

    Parameters
    ----------
    plan : CapturePlan
    config : Config
        The scenario: the true robot and target (``[capture]``), the disturbance, the
        controller's model (``config.controller_robot``), ``plan.track_kp``,
        ``track_kd`` and ``capture_radius``.
    model : PlanarModel, optional
        The compiled model (loaded if omitted).

    Returns
    -------
    Approach

    Raises
    ------
    ConfigError
        The plan is of another robot.
    CaptureMissedError
        No gripping hand configuration came within ``plan.capture_radius`` of the grips.
    """
    from .model import load_model

    check_plan(plan, config.robot)
    model = load_model(config.robot) if model is None else model.with_params(config.robot)
    s, n = config.plan, model.n
    ctrl = model if config.controller_robot == config.robot else model.with_params(config.controller_robot)
    plant = _FreeFloating(model, config.scenario.disturbance(n - 3))
    nominal = _FreeFloating(ctrl)
    cap = config.capture
    pose0, rates = cap.load_pose, cap.load_velocity
    bound = np.r_[np.zeros(3), plan.meta["torque_bounds"]]
    starts, sizes = _grid(plan, config.simulation.dt)
    q, qd = plan.q[0].astype(float), plan.v[0].astype(float)
    q_ref, qd_ref = q.copy(), qd.copy()
    t, Q, QD, TAU, dist = [starts[0]], [q], [qd], [], [_miss(model, q, pose0 + rates * starts[0])]
    clipped = 0
    for t0, h in zip(starts, sizes):
        u = plan.torque(t0 + 0.5 * h)  # the interval's, away from its ends
        tau = u.copy()
        tau[3:] += s.track_kp * (q_ref[3:] - q[3:]) + s.track_kd * (qd_ref[3:] - qd[3:])
        if np.any(np.abs(tau) > bound):
            clipped += 1
            tau = np.clip(tau, -bound, bound)
        q, qd = plant.step(q, qd, tau, h)
        q_ref, qd_ref = nominal.step(q_ref, qd_ref, u, h)
        t.append(t0 + h)
        Q.append(q)
        QD.append(qd)
        TAU.append(tau)
        dist.append(_miss(model, q, pose0 + rates * (t0 + h)))
    d = np.array(dist)
    k = int(np.argmin(d))  # the nearest approach: a soft one stays near its grips for a while
    if d[k] > s.capture_radius:
        j = k
        exc = CaptureMissedError(f"t = {t[j] - plan.t_c:.4f} s: the capture missed: the hands came {d[j]:.4g} m from "
                                 f"their grips at best (plan.capture_radius = {s.capture_radius:g} m)")  # fmt: skip
        t_arr = np.array(t)
        exc.approach = Approach(
            t=t_arr,
            q=np.array(Q),
            qd=np.array(QD),
            tau=np.array(TAU).reshape(-1, n),
            target=pose0 + np.outer(t_arr, rates),
            rates=rates,
            miss=float(d[j]),
            clipped=clipped,
        )
        raise exc
    # Refine within the steps either side of sample k: the partial step from its start.
    best = (float(d[k]), k, 0.0)
    for j in (k - 1, k):
        if 0 <= j < len(TAU):

            def gap(a, j=j):
                qa, _ = plant.step(Q[j], QD[j], TAU[j], a * sizes[j])
                return _miss(model, qa, pose0 + rates * (t[j] + a * sizes[j]))

            r = minimize_scalar(gap, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-10})
            if r.fun < best[0]:
                best = (float(r.fun), j, float(r.x))
    miss, j, a = best
    if a > 0.0:  # the contact inside step j: cut the approach there
        qc, qdc = plant.step(Q[j], QD[j], TAU[j], a * sizes[j])
        t, Q, QD, TAU = t[: j + 1] + [t[j] + a * sizes[j]], Q[: j + 1] + [qc], QD[: j + 1] + [qdc], TAU[: j + 1]
    else:
        t, Q, QD, TAU = t[: j + 1], Q[: j + 1], QD[: j + 1], TAU[:j]
    t_arr = np.array(t)
    return Approach(t=t_arr, q=np.array(Q), qd=np.array(QD), tau=np.array(TAU).reshape(-1, n),
                    target=pose0 + np.outer(t_arr, rates), rates=rates, miss=miss, clipped=clipped)  # fmt: skip


def contact_config(config, q, qd, pose):
    """``config`` with its capture moved to a contact at robot state ``(q, qd)`` and target
    pose ``pose``: the base pose there, the target's, the robot's rates as ``capture.q_dot``
    (the target's rates stay), so that :func:`capture_ctrl.simulate` goes on from that
    impact. Returns the config and the largest change of a joint angle that puts the arms
    on the welds there (the capture's inverse kinematics, ``capture.elbow``).

    Parameters
    ----------
    config : Config
    q, qd : (n,) arrays
        The robot's state just before the contact.
    pose : (3,) array
        The target's pose ``[x_l, y_l, th_l]`` there.

    Raises
    ------
    PlanError
        The inverse kinematics there ends on another elbow branch than ``q``.
    """
    from .capture import capture_pose

    out = config.with_changes({"capture": {"x0": q[0], "y0": q[1], "th0": q[2], "x_l": pose[0], "y_l": pose[1],
                                           "th_l": pose[2], "q_dot": [float(x) for x in qd]}})  # fmt: skip
    snap = float(np.abs(capture_pose(out.robot, out.capture).q - q).max())
    if snap > BRANCH_GAP:
        raise PlanError(f"the contact pose is {snap:.3g} rad from the capture pose of capture.elbow there (more than "
                        f"{BRANCH_GAP:g} rad): the plan ends on another elbow branch")  # fmt: skip
    return out, snap


def approach_rows(ap: Approach, model, X_d: np.ndarray, n_f: int, last: bool = False,
                  origin: float | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """The approach as result rows (its contact sample only if ``last``): the target free,
    so ``X`` holds its true pose, ``closure`` the grips' residual and ``invariants`` the
    robot's plus the target's.

    Parameters
    ----------
    ap : Approach
    model : PlanarModel
    X_d : (6,) array
        The desired output of the run after the contact.
    n_f : int
        The width of the control terms' arrays.
    last : bool
        Include the last sample (a missed capture: there is no contact sample after it).
    origin : float, optional
        The plan-clock time of ``t = 0`` (default: the contact; a missed capture: the
        planned one).
    """
    n, k = model.n, len(ap.t) if last else len(ap.tau)
    q, qd, tgt = ap.q[:k], ap.qd[:k], ap.target[:k]
    robot = model.robot
    m_l, I_l = robot.target_mass, robot.target_inertia
    v_l, w_l = ap.rates[:2], ap.rates[2]
    inv = np.array([model.open_invariants(q[i], qd[i], np.zeros(3)) for i in range(k)]).reshape(k, 4)
    inv += [0.5 * m_l * v_l @ v_l + 0.5 * I_l * w_l**2, m_l * v_l[0], m_l * v_l[1], I_l * w_l]
    inv[:, 3] += m_l * (tgt[:, 0] * v_l[1] - tgt[:, 1] * v_l[0])
    zeros = np.zeros((k, n_f))
    tau = np.vstack([ap.tau, np.zeros((1, n))])[:k]  # after the last step of a missed capture: none
    return {
        "t": ap.t[:k] - (ap.t_contact if origin is None else origin), "q": q, "qd": qd,
        "X": np.hstack([q[:, :3], tgt]), "X_dot": np.hstack([qd[:, :3], np.tile(ap.rates, (k, 1))]),
        "X_d": np.tile(X_d, (k, 1)), "tau": tau,
        "closure": np.array([np.linalg.norm(model.weld(q[i], tgt[i])) for i in range(k)]),
        "invariants": inv, "u_model": zeros, "u_rfnn": zeros, "u_mu": zeros, "w_norm": np.zeros(k),
        "rfnn_err_bound": zeros,
    }  # fmt: skip


def record(plan, config, ap: Approach, snap: float | None) -> dict:
    """``meta["approach"]``: the plan, the executed contact and how far it is from the plan's.

    Parameters
    ----------
    plan : CapturePlan
    config : Config
        The config as given (its ``[capture]`` is recorded).
    ap : Approach
    snap : float or None
        The arms' change onto the welds (None: missed).
    """
    return {
        "t_start": float(ap.t[0]), "t_contact": ap.t_contact, "t_c_planned": float(plan.t_c),
        "miss_m": ap.miss, "snap_rad": snap, "clipped_steps": ap.clipped, "steps": len(ap.tau),
        "planned_contact_gap": {"q": float(np.abs(ap.q[-1] - plan.q[-1]).max()),
                                "qd": float(np.abs(ap.qd[-1] - plan.v[-1]).max()),
                                "t": ap.t_contact - float(plan.t_c)},
        "capture_given": config.as_tables()["capture"],
        "plan": {k: plan.meta.get(k) for k in ("config", "settings")}, "planned_impact": plan.impact,
    }  # fmt: skip


def limits(config, model, arrays) -> list:
    """``meta["limits"]`` over the whole run, the approach too.

    Parameters
    ----------
    config : Config
    model : PlanarModel
    arrays : dict
        The result's arrays.
    """
    from .limits import crossed

    return crossed(config.robot.joint_limits(), model.joint_names, arrays["t"], arrays["q"][:, 3:],
                   arrays["qd"][:, 3:], arrays["tau"][:, 3:])  # fmt: skip
