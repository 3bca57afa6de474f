"""Figures of a comparison: the paper's Figs. 4-14 equivalents, torques, errors, the
closed chain in motion (Fig. 9 strip) and an animation. PNG and SVG; GIF for motion."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .kinds import controller_color  # noqa: E402
from .names import PAPER_X_2S  # noqa: E402
from .names import TAU_LABELS as _TAU  # noqa: E402
from .results import SimResult, load_runs, planned_run  # noqa: E402

TAU_LABELS = [n for n, _ in _TAU]

log = logging.getLogger(__name__)

__all__ = ["plot_all", "plot_run", "robot_of"]


# (figure number for rfnn-hinf, for no-compensation, file stem, title, output indices, unit, scale)
HISTORIES = [
    (4, 10, "base_position", "Base position", [0, 1], "m", 1.0),
    (5, 11, "base_attitude", "Base attitude", [2], "deg", 180 / np.pi),
    (6, 12, "load_x", "Load position, x", [3], "m", 1.0),
    (7, 13, "load_y", "Load position, y", [4], "m", 1.0),
    (8, 14, "load_attitude", "Load attitude", [5], "deg", 180 / np.pi),
]
NAMES = ["$x_0$", "$y_0$", r"$\theta_0$", "$x_l$", "$y_l$", r"$\theta_l$"]


def robot_of(r: SimResult):
    """The robot a result was made with (from its ``meta``).

    Parameters
    ----------
    r : SimResult
    """
    from .params import Params
    from .robot import Robot

    if r.meta.get("robot"):
        return Robot.from_mapping(r.meta["robot"])
    return Robot.from_params(Params(**r.meta["params"]))


def _shade_free(ax, r: SimResult) -> None:
    t_on = float(r.meta["config"]["controller"]["t_on"])
    if r.meta["controller"] == "none":
        t_on = r.t[-1]
    ax.axvspan(0, t_on, color="0.92", zorder=0, label="free motion (no control)")
    if r.meta.get("approach") and len(r.t) and r.t[0] < 0:  # simulate --plan: the approach before the contact
        ax.axvspan(r.t[0], 0, color="#e3edf7", zorder=0, label="planned approach")


def _save(fig, out: Path, stem: str, written: list[Path]) -> None:
    for ext in ("png", "svg"):
        p = out / f"{stem}.{ext}"
        fig.savefig(p, dpi=130 if ext == "png" else None, bbox_inches="tight")
        written.append(p)
    plt.close(fig)


def _history(r: SimResult, idx, unit, scale, title):
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    _shade_free(ax, r)
    for k, i in enumerate(idx):
        ax.plot(r.t, r.X[:, i] * scale, color=f"C{k}", label=f"{NAMES[i]} ({r.meta['controller']})")
        ax.plot(r.t, r.X_d[:, i] * scale, color=f"C{k}", ls="--", lw=1, label=f"{NAMES[i]} desired")
        if r.meta.get("params") and r.t[-1] >= 2.0:  # the paper's reported 2 s state (its robot only)
            ax.plot([2.0], [PAPER_X_2S[i]], "x", color=f"C{k}", ms=9, mew=2.5,
                    label=f"{NAMES[i]} as the paper reports it at t = 2 s")  # fmt: skip
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"[{unit}]")
    ax.set_title(f"{title} after impact, {r.meta['controller']}")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return fig


def _overlay(runs: dict[str, SimResult]):
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    first = next(iter(runs.values()))
    for i, ax in enumerate(axes.T.ravel()):
        scale, unit = (180 / np.pi, "deg") if i in (2, 5) else (1.0, "m")
        _shade_free(ax, first)
        for name, r in runs.items():
            ax.plot(r.t, r.X[:, i] * scale, color=controller_color(name), label=name, lw=1.2)
        ax.plot(first.t, first.X_d[:, i] * scale, color="k", ls="--", lw=0.8, label="desired")
        ax.set_ylabel(f"{NAMES[i]} [{unit}]")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time t [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    whose = "of every controller" if len(runs) > 1 else f"of {first.meta['controller']}"
    fig.suptitle(f"Outputs X (eq. 28) {whose}")
    fig.tight_layout()
    return fig


def _torques(r: SimResult):
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for ax in (a, b):
        _shade_free(ax, r)
        ax.grid(alpha=0.3)
    labels = r.meta["columns"]["tau"]["columns"]
    joints = [f"{arm.name} {j + 1}" for arm in robot_of(r).arms for j in range(len(arm.links))]  # by arm, not tau_i
    for i in range(3):
        a.step(r.t, r.tau[:, i], where="post", label=labels[i] + (" [N]" if i < 2 else " [N m]"))
    for i in range(3, r.tau.shape[1]):
        b.step(r.t, r.tau[:, i], where="post", label=joints[i - 3] if len(joints) == r.tau.shape[1] - 3 else labels[i])
    a.set_ylabel("base force [N] / torque [N m]")
    b.set_ylabel("joint torque [N m]")
    b.set_xlabel("time t [s]")
    a.legend(fontsize=7, ncol=3)
    b.legend(fontsize=7, ncol=3)
    title = f"Actuator inputs tau (eq. 25, 47), {r.meta['controller']}"
    idle = _idle_from(r.t, r.tau)
    if idle is not None:  # the idle tail is cropped, and said so
        b.set_xlim(r.t[0], idle + 0.1 * (idle - r.t[0]))
        title += f"\n(below 0.1 % of the peak from t = {idle:.3g} s to {r.t[-1]:.3g} s: not shown)"
    a.set_title(title)
    fig.tight_layout()
    return fig


def _idle_from(t: np.ndarray, tau: np.ndarray, rel: float = 1e-3) -> float | None:
    """The time after which every input stays below ``rel`` of the peak, if that leaves at
    least a fifth of the run idle (else None: nothing to crop)."""
    peak = np.abs(tau).max()
    if not peak > 0:
        return None
    active = np.flatnonzero((np.abs(tau) > rel * peak).any(axis=1))
    end = float(t[active[-1] + 1]) if len(active) and active[-1] + 1 < len(t) else float(t[-1])
    return end if t[-1] - end > 0.2 * (t[-1] - t[0]) else None


def _errors(runs: dict[str, SimResult]):
    fig, ax = plt.subplots(figsize=(7, 4))
    first = next(iter(runs.values()))
    _shade_free(ax, first)
    for name, r in runs.items():
        e = r.X_d - r.X
        ax.semilogy(r.t, np.maximum(np.linalg.norm(e, axis=1), 1e-16), color=controller_color(name), label=name)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(r"$\|X_d - X\|$ [m, rad mixed]")
    ax.set_title("Tracking error")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def _chain_segments(model, q, X) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Polylines of the drawing: every arm (``arm``), its mount (``mount``), the base
    (``base``, a square) and the target's bars to its grip points (``target``)."""
    pts = model.points(q)
    segs = []
    start = 1
    for arm in model.robot.arms:
        seg = list(range(start, start + len(arm.links) + 1))
        segs.append((pts[0, seg], pts[1, seg], "arm"))
        segs.append((pts[0, [0, start]], pts[1, [0, start]], "mount"))
        start += len(arm.links) + 1
    c, s = np.cos(X[2]), np.sin(X[2])
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * 0.75
    base = X[:2] + sq @ np.array([[c, s], [-s, c]])
    segs.append((base[:, 0], base[:, 1], "base"))
    cl, sl = np.cos(X[5]), np.sin(X[5])
    R = np.array([[cl, -sl], [sl, cl]])
    for arm in model.robot.arms:
        if arm.grip:
            end = X[3:5] + R @ np.array([arm.grip.x, arm.grip.y])
            segs.append((np.array([X[3], end[0]]), np.array([X[4], end[1]]), "target"))
    return segs


_STYLE = {"arm": {"marker": "o", "ms": 2.5, "lw": 2}, "mount": {"lw": 0.8}, "base": {"lw": 1.5},
          "target": {"color": "C3", "lw": 5, "solid_capstyle": "butt"}}  # fmt: skip


def _chain_artists(ax, model, q, X, color="C0", alpha=1.0):
    """The base (a square), every arm (joints as dots, the mount as a thin line) and the
    target (thick red bars from its centre to its grip points)."""
    lines = []
    for xs, ys, kind in _chain_segments(model, q, X):
        style = {"color": color, **_STYLE[kind]}
        lines += ax.plot(xs, ys, alpha=alpha, **style)
    return lines


def _extent(model, r: SimResult, frames) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis limits that hold the chain in every frame, with a margin."""
    pts = np.hstack([model.points(r.q[k]) for k in frames])
    lo, hi = pts.min(axis=1) - 1.0, pts.max(axis=1) + 1.0
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def _snapshots(r: SimResult, model):
    times = [t for t in (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 5.0) if t < r.t[-1]] + [r.t[-1]]
    cols = 4  # two rows of four: each panel large enough to read the arms
    fig, axes = plt.subplots(2, cols, figsize=(3.4 * cols, 7.4), sharex=True, sharey=True)
    ks = [int(np.argmin(np.abs(r.t - t))) for t in times]
    xlim, ylim = _extent(model, r, ks)
    for ax in axes.ravel()[len(ks) :]:
        ax.set_visible(False)
    for ax, k in zip(axes.ravel(), ks):
        _chain_artists(ax, model, r.q[k], r.X[k])
        ax.set_aspect("equal")
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_title(f"t = {r.t[k]:.1f} s", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("x [m]")
    for ax in axes[:, 0]:
        ax.set_ylabel("y [m]")
    paper = "; Fig. 9 of the paper" if r.meta.get("params") else ""
    fig.suptitle(f"Motion of the closed chain after impact ({r.meta['controller']}{paper})")
    fig.tight_layout()
    return fig


def _animate(r: SimResult, model, path: Path, fps: int = 10, say: Callable[[str], None] | None = None) -> None:
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(5, 5))
    frames = np.unique(np.searchsorted(r.t, np.arange(0, r.t[-1] + 1e-9, 1.0 / fps * 2)))
    frames = frames[frames < len(r.t)]
    xlim, ylim = _extent(model, r, frames)
    ax.set_aspect("equal")
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    artists = _chain_artists(ax, model, r.q[frames[0]], r.X[frames[0]])
    title = ax.set_title("")

    def draw(k):
        for line, (xs, ys, _) in zip(artists, _chain_segments(model, r.q[k], r.X[k])):
            line.set_data(xs, ys)  # move the artists, do not redraw them
        phase = "free motion" if r.t[k] < float(r.meta["config"]["controller"]["t_on"]) else r.meta["controller"]
        title.set_text(f"t = {r.t[k]:5.2f} s  ({phase})")
        return [*artists, title]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    from .plotting3d import gif_progress

    anim.save(path, writer=PillowWriter(fps=fps), progress_callback=gif_progress(path, say))
    plt.close(fig)


def _draw(job: tuple) -> list[Path]:
    """Draw one figure of :func:`plot_all` (a worker process may run it)."""
    kind, out, stem, args = job
    written: list[Path] = []
    if kind == "gif":
        from .model import load_model

        r = args[0]
        _animate(r, load_model(robot_of(r), build=False), out / "capture.gif")
        return [out / "capture.gif"]
    if kind == "snapshots":
        from .model import load_model

        r = args[0]
        fig = _snapshots(r, load_model(robot_of(r), build=False))
    else:
        draw: dict[str, Callable] = {"history": _history, "overlay": _overlay, "errors": _errors, "torques": _torques,
                                     "planned": _planned_vs_waiting}  # fmt: skip
        fig = draw[kind](*args)
    _save(fig, out, stem, written)
    return written


def plot_all(results_dir: Path, out_dir: Path | None = None, gif: bool = True, progress: bool = False,
             workers: int | None = None) -> list[Path]:  # fmt: skip
    """Every figure from the runs in ``results_dir/runs``; returns the files written.

    The figures are drawn in parallel, one per task, on the campaign runner.

    Parameters
    ----------
    results_dir : path
        A folder written by ``compare`` (``runs/*.npz``).
    out_dir : path, optional
        Figure folder (default: ``results_dir/figures``).
    gif : bool
        Also write the animation.
    progress : bool
        Show a progress bar.
    workers : int, optional
        Worker processes (default: one per core).
    """
    from .campaign import run_campaign
    from .errors import CodegenError, ConfigError
    from .model import load_model

    runs = load_runs(results_dir)
    out = out_dir or results_dir / "figures"
    out.mkdir(parents=True, exist_ok=True)
    main = runs.get("rfnn-hinf") or next(iter(runs.values()))
    if main.meta.get("dimension") == 3:  # a spatial robot: its run's figures, and the controllers' pose errors
        from .plotting3d import plot_pose_errors_all, plot_spatial_run

        written = plot_spatial_run(main, load_model(robot_of(main), build=False), out, gif)
        return written + plot_pose_errors_all(runs, out)
    jobs: list[tuple] = []
    try:  # the chain's drawing points come from the compiled model; never build it just to draw
        load_model(robot_of(main), build=False)
        if gif:
            jobs.append(("gif", out, "capture", (main,)))  # the longest first
        jobs.append(("snapshots", out, "fig09_snapshots", (main,)))
    except CodegenError as exc:
        log.warning("no snapshot figure or animation: %s", exc)
    for fig_a, fig_b, stem, title, idx, unit, scale in HISTORIES:
        for name, num in (("rfnn-hinf", fig_a), ("no-compensation", fig_b)):
            if name in runs:
                jobs.append(("history", out, f"fig{num:02d}_{stem}_{name}", (runs[name], idx, unit, scale, title)))
    jobs.append(("overlay", out, "outputs_all_controllers", (runs,)))
    jobs.append(("errors", out, "tracking_error", (runs,)))
    jobs += [("torques", out, f"torques_{name}", (r,)) for name, r in runs.items()]
    planned = planned_run(results_dir)
    if planned is not None:
        jobs.append(("planned", out, "planned_vs_waiting", (runs.get(planned.meta["controller"], main), planned)))
    done = run_campaign(jobs, _draw, backend="processes", workers=workers, progress=progress)
    failed = [err for _, _, err in done if err]
    if failed:
        raise ConfigError(f"{len(failed)} figures failed, first: {failed[0]}")
    return [p for _, paths, _ in done for p in paths]


def _planned_vs_waiting(waiting: SimResult, planned: SimResult):
    """The base's attitude and spin, and the hands' distance to their grips, of a planned
    capture (its approach at t < 0) against the waiting one (at rest before t = 0)."""
    t_on = float(planned.meta["config"]["controller"]["t_on"])
    fig, axes = plt.subplots(3, 1, figsize=(7.2, 7.4), sharex=True)
    t0 = planned.t[0]
    for r, label, color in ((waiting, "waiting (the paper's)", "C1"), (planned, "planned", "C0")):
        t, th, w = r.t, r.q[:, 2] - r.q[0, 2], r.qd[:, 2]
        if t[0] > t0:  # at rest until the contact
            t, th, w = np.r_[t0, t], np.r_[0.0, th], np.r_[0.0, w]
        axes[0].plot(t, np.degrees(th), color=color, label=label)
        axes[1].plot(t, w, color=color, label=label)
    k = planned.t < 0
    axes[2].semilogy(planned.t[k], np.maximum(planned.closure[k], 1e-12), color="C0", label="planned approach")
    axes[0].set(ylabel="th0 - th0(start) [deg]", title="Planned against waiting capture: the base")
    axes[1].set(ylabel="base spin th0_dot [rad/s]")
    axes[2].set(ylabel="grips' residual [m, rad]", xlabel="t [s] from the contact")
    for ax in axes:
        ax.axvline(0.0, color="k", lw=0.8, ls="--")
        ax.axvspan(0.0, t_on, color="0.92", zorder=0)
        ax.grid(alpha=0.3)
        ax.set_xlim(t0, min(float(planned.t[-1]), t_on + 4.0))  # the approach, the impact and the control's start
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_run(path: Path, out_dir: Path, gif: bool = True, say: Callable[[str], None] | None = None) -> list[Path]:
    """The figures of one ``simulate`` output: outputs against the desired ones, the error,
    the inputs, the snapshots of the chain and (optionally) the animation.

    Parameters
    ----------
    path : path
        A result file (``.npz`` or ``.csv``).
    out_dir : path
        Figure folder (created).
    gif : bool
        Also write the animation.
    say : callable, optional
        Receives a line at each quarter of the animation's frames (it takes longest).

    Returns
    -------
    list of Path
    """
    from .errors import CodegenError, ConfigError
    from .model import load_model

    r = SimResult.load(path)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"cannot create the figure folder {out_dir}: {exc.strerror or exc}") from None
    if r.meta.get("dimension") == 3:  # a spatial run: its own figures (capture_ctrl.plotting3d)
        from .plotting3d import plot_spatial_run
        from .robot import Robot

        return plot_spatial_run(r, load_model(Robot.from_mapping(r.meta["robot"]), build=False), out_dir, gif, say)
    written: list[Path] = []
    name = r.meta.get("controller", "run")
    _save(_overlay({name: r}), out_dir, "outputs", written)
    _save(_errors({name: r}), out_dir, "tracking_error", written)
    _save(_torques(r), out_dir, "torques", written)
    try:
        model = load_model(robot_of(r), build=False)
    except CodegenError as exc:
        log.warning("no snapshot figure or animation: %s", exc)
        return written
    _save(_snapshots(r, model), out_dir, "snapshots", written)
    if gif:
        p = out_dir / "capture.gif"
        _animate(r, model, p, say=say)
        written.append(p)
    return written


def plot_plan(plan, out_dir: Path) -> list[Path]:
    """The figures of a capture plan (:class:`capture_ctrl.plan.CapturePlan`): the base's
    attitude over the approach, the hands' distance and relative speed to their grips, and
    the joint torques, each with the capture time marked.

    Parameters
    ----------
    plan : CapturePlan
    out_dir : path
        Figure folder (created).

    Returns
    -------
    list of Path
        The files written (PNG and SVG of each figure).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    t, joints = plan.t, plan.meta["joints"]

    def mark(ax) -> None:
        ax.axvline(plan.t_c, color="k", lw=0.8, ls="--", label=f"capture, t_c = {plan.t_c:.3g} s")
        ax.axvline(0.0, color="0.6", lw=0.8, ls=":", label="the waiting capture's contact")
        ax.set_xlabel("t [s] from the waiting capture's contact")

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    if plan.dimension == 2:
        ax.plot(t, plan.q[:, 2] - plan.q[0, 2], "o-", ms=3, label="th0 - th0(start)")
    else:
        from .results import quaternion_angle

        turn = [quaternion_angle(plan.q[0, 3:7], q[3:7] / np.linalg.norm(q[3:7])) for q in plan.q]
        ax.plot(t, turn, "o-", ms=3, label="the base's turn from its start")
    mark(ax)
    ax.set(ylabel="[rad]", title="planned approach: base attitude")
    ax.legend(fontsize=8)
    _save(fig, out_dir, "plan_base_attitude", written)

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.4, 5.4), sharex=True)
    for i in range(plan.grip_distance.shape[1]):
        a1.semilogy(t, np.maximum(plan.grip_distance[:, i], 1e-16), "o-", ms=3, label=f"hand {i + 1}")
        a2.plot(t, plan.grip_speed[:, i], "o-", ms=3, label=f"hand {i + 1}")
    a1.set(ylabel="distance to the grip [m]", title="planned approach: the hands and their grips")
    a2.set(ylabel="speed relative to the grip [m/s]")
    mark(a2)
    a1.legend(fontsize=8)
    a2.legend(fontsize=8)
    _save(fig, out_dir, "plan_grips", written)

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    colors = plt.get_cmap("tab10")
    for i, name in enumerate(joints):
        ax.stairs(plan.tau[:, plan.tau.shape[1] - len(joints) + i], t, color=colors(i % 10), label=name)
    mark(ax)
    ax.set(ylabel="joint torque [N m]", title="planned approach: torques (held over each interval)")
    ax.legend(fontsize=7, ncol=3)
    _save(fig, out_dir, "plan_torques", written)
    return written
