"""Planning the capture (issue 39): when and how to grip the target so that the impact is soft.

In the paper the robot waits at rest in the capture pose and the target runs into its
hands: the plastic impact (eq. 15) takes 26 % of the target's energy and the whole impulse
lands on the hands. :func:`plan_capture` instead starts ``plan.horizon`` seconds before
that contact instant, the robot at rest in the same pose and the target on its predicted
free motion (:mod:`capture_ctrl.predict`), and solves an optimal control problem for the
joint torques and the capture time ``t_c``: at ``t_c`` each hand is at its grip on the
target, and the hands' velocity relative to the grips, the base's attitude deviation and
rate over the approach and over ``plan.t_free`` of the captured chain's free motion after
the impact, its rate just after the impact and the torque effort are small, as the weights
of ``[plan]`` trade them. The base is unactuated and drifts as momentum
conservation makes it (the robot's free-floating dynamics, :mod:`capture_ctrl_codegen.planning`).

Discretisation: Radau collocation (``plan.degree`` points in each of ``plan.intervals``
intervals, the torque held over an interval), solved by IPOPT through CasADi's ``Opti``.
The collocation is of order ``2 degree - 1`` at the intervals' ends: the plan's contact
state agrees with an independent integration of its torques (SciPy's DOP853 on the SymPy
derivation, tests/test_plan.py) to about 1e-10.

A spatial robot's problem is the same on its generated tree (:class:`_Spatial`): the base
quaternion among the coordinates, the target's attitude and body rates collocated beside
the robot from their predicted state at the plan's start (Euler's equations), its grip
frames matched in position and orientation. IPOPT there runs on the expanded graph with an
adaptive barrier and stops at its acceptable level (:attr:`_Spatial.options`).

:mod:`capture_ctrl.approach` executes a planar plan on the plant (``simulate --plan``); a
spatial plan is not executed yet. Collisions of the target with the arms before ``t_c``
are not modelled.
"""

from __future__ import annotations

import dataclasses
import json
import time
import zipfile
from pathlib import Path

import numpy as np

from .errors import ConfigError, Interrupted, PlanError

__all__ = ["CapturePlan", "plan_capture"]

#: Arrays of a plan's file, and the fields in its JSON ``meta``.
ARRAYS = ("t", "q", "v", "tau", "grip_distance", "grip_speed")
HEAD = ("t_c", "target", "impact", "waiting", "objective", "solver", "meta")


@dataclasses.dataclass(frozen=True)
class CapturePlan:
    """A planned capture: the approach, the capture time and what the impact will do.

    Attributes
    ----------
    t : (N + 1,) array
        The collocation intervals' ends [s], from the waiting capture's contact instant
        (the plan starts at ``-plan.horizon``, ends at ``t_c``).
    q, v : (N + 1, nq), (N + 1, nv) arrays
        The robot's coordinates and rates there.
    tau : (N, nv) array
        The generalized forces held over each interval (the base's are zero).
    grip_distance, grip_speed : (N + 1, g) arrays
        Each gripping hand's distance [m] to its grip on the predicted target and its speed
        relative to it [m/s] there (0 at ``t_c``, the latter by the soft term's weight).
    t_c : float
        The capture time [s].
    target : dict
        The target at ``t_c``: planar, ``pose`` ``[x_l, y_l, th_l]`` and ``rates`` (world);
        spatial, ``position`` (world), ``quaternion`` (x, y, z, w) and ``twist`` (its frame,
        ``[linear; angular]``).
    impact, waiting : dict
        At the planned and at the waiting capture: ``impulse`` on the target (planar
        ``[N s, N s, N m s]``, world; spatial its momentum change in its twist's coordinates),
        ``hand_impulses`` (per gripping arm, the same units; spatial ``[force; moment]``,
        world), ``energy_before``/``energy_lost`` [J], ``base_rate_after`` [rad/s] (spatial:
        the norm of the base's angular velocity).
    objective : dict
        Each term of the objective, unweighted, and the weighted total.
    solver : dict
        IPOPT's ``status``, ``iterations`` and ``time_s``.
    meta : dict
        The settings, the config's name, the robot's structure and joint names.

    Examples
    --------
    >>> plan = CapturePlan.load("plan.npz")  # written by capture-ctrl plan  # doctest: +SKIP
    >>> print(plan.summary())                        # doctest: +SKIP
    >>> plan.torque(plan.t_c - 0.1)                  # doctest: +SKIP
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    grip_distance: np.ndarray
    grip_speed: np.ndarray
    t_c: float
    target: dict
    impact: dict
    waiting: dict
    objective: dict
    solver: dict
    meta: dict

    def torque(self, t: float) -> np.ndarray:
        """The planned generalized forces held at time ``t`` (zero outside the plan).

        Parameters
        ----------
        t : float
            [s], from the waiting capture's contact instant.
        """
        k = int(np.searchsorted(self.t, t, side="right")) - 1
        return self.tau[k].copy() if 0 <= k < len(self.tau) else np.zeros(self.q.shape[1])

    @property
    def dimension(self) -> int:
        """2 (planar) or 3 (a spatial robot's plan)."""
        return 3 if "quaternion" in self.target else 2

    def base_deviation(self) -> float:
        """The base attitude's largest deviation from its start over the approach [rad]
        (at the intervals' ends; in 3D the angle of the turn)."""
        if self.dimension == 2:
            return float(np.abs(self.q[:, 2] - self.q[0, 2]).max())
        from .results import quaternion_angle

        return max(quaternion_angle(self.q[0, 3:7], q[3:7] / np.linalg.norm(q[3:7])) for q in self.q)

    def summary(self) -> str:
        """A few lines: the solver, the capture time, the impact planned against waiting."""
        a, w, sv = self.impact, self.waiting, self.solver

        def norm(x) -> float:
            return float(np.linalg.norm(x))

        return "\n".join([
            f"solver      IPOPT {sv['status']}, {sv['iterations']} iterations, {sv['time_s']:.2f} s",
            f"capture     t_c = {self.t_c:.4g} s (waiting capture: 0 s), plan from {self.t[0]:.4g} s",
            f"impulse     {norm(a['impulse']):.4g} N s, N m s on the target (waiting: {norm(w['impulse']):.4g}), "
            f"{norm(a['impulse']) / norm(w['impulse']):.1%}",
            f"energy lost {a['energy_lost']:.4g} J of {a['energy_before']:.4g} J (waiting: {w['energy_lost']:.4g} J of "
            f"{w['energy_before']:.4g} J), {a['energy_lost'] / w['energy_lost']:.1%}",
            f"base        largest attitude deviation over the approach {self.base_deviation():.3g} rad, spin just "
            f"after the impact {a['base_rate_after']:.3g} rad/s (waiting: {w['base_rate_after']:.3g} rad/s)",
        ])  # fmt: skip

    @classmethod
    def at_rest(cls, config, window: float = 1.0) -> CapturePlan:
        """The paper's capture as a plan: at rest in ``config``'s capture pose, no torque,
        from ``-window`` to ``window`` seconds about its contact instant. Executed against
        a target off its estimate (``simulate --plan``), the hands grip it at its nearest
        approach, or miss it, by the rule a planned approach obeys: the fair baseline of a
        sweep under uncertainty.

        Parameters
        ----------
        config : Config
            The estimate: its robot and ``[capture]``.
        window : float
            [s], > 0.
        """
        from .capture import capture_pose

        if not window > 0:
            raise ConfigError(f"waiting plan: window = {window!r} s must be > 0")
        robot = config.robot
        q = capture_pose(robot, config.capture).q
        g = sum(a.grip is not None for a in robot.arms)
        rates = config.capture.load_velocity
        return cls(t=np.array([-window, window]), q=np.tile(q, (2, 1)), v=np.zeros((2, q.size)),
                   tau=np.zeros((1, q.size)), grip_distance=np.full((2, g), np.nan),
                   grip_speed=np.full((2, g), np.nan), t_c=0.0,
                   target={"pose": config.capture.load_pose.tolist(), "rates": rates.tolist()}, impact={}, waiting={},
                   objective={}, solver={"status": "waiting", "iterations": 0, "time_s": 0.0},
                   meta={"config": config.name, "structure": robot.structure.slug, "joints": list(robot.joint_names),
                         "settings": None, "torque_bounds": _effort_bounds(robot, config.plan.max_torque).tolist(),
                         "waiting": True})  # fmt: skip

    def contact_config(self, config):
        """``config`` with its capture at the planned contact: the base's pose and the
        robot's rates at ``t_c`` (``capture.q_dot``), the target's pose there, so that
        :func:`capture_ctrl.simulate` goes on from the planned impact (the free interval,
        then the controller) as from the waiting one.

        Parameters
        ----------
        config : Config
            The config the plan was made for.

        Raises
        ------
        PlanError
            The capture pose of those poses (closed-form inverse kinematics, ``capture.elbow``)
            is not the plan's: another elbow branch.
        """
        from .approach import contact_config

        out, snap = contact_config(config, self.q[-1], self.v[-1], self.target["pose"])
        if snap > 1e-6:
            raise PlanError(f"the plan's contact pose is {snap:.3g} rad from the capture pose of capture.elbow at "
                            "those poses: the plan ends on another elbow branch")  # fmt: skip
        return out

    def save(self, path: str | Path) -> None:
        """Write the plan as ``.npz`` (atomically): the arrays and a JSON ``meta``.

        Parameters
        ----------
        path : path
        """
        from capture_ctrl_core.fsutil import atomic_path

        head = {k: getattr(self, k) for k in HEAD}
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **{k: getattr(self, k) for k in ARRAYS}, meta=np.array(json.dumps(head)))

    @classmethod
    def load(cls, path: str | Path) -> CapturePlan:
        """A plan written by :meth:`save`.

        Parameters
        ----------
        path : path

        Raises
        ------
        ConfigError
            Not a plan file (missing arrays, unreadable, shapes that disagree).
        """
        try:
            with np.load(path, allow_pickle=False) as f:
                data = {k: f[k] for k in (*ARRAYS, "meta")}
            head = json.loads(str(data.pop("meta")))
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            why = f"{type(exc).__name__}: {exc}"
            raise ConfigError(f"{path}: not a capture plan of `capture-ctrl plan` ({why})") from None
        missing = sorted(set(HEAD) - set(head))
        if missing:
            raise ConfigError(f"{path}: a capture plan without {', '.join(missing)} (written by another version of "
                              "capture_ctrl): plan again with `capture-ctrl plan`")  # fmt: skip
        nodes = (len(data["t"]),)
        nq = data["q"].shape[-1] if data["q"].ndim == 2 else -1
        nv = data["v"].shape[-1] if data["v"].ndim == 2 else -2
        if (
            data["q"].shape[:1] != nodes
            or data["v"].shape[:1] != nodes
            or nq - nv not in (0, 1)  # planar; spatial (the base quaternion's 4 for its 3 rates)
            or data["tau"].shape != (len(data["t"]) - 1, nv)
            or data["grip_distance"].shape[:1] != nodes
            or data["grip_speed"].shape != data["grip_distance"].shape
        ):
            raise ConfigError(f"{path}: a capture plan's arrays disagree in shape (t {data['t'].shape}, q "
                              f"{data['q'].shape}, v {data['v'].shape}, tau {data['tau'].shape})")  # fmt: skip
        return cls(**data, **{k: head[k] for k in HEAD})


def _effort_bounds(robot, default: float) -> np.ndarray:
    """Each joint's torque bound: its effort limit, or ``plan.max_torque``."""
    limits = robot.joint_limits()
    return np.array([limits.get(j, {}).get("effort", default) for j in robot.joint_names])


def _collocation(degree: int) -> tuple[np.ndarray, np.ndarray]:
    """Radau collocation on [0, 1]: ``C[r, j]`` the derivative at point j of the Lagrange
    basis polynomial r (point 0 the interval's start), ``B[j]`` the quadrature weights."""
    import casadi as ca

    tau = np.array([0.0, *ca.collocation_points(degree, "radau")])
    C, B = np.zeros((degree + 1, degree + 1)), np.zeros(degree + 1)
    for j in range(degree + 1):
        basis = np.poly1d([1.0])
        for r in range(degree + 1):
            if r != j:
                basis *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        C[j] = np.polyder(basis)(tau)
        B[j] = np.polyint(basis)(1.0)
    return C, B


class _Planar:
    """The planar side of the problem: ``x = [q; v]`` (n each), the target moving uniformly
    (its pose at ``t_c`` closed form), angles for the base's attitude."""

    nb = 3  # base coordinates and rates
    options: dict = {}  # IPOPT's defaults

    def __init__(self, config, ff):
        from .capture import capture_pose

        cap, robot = config.capture, config.robot
        self.ff = ff
        self.q_start = capture_pose(robot, cap).q
        self.nq = self.nv = self.q_start.size
        self.pose0, self.rates = cap.load_pose, cap.load_velocity  # from the waiting capture's contact instant
        self.M_l = np.diag([robot.target_mass, robot.target_mass, robot.target_inertia])

    def f(self, x, u):
        import casadi as ca

        n = self.nq
        return ca.vertcat(x[n:], self.ff.accel(x[:n], x[n:], u))

    def f_captured(self, x):
        import casadi as ca

        n = self.nq
        return ca.vertcat(x[n:], self.ff.accel_captured(x[:n], x[n:]))

    def base(self, x) -> dict:
        """The objective's integrands: the base's attitude from its start, its spin."""
        return {"attitude": (x[2] - self.q_start[2]) ** 2, "rate": x[self.nq + 2] ** 2}

    def target(self, opti, t_c, h, N, radau, guess) -> dict:
        import casadi as ca

        return {"pose": ca.DM(self.pose0) + ca.DM(self.rates) * t_c, "rates": ca.DM(self.rates)}

    def grip_error(self, q, tgt):
        return self.ff.grip_error(q, tgt["pose"])

    def grip_rate(self, q, v, tgt):
        return self.ff.grip_rate(q, v, tgt["pose"], tgt["rates"])

    def impact(self, q, v, tgt):
        return self.ff.impact(q, v, tgt["rates"])[0]

    def spin(self, v):
        return v[2] ** 2

    def impact_state(self, q, v) -> np.ndarray:
        """``[q; v_post]`` after the impact at ``(q, v)`` (a guess for the free interval)."""
        return np.r_[q, np.asarray(self.ff.impact(q, v, self.rates)[0]).ravel()]

    def waiting(self) -> dict:
        """The target at the waiting capture's contact."""
        return self.target_at(0.0)

    def target_at(self, t: float, state=None) -> dict:
        """The target at ``t`` (from the waiting capture's contact instant)."""
        return {"pose": self.pose0 + self.rates * t, "rates": self.rates}

    def grips(self, q, v, tgt) -> tuple[np.ndarray, np.ndarray]:
        """Each gripping hand's distance to its grip and its speed relative to it."""
        e = np.asarray(self.ff.grip_error(q, tgt["pose"])).reshape(-1, 3)
        e_dot = np.asarray(self.ff.grip_rate(q, v, tgt["pose"], tgt["rates"])).reshape(-1, 3)
        return np.hypot(e[:, 0], e[:, 1]), np.hypot(e_dot[:, 0], e_dot[:, 1])

    def impact_summary(self, q: np.ndarray, v: np.ndarray, tgt) -> dict:
        """What the plastic impact at ``(q, v)`` does (eq. 15)."""
        rates = tgt["rates"]
        v_post, rates_post = (np.asarray(x).ravel() for x in self.ff.impact(q, v, rates))
        return _summary(self.ff, q, v, v_post, self.M_l, rates, rates_post, 3, float(abs(v_post[2])))

    def record(self, tgt) -> dict:
        """The target at the capture, for :attr:`CapturePlan.target`."""
        return {"pose": np.asarray(tgt["pose"], float).ravel().tolist(), "rates": self.rates.tolist()}


class _Spatial:
    """The spatial side: ``x = [q (nq, the base quaternion in it); v (nv)]``, the target's
    attitude and body rates collocated beside the robot (Euler's equations) from its predicted
    state at the plan's start, its mass centre moving uniformly; the base's attitude as the
    turn ``2 eps`` from its start."""

    nb = 6

    #: IPOPT in 3D: the expanded graph (its exact Hessian is 30x cheaper to evaluate), the
    #: adaptive barrier, and a stop once the objective no longer moves (measured on
    #: spatial-dual: at 1e-9 IPOPT crawls at a barrier of 1e-4 for hundreds of iterations).
    options = {"expand": True, "ipopt": {"mu_strategy": "adaptive", "acceptable_tol": 1e-2, "acceptable_iter": 10,
                                         "acceptable_obj_change_tol": 1e-4, "acceptable_dual_inf_tol": 1e2,
                                         "acceptable_compl_inf_tol": 1.0}}  # fmt: skip

    def __init__(self, config, ff, horizon: float):
        from typing import cast

        from .model import load_model
        from .predict import predict_target
        from .spatial import SpatialModel, capture_state

        self.ff, self.nq, self.nv = ff, ff.nq, ff.nv
        model = cast(SpatialModel, load_model(config.robot))  # load_model dispatches on the dimension
        self.q_start = capture_state(model, config.capture)
        m = predict_target(config, [-horizon, 0.0])
        self.horizon, self.mass, self.J = horizon, m.mass, np.asarray(m.inertia)
        self.p0, self.vel = m.position[0], m.velocity[0]
        self.z0, self.z_contact = np.r_[m.attitude[0], m.omega[0]], np.r_[m.attitude[1], m.omega[1]]
        self.quat0 = self.q_start[3:7]
        self.twist_waiting = np.asarray(config.capture.target_twist, float)

    def f(self, x, u):
        import casadi as ca

        n = self.nq
        return ca.vertcat(self.ff.q_dot(x[:n], x[n:]), self.ff.accel(x[:n], x[n:], u))

    def f_captured(self, x):
        import casadi as ca

        n = self.nq
        return ca.vertcat(self.ff.q_dot(x[:n], x[n:]), self.ff.accel_captured(x[:n], x[n:]))

    def base(self, x) -> dict:
        import casadi as ca

        return {"attitude": ca.sumsqr(self.ff.attitude(x[: self.nq], self.quat0)),
                "rate": ca.sumsqr(x[self.nq + 3 : self.nq + 6])}  # fmt: skip

    def _euler(self, z):
        """The torque-free target: its quaternion's rate, Euler's equations."""
        import casadi as ca

        J, w = ca.DM(self.J), z[4:]
        return ca.vertcat(self.ff.quat_rate(z[:4], w), ca.DM(np.linalg.inv(self.J)) @ (-ca.cross(w, J @ w)))

    def target(self, opti, t_c, h, N, radau, guess) -> dict:
        import casadi as ca

        Z = opti.variable(7, N + 1)
        opti.subject_to(Z[:, 0] == self.z0)
        g = np.tile(self.z0, (N + 1, 1)) if guess is None else np.array(guess.meta["target_states"])
        opti.set_initial(Z, g.T)
        for k in range(N):
            opti.subject_to(Z[:, k + 1] == radau(Z[:, k], h, self._euler, g[k + 1]))
        quat, w = Z[:4, N], Z[4:, N]
        R = self.ff.rotation(quat)
        return {"p": ca.DM(self.p0) + ca.DM(self.vel) * (t_c + self.horizon), "quat": quat, "w_world": R @ w,
                "twist": ca.vertcat(R.T @ ca.DM(self.vel), w), "Z": Z}  # fmt: skip

    def grip_error(self, q, tgt):
        return self.ff.grip_error(q, tgt["p"], tgt["quat"])

    def grip_rate(self, q, v, tgt):
        import casadi as ca

        return self.ff.grip_rate(q, v, tgt["p"], tgt["quat"], ca.DM(self.vel), tgt["w_world"])

    def impact(self, q, v, tgt):
        return self.ff.impact(q, v, tgt["twist"])[0]

    def spin(self, v):
        import casadi as ca

        return ca.sumsqr(v[3:6])

    def impact_state(self, q, v) -> np.ndarray:
        """``[q; v_post]`` after the waiting impact at ``(q, v)`` (a guess for the free interval)."""
        return np.r_[q, np.asarray(self.ff.impact(q, v, self.twist_waiting)[0]).ravel()]

    def waiting(self) -> dict:
        """The target at the waiting capture's contact (``[capture]``)."""
        return {**self.target_at(0.0, self.z_contact), "twist": self.twist_waiting}

    def target_at(self, t: float, state) -> dict:
        """The target at node time ``t``: its attitude and body rates ``state`` (7,)."""
        from .predict import _quat_matrix

        R = _quat_matrix(state[:4])
        return {"p": self.p0 + self.vel * (t + self.horizon), "quat": state[:4], "w_world": R @ state[4:],
                "twist": np.r_[R.T @ self.vel, state[4:]]}  # fmt: skip

    def grips(self, q, v, tgt) -> tuple[np.ndarray, np.ndarray]:
        e = np.asarray(self.ff.grip_error(q, tgt["p"], tgt["quat"])).reshape(-1, 6)
        e_dot = np.asarray(self.ff.grip_rate(q, v, tgt["p"], tgt["quat"], self.vel, tgt["w_world"])).reshape(-1, 6)
        return np.linalg.norm(e[:, :3], axis=1), np.linalg.norm(e_dot[:, :3], axis=1)

    def impact_summary(self, q: np.ndarray, v: np.ndarray, tgt) -> dict:
        """Eq. 15 in 3D at ``(q, v)``; the target's twists in its frame, its mass centre at
        the frame's origin (as :func:`capture_ctrl.predict.predict_target` has it)."""
        tw = np.asarray(tgt["twist"], float).ravel()
        v_post, tw_post = (np.asarray(x).ravel() for x in self.ff.impact(q, v, tw))
        M_l = np.block([[self.mass * np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), self.J]])
        return _summary(self.ff, q, v, v_post, M_l, tw, tw_post, 6, float(np.linalg.norm(v_post[3:6])))

    def record(self, tgt) -> dict:
        return {"position": np.asarray(tgt["p"], float).ravel().tolist(),
                "quaternion": np.asarray(tgt["quat"], float).ravel().tolist(),
                "twist": np.asarray(tgt["twist"], float).ravel().tolist()}  # fmt: skip


def _summary(ff, q, v, v_post, M_l, tw, tw_post, k: int, spin: float) -> dict:
    """The impact's record: the impulse on the target (its momentum change, in the target's
    twist coordinates), the hands' (``M dv = J^T lambda``: the base takes no other impulse),
    the energy before and lost, the base's spin after."""
    M, J = np.asarray(ff.inertia(q)), np.asarray(ff.hands(q))
    hand = np.linalg.lstsq(J.T, M @ (v_post - v), rcond=None)[0]

    def energy(v_r, v_l):
        return 0.5 * float(v_r @ M @ v_r + v_l @ M_l @ v_l)

    before = energy(v, tw)
    return {
        "impulse": (M_l @ (tw_post - tw)).tolist(),
        "hand_impulses": (-hand).reshape(-1, k).tolist(),
        "energy_before": before,
        "energy_lost": before - energy(v_post, tw_post),
        "base_rate_after": spin,
    }


def plan_capture(config, settings=None) -> CapturePlan:
    """Plan the capture of ``config``'s target (see the module's description).

    Parameters
    ----------
    config : Config or SpatialConfig
        A scenario: its robot, ``[capture]`` (the waiting capture: the robot's pose, the
        target's pose and velocities at contact) and ``[plan]``.
    settings : PlanSettings, optional
        Instead of ``config.plan``.

    Returns
    -------
    CapturePlan

    Raises
    ------
    PlanError
        IPOPT found no plan: its status, iterations and the bounds active at its last iterate.

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> plan = cc.plan_capture(cc.Config.preset("corrected"))    # doctest: +SKIP
    >>> plan.impact["energy_lost"] < 0.1 * plan.waiting["energy_lost"]   # doctest: +SKIP
    True
    """
    from capture_ctrl_codegen import free_floating

    s = config.plan if settings is None else settings
    robot = config.robot
    st = robot.structure
    ff = free_floating(st, robot.vector(st.param_names()))
    side = _Spatial(config, ff, s.horizon) if st.spatial else _Planar(config, ff)
    bound = _effort_bounds(robot, s.max_torque)
    guess = None
    if s.t_free > 0.0:  # the captured chain's interval makes a hard start: from the plan without it
        guess = _plan(config, dataclasses.replace(s, t_free=0.0), side, bound, None)
    return _plan(config, s, side, bound, guess)


def _plan(config, s, side, bound, guess: CapturePlan | None) -> CapturePlan:
    """The collocation problem of :func:`plan_capture` on ``side`` (:class:`_Planar` or
    :class:`_Spatial`), solved from ``guess`` (or rest)."""
    import casadi as ca

    robot, st = config.robot, config.robot.structure
    nq, nv, nb, N = side.nq, side.nv, side.nb, s.intervals
    C, B = _collocation(s.degree)
    g_q = np.tile(side.q_start, (N + 1, 1)) if guess is None else guess.q
    g_v = np.zeros((N + 1, nv)) if guess is None else guess.v

    opti = ca.Opti()
    Q, V, U = opti.variable(nq, N + 1), opti.variable(nv, N + 1), opti.variable(nv - nb, N)
    t_c = opti.variable()
    h = (t_c + s.horizon) / N
    opti.subject_to([Q[:, 0] == side.q_start, V[:, 0] == 0])
    terms = {"attitude": 0, "rate": 0, "effort": 0}

    def radau(x0, step, f, g, integrands=lambda x: {}):
        return _radau(opti, C, B, x0, step, f, g, integrands, terms)

    for k in range(N):
        end = radau(ca.vertcat(Q[:, k], V[:, k]), h, lambda x, u=U[:, k]: side.f(x, u), np.r_[g_q[k + 1], g_v[k + 1]],
                    side.base)  # fmt: skip
        terms["effort"] += h * ca.sumsqr(U[:, k])
        opti.subject_to([Q[:, k + 1] == end[:nq], V[:, k + 1] == end[nq:]])
    tgt = side.target(opti, t_c, h, N, radau, guess)
    opti.subject_to(side.grip_error(Q[:, N], tgt) == 0)
    v_post = side.impact(Q[:, N], V[:, N], tgt)
    if s.t_free > 0.0:  # the captured chain's free interval: where the base pays for a soft grip
        after = side.impact_state(g_q[-1], g_v[-1])
        state = ca.vertcat(Q[:, N], v_post)
        for _ in range(s.intervals_free):
            state = radau(state, s.t_free / s.intervals_free, side.f_captured, after, side.base)
    terms["soft"] = ca.sumsqr(side.grip_rate(Q[:, N], V[:, N], tgt))
    terms["after"] = side.spin(v_post)
    weights = {"attitude": s.w_attitude, "rate": s.w_rate, "effort": s.w_effort, "soft": s.w_soft,
               "after": s.w_after}  # fmt: skip
    total = sum(weights[k] * terms[k] for k in weights)
    opti.minimize(total)
    opti.subject_to(opti.bounded(s.t_c_min, t_c, s.t_c_max))
    for i in range(nv - nb):
        opti.subject_to(opti.bounded(-bound[i], U[i, :], bound[i]))
    _joint_bounds(opti, robot, Q[nq - (nv - nb) :, :], V[nb:, :], s.max_rate)
    opti.set_initial(Q, g_q.T)
    opti.set_initial(V, g_v.T)
    if guess is not None:
        opti.set_initial(U, guess.tau[:, nb:].T)
    opti.set_initial(t_c, min(max(0.0, s.t_c_min), s.t_c_max) if guess is None else guess.t_c)
    extra = dict(side.options)
    opti.solver("ipopt", {"print_time": False, **{k: v for k, v in extra.items() if k != "ipopt"}},
                {"print_level": 0, "sb": "yes", "tol": s.tolerance, "max_iter": s.max_iter,
                 **extra.get("ipopt", {})})  # fmt: skip
    start = time.perf_counter()
    try:
        sol = _solve(opti)
    except RuntimeError:
        stats = opti.stats()
        raise PlanError(f"plan: IPOPT found no plan ({stats.get('return_status')} after {stats.get('iter_count')} "
                        f"iterations){_active(opti, t_c, U, bound, s, robot.joint_names)}") from None  # fmt: skip
    elapsed = time.perf_counter() - start
    stats = sol.stats()
    if guess is not None:  # both stages
        elapsed += guess.solver["time_s"]
        stats = {**stats, "iter_count": stats["iter_count"] + guess.solver["iterations"]}
    q = np.asarray(sol.value(Q)).reshape(nq, N + 1).T
    v = np.asarray(sol.value(V)).reshape(nv, N + 1).T
    tc = float(sol.value(t_c))
    tau = np.hstack([np.zeros((N, nb)), np.atleast_2d(sol.value(U)).reshape(nv - nb, N).T])
    t = np.linspace(-s.horizon, tc, N + 1)
    states = np.asarray(sol.value(tgt["Z"])).reshape(7, N + 1).T if "Z" in tgt else [None] * (N + 1)
    at = [side.target_at(t[k], states[k]) for k in range(N + 1)]
    grips = [side.grips(q[k], v[k], at[k]) for k in range(N + 1)]
    summary = {k: float(sol.value(terms[k])) for k in weights}
    summary["total"] = float(sol.value(total))
    meta = {"config": config.name, "structure": st.slug, "joints": list(robot.joint_names),
            "settings": dataclasses.asdict(s), "torque_bounds": bound.tolist()}  # fmt: skip
    if "Z" in tgt:  # the target's collocated attitude and body rates at the nodes (a warm start)
        meta["target_states"] = np.asarray(states).tolist()
    return CapturePlan(
        t=t, q=q, v=v, tau=tau, grip_distance=np.array([g[0] for g in grips]),
        grip_speed=np.array([g[1] for g in grips]), t_c=tc, target=side.record(at[-1]),
        impact=side.impact_summary(q[-1], v[-1], at[-1]),
        waiting=side.impact_summary(side.q_start, np.zeros(nv), side.waiting()), objective=summary,
        solver={"status": stats["return_status"], "iterations": int(stats["iter_count"]), "time_s": elapsed},
        meta=meta,
    )  # fmt: skip


def _radau(opti, C, B, x0, h, f, guess, integrands, terms: dict):
    """One Radau interval of ``x_dot = f(x)`` from ``x0`` over ``h``: its collocation states
    (guessed at ``guess``) and their defects; the quadrature of ``integrands(x)`` (a dict of
    the objective's terms) added to ``terms``. Returns the interval's end."""
    import casadi as ca

    n, d = x0.shape[0], C.shape[0] - 1
    Xc = opti.variable(n, d)
    opti.set_initial(Xc, np.tile(np.asarray(guess, dtype=float)[:, None], (1, d)))
    Xk = ca.horzcat(x0, Xc)
    for j in range(1, d + 1):
        opti.subject_to(Xk @ C[:, j] == h * f(Xk[:, j]))
        for key, value in integrands(Xk[:, j]).items():
            terms[key] += B[j] * h * value
    return Xc[:, -1]


def _solve(opti):
    """``opti.solve()``; a SIGINT or SIGTERM during it is raised as :class:`Interrupted`
    after IPOPT returns (CasADi turns the exception of a signal handler into a failed solve)."""
    import signal

    caught: list[int] = []

    def note(signum, _frame):
        caught.append(signum)
        raise Interrupted(signum)

    try:
        previous = {sig: signal.signal(sig, note) for sig in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread: no handlers to wrap
        return opti.solve()
    try:
        return opti.solve()
    except RuntimeError:
        if caught:
            raise Interrupted(caught[0]) from None
        raise
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _joint_bounds(opti, robot, Q, V, max_rate: float) -> None:
    """The description's position and velocity limits (or ``max_rate``, if > 0) at the
    intervals' ends (``Q``, ``V`` the joints' rows)."""
    limits = robot.joint_limits()
    for i, name in enumerate(robot.joint_names):
        lim = limits.get(name, {})
        if "lower" in lim:
            opti.subject_to(Q[i, :] >= lim["lower"])
        if "upper" in lim:
            opti.subject_to(Q[i, :] <= lim["upper"])
        rate = lim.get("velocity", max_rate)
        if rate > 0:
            opti.subject_to(opti.bounded(-rate, V[i, :], rate))


def _active(opti, t_c, U, bound: np.ndarray, s, joints) -> str:
    """The bounds active at IPOPT's last iterate, for the message."""
    try:
        tc, u = float(opti.debug.value(t_c)), np.atleast_2d(opti.debug.value(U))
    except RuntimeError:  # pragma: no cover - no iterate to read
        return ""
    out = []
    for name, value in (("plan.t_c_min", s.t_c_min), ("plan.t_c_max", s.t_c_max)):
        if abs(tc - value) <= 1e-6 * max(1.0, abs(value)):
            out.append(f"{name} = {value:g} s")
    at = [i for i in range(len(bound)) if np.any(np.abs(u[i]) >= bound[i] * (1 - 1e-6))]
    if at:
        out.append(f"the torque bound of {', '.join(joints[i] for i in at)} ({bound[at[0]]:g} N m, plan.max_torque "
                   "or the effort limits)")  # fmt: skip
    return f"; active at its last iterate: {'; '.join(out)}" if out else "; no bound active at its last iterate"
