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

:mod:`capture_ctrl.approach` executes a plan on the plant (``simulate --plan``). Not yet
(issue 39 continues): spatial robots and the sweep under uncertainty. Collisions of the
target with the arms before ``t_c`` are not modelled.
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
    q, v : (N + 1, n) arrays
        The robot's coordinates and rates there.
    tau : (N, n) array
        The generalized forces held over each interval (the base's three are zero).
    grip_distance, grip_speed : (N + 1, g) arrays
        Each gripping hand's distance [m] to its grip on the predicted target and its speed
        relative to it [m/s] there (0 at ``t_c``, the latter by the soft term's weight).
    t_c : float
        The capture time [s].
    target : dict
        The target at ``t_c``: ``pose`` ``[x_l, y_l, th_l]`` and ``rates`` (world).
    impact, waiting : dict
        At the planned and at the waiting capture: ``impulse`` on the target
        ``[N s, N s, N m s]`` (world), ``hand_impulses`` (per gripping arm, the same units),
        ``energy_before``/``energy_lost`` [J], ``base_rate_after`` [rad/s].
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

    def base_deviation(self) -> float:
        """The base attitude's largest deviation from its start over the approach [rad]
        (at the intervals' ends)."""
        return float(np.abs(self.q[:, 2] - self.q[0, 2]).max())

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
        n = data["q"].shape[-1] if data["q"].ndim == 2 else -1
        nodes = (len(data["t"]),)
        if (
            data["v"].shape != data["q"].shape
            or data["tau"].shape != (len(data["t"]) - 1, n)
            or n < 0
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


def _grip_motion(ff, q, v, pose, rates) -> tuple[np.ndarray, np.ndarray]:
    """Each gripping hand's distance to its grip and its speed relative to it."""
    e = np.asarray(ff.grip_error(q, pose)).reshape(-1, 3)
    e_dot = np.asarray(ff.grip_rate(q, v, pose, rates)).reshape(-1, 3)
    return np.hypot(e[:, 0], e[:, 1]), np.hypot(e_dot[:, 0], e_dot[:, 1])


def _impact_summary(ff, q: np.ndarray, v: np.ndarray, rates: np.ndarray, mass: float, inertia: float) -> dict:
    """What the plastic impact at ``(q, v)`` with the target at ``rates`` does (eq. 15)."""
    v_post, rates_post = (np.asarray(x).ravel() for x in ff.impact(q, v, rates))
    M, J = np.asarray(ff.inertia(q)), np.asarray(ff.hands(q))
    M_l = np.diag([mass, mass, inertia])
    # The hands' impulses on the robot: M dv = J^T lambda (the base takes no other impulse).
    hand = np.linalg.lstsq(J.T, M @ (v_post - v), rcond=None)[0]

    def energy(v_r, v_l):
        return 0.5 * float(v_r @ M @ v_r + v_l @ M_l @ v_l)

    before = energy(v, rates)
    return {"impulse": (M_l @ (rates_post - rates)).tolist(), "hand_impulses": (-hand).reshape(-1, 3).tolist(),
            "energy_before": before, "energy_lost": before - energy(v_post, rates_post),
            "base_rate_after": float(v_post[2])}  # fmt: skip


def plan_capture(config, settings=None) -> CapturePlan:
    """Plan the capture of ``config``'s target (see the module's description).

    Parameters
    ----------
    config : Config
        A planar scenario: its robot, ``[capture]`` (the waiting capture: the robot's pose,
        the target's pose and velocities at contact) and ``[plan]``.
    settings : PlanSettings, optional
        Instead of ``config.plan``.

    Returns
    -------
    CapturePlan

    Raises
    ------
    ConfigError
        A spatial robot (not yet).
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

    from .capture import capture_pose

    s = config.plan if settings is None else settings
    robot, cap = config.robot, config.capture
    if getattr(robot, "dimension", 2) != 2:
        raise ConfigError(f"capture planning: {robot.structure.slug} is a spatial robot; plans are for planar robots "
                          "so far (issue 39)")  # fmt: skip
    st = robot.structure
    q_start = capture_pose(robot, cap).q
    ff = free_floating(st, robot.vector(st.param_names()))
    pose0 = np.array([cap.x_l, cap.y_l, cap.th_l])
    rates = np.array([cap.x_l_dot, cap.y_l_dot, cap.th_l_dot])  # a planar target moves uniformly (predict.py)
    bound = _effort_bounds(robot, s.max_torque)
    guess = None
    if s.t_free > 0.0:  # the captured chain's interval makes a hard start: from the plan without it
        guess = _plan(config, dataclasses.replace(s, t_free=0.0), ff, q_start, pose0, rates, bound, None)
    return _plan(config, s, ff, q_start, pose0, rates, bound, guess)


def _plan(config, s, ff, q_start, pose0, rates, bound, guess: CapturePlan | None) -> CapturePlan:
    """The collocation problem of :func:`plan_capture`, solved from ``guess`` (or rest)."""
    import casadi as ca

    robot, st = config.robot, config.robot.structure
    n, N = st.n, s.intervals
    C, B = _collocation(s.degree)
    g_q = np.tile(q_start, (N + 1, 1)) if guess is None else guess.q
    g_v = np.zeros((N + 1, n)) if guess is None else guess.v

    opti = ca.Opti()
    Q, V, U = opti.variable(n, N + 1), opti.variable(n, N + 1), opti.variable(n - 3, N)
    t_c = opti.variable()
    h = (t_c + s.horizon) / N
    opti.subject_to([Q[:, 0] == q_start, V[:, 0] == 0])
    terms = {"attitude": 0, "rate": 0, "effort": 0}
    for k in range(N):
        end = _collocate(opti, C, B, (Q[:, k], V[:, k]), h, lambda q, v, u=U[:, k]: ff.accel(q, v, u),
                         (g_q[k + 1], g_v[k + 1]), q_start[2], terms)  # fmt: skip
        terms["effort"] += h * ca.sumsqr(U[:, k])
        opti.subject_to([Q[:, k + 1] == end[0], V[:, k + 1] == end[1]])
    pose_c = ca.DM(pose0) + ca.DM(rates) * t_c
    opti.subject_to(ff.grip_error(Q[:, N], pose_c) == 0)
    v_post = ff.impact(Q[:, N], V[:, N], ca.DM(rates))[0]
    if s.t_free > 0.0:  # the captured chain's free interval: where the base pays for a soft grip
        after = (g_q[-1], np.asarray(ff.impact(g_q[-1], g_v[-1], rates)[0]).ravel())
        state = (Q[:, N], v_post)
        for _ in range(s.intervals_free):
            state = _collocate(opti, C, B, state, s.t_free / s.intervals_free, ff.accel_captured, after, q_start[2],
                               terms)  # fmt: skip
    terms["soft"] = ca.sumsqr(ff.grip_rate(Q[:, N], V[:, N], pose_c, ca.DM(rates)))
    terms["after"] = v_post[2] ** 2
    weights = {"attitude": s.w_attitude, "rate": s.w_rate, "effort": s.w_effort, "soft": s.w_soft,
               "after": s.w_after}  # fmt: skip
    total = sum(weights[k] * terms[k] for k in weights)
    opti.minimize(total)
    opti.subject_to(opti.bounded(s.t_c_min, t_c, s.t_c_max))
    for i in range(n - 3):
        opti.subject_to(opti.bounded(-bound[i], U[i, :], bound[i]))
    _joint_bounds(opti, robot, Q, V)
    opti.set_initial(Q, g_q.T)
    opti.set_initial(V, g_v.T)
    if guess is not None:
        opti.set_initial(U, guess.tau[:, 3:].T)
    opti.set_initial(t_c, min(max(0.0, s.t_c_min), s.t_c_max) if guess is None else guess.t_c)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "tol": s.tolerance, "max_iter": s.max_iter})  # fmt: skip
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
    q, v = (np.asarray(sol.value(X)).reshape(n, N + 1).T for X in (Q, V))
    tc = float(sol.value(t_c))
    tau = np.hstack([np.zeros((N, 3)), np.atleast_2d(sol.value(U)).reshape(n - 3, N).T])
    t = np.linspace(-s.horizon, tc, N + 1)
    grips = [_grip_motion(ff, q[k], v[k], pose0 + rates * t[k], rates) for k in range(N + 1)]
    summary = {k: float(sol.value(terms[k])) for k in weights}
    summary["total"] = float(sol.value(total))
    m_l, I_l = robot.target_mass, robot.target_inertia
    return CapturePlan(
        t=t, q=q, v=v, tau=tau, grip_distance=np.array([g[0] for g in grips]),
        grip_speed=np.array([g[1] for g in grips]), t_c=tc,
        target={"pose": (pose0 + rates * tc).tolist(), "rates": rates.tolist()},
        impact=_impact_summary(ff, q[-1], v[-1], rates, m_l, I_l),
        waiting=_impact_summary(ff, q_start, np.zeros(n), rates, m_l, I_l),
        objective=summary,
        solver={"status": stats["return_status"], "iterations": int(stats["iter_count"]), "time_s": elapsed},
        meta={"config": config.name, "structure": st.slug, "joints": list(robot.joint_names),
              "settings": dataclasses.asdict(s), "torque_bounds": bound.tolist()},
    )  # fmt: skip


def _collocate(opti, C, B, start, h, accel, guess, th0: float, terms: dict):
    """One Radau interval of ``v_dot = accel(q, v)`` from ``start = (q, v)`` over ``h``: its
    collocation states, guessed at ``guess = (q, v)``, and their defects; the base's
    attitude (from ``th0``) and rate terms added to ``terms``. Returns the interval's end."""
    import casadi as ca

    n, d = start[0].shape[0], C.shape[0] - 1
    Qc, Vc = opti.variable(n, d), opti.variable(n, d)
    opti.set_initial(Qc, np.tile(guess[0][:, None], (1, d)))
    opti.set_initial(Vc, np.tile(guess[1][:, None], (1, d)))
    Qk, Vk = ca.horzcat(start[0], Qc), ca.horzcat(start[1], Vc)
    for j in range(1, d + 1):
        opti.subject_to(Qk @ C[:, j] == h * Vk[:, j])
        opti.subject_to(Vk @ C[:, j] == h * accel(Qk[:, j], Vk[:, j]))
        terms["attitude"] += B[j] * h * (Qk[2, j] - th0) ** 2
        terms["rate"] += B[j] * h * Vk[2, j] ** 2
    return Qc[:, -1], Vc[:, -1]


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


def _joint_bounds(opti, robot, Q, V) -> None:
    """The description's position and velocity limits at the intervals' ends."""
    limits = robot.joint_limits()
    for i, name in enumerate(robot.joint_names):
        lim = limits.get(name, {})
        if "lower" in lim:
            opti.subject_to(Q[3 + i, :] >= lim["lower"])
        if "upper" in lim:
            opti.subject_to(Q[3 + i, :] <= lim["upper"])
        if "velocity" in lim:
            opti.subject_to(opti.bounded(-lim["velocity"], V[3 + i, :], lim["velocity"]))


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
