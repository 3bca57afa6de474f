"""Figures of a spatial run (``capture-ctrl plot run.npz`` of a ``dimension = 3`` robot):
the target's pose and twist, the robot's joints, the invariants' drift, the pose errors and
the terms of eq. 34 of a controlled run, snapshots of the chain in 3D and an animation of
the run (matplotlib, mplot3d)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .results import pose_errors  # noqa: E402

__all__ = ["gif_progress", "plot_pose_errors_all", "plot_spatial_run"]


def _segments(model, q) -> list[np.ndarray]:
    """Polylines (3, k) of the chain at ``q``: each arm from the base centre through its
    joints to its hand, then the target's three axes."""
    P = model.fn("points")(q, model.c)
    lines, at = [], 1
    for arm in model.robot.arms:
        n = len(arm.links) + 1  # the joints and the hand
        lines.append(np.column_stack([P[:, 0], P[:, at : at + n]]))
        at += n
    centre = P[:, at]
    lines += [np.column_stack([centre, P[:, at + 1 + i]]) for i in range(3)]
    return lines


def _target_box(model, segs: list[np.ndarray]) -> np.ndarray:
    """The edges (3, k; NaN between edges) of the target's equivalent-inertia box
    (:func:`capture_ctrl.view.equivalent_box`) at the pose its axes in ``segs`` show."""
    from scipy.spatial.transform import Rotation

    from .view import equivalent_box

    centre = segs[-3][:, 0]
    R = np.column_stack([(a[:, 1] - a[:, 0]) / np.linalg.norm(a[:, 1] - a[:, 0]) for a in segs[-3:]])
    sides, quat = equivalent_box(model.robot.target_mass, model.robot.target_inertia)
    B = R @ Rotation.from_quat(quat).as_matrix() * (np.asarray(sides) / 2)
    corner = [np.array(c) for c in np.ndindex(2, 2, 2)]
    edges = [(a, b) for a in corner for b in corner if (b - a).sum() == 1 and (b >= a).all()]
    cols = []
    for a, b in edges:
        cols += [centre + B @ (2 * a - 1), centre + B @ (2 * b - 1), np.full(3, np.nan)]
    return np.column_stack(cols)


def _chain(ax, model, q, artists=None):
    segs = _segments(model, q)
    segs.append(_target_box(model, segs))
    n_arms = len(model.robot.arms)
    styles = [dict(color=f"C{k}", marker="o", ms=3, lw=2) for k in range(n_arms)]
    styles += [dict(color=c, lw=2.5) for c in ("r", "g", "b")]  # the target's x, y, z axes
    styles.append(dict(color="C3", lw=0.8, alpha=0.7))  # the target as a body: its equivalent-inertia box
    if artists is None:
        artists = [ax.plot(*s, **st)[0] for s, st in zip(segs, styles)]
        artists.append(ax.plot(*segs[0][:, :1], "ks", ms=9)[0])  # the base centre
        return artists
    for line, s in zip(artists, segs):
        line.set_data(s[0], s[1])
        line.set_3d_properties(s[2])
    artists[-1].set_data(segs[0][0, :1], segs[0][1, :1])
    artists[-1].set_3d_properties(segs[0][2, :1])
    return artists


def _limits(model, r, frames):
    pts = np.hstack([np.hstack(_segments(model, r.q[k])) for k in frames])  # the chain: the box may reach out
    c, half = pts.mean(axis=1), 0.55 * max(np.ptp(pts, axis=1).max(), 1.0)
    return [(c[i] - half, c[i] + half) for i in range(3)]


def _axes3d(fig, pos, lims):
    ax = fig.add_subplot(*pos, projection="3d")
    for set_lim, lim in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), lims):
        set_lim(*lim)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    return ax


def _pose_errors(r):
    """The base's and the target's position and attitude errors from the capture pose, and
    the terms of eq. 34 (task forces), over the run."""
    t_on = float(r.meta["config"]["controller"]["t_on"])
    err = pose_errors(r.X_d, r.X)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for b, body in enumerate(("base", "target")):
        axes[0].semilogy(r.t, err[f"{body}_position"] + 1e-16, color=f"C{b}", label=f"{body} position [m]")
        axes[0].semilogy(r.t, err[f"{body}_attitude"] + 1e-16, color=f"C{b}", ls="--", label=f"{body} attitude [rad]")
    axes[0].axvline(t_on, color="k", lw=0.8, ls=":")
    axes[0].set_ylabel("error from the desired pose")
    axes[0].set_title(f"Pose errors ({r.meta['controller']} from t_on = {t_on:g} s)", fontsize=10)
    on = r.t >= t_on - 1e-12
    for k, label in (("u_model", "model term"), ("u_rfnn", "network W^T Phi"), ("u_mu", "H-infinity mu")):
        axes[1].semilogy(r.t[on], np.linalg.norm(getattr(r, k)[on], axis=1) + 1e-16, label=label)
    axes[1].set_ylabel("|task force term| (eq. 34) [N, N m]")
    axes[1].set_title("The terms of eq. 34", fontsize=10)
    for ax in axes:
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_pose_errors_all(runs: dict, out_dir: Path) -> list[Path]:
    """The base's and the target's position and attitude errors of every controller
    (``pose_errors_all_controllers.png`` and ``.svg``).

    Parameters
    ----------
    runs : dict
        Controller name -> SimResult (spatial runs).
    out_dir : path
    """
    from .kinds import controller_color

    fig, axes = plt.subplots(2, 2, figsize=(12, 7), sharex=True)
    for name, r in runs.items():
        err = pose_errors(r.X_d, r.X)
        for b, body in enumerate(("base", "target")):
            for c, kind in enumerate(("position", "attitude")):
                axes[b, c].semilogy(r.t, err[f"{body}_{kind}"] + 1e-16, color=controller_color(name), label=name)
    for b, body in enumerate(("base", "target")):
        axes[b, 0].set_ylabel(f"{body} position error [m]")
        axes[b, 1].set_ylabel(f"{body} attitude error [rad]")
    for ax in axes.ravel():
        ax.grid(alpha=0.3, which="both")
    for ax in axes[1]:
        ax.set_xlabel("time t [s]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Pose errors from the desired pose, every controller")
    fig.tight_layout()
    written = []
    for ext in ("png", "svg"):
        p = out_dir / f"pose_errors_all_controllers.{ext}"
        fig.savefig(p, dpi=120 if ext == "png" else None, bbox_inches="tight")
        written.append(p)
    plt.close(fig)
    return written


def gif_progress(path: Path, say: Callable[[str], None] | None):
    """A ``progress_callback`` for ``Animation.save`` that says how far the GIF is, at each
    quarter of its frames, with the time so far (None when there is no one to tell).

    Parameters
    ----------
    path : Path
        The GIF being written.
    say : callable, optional
        Where the lines go.
    """
    if say is None:
        return None
    import time

    t0 = time.monotonic()

    def callback(i: int, n: int) -> None:
        if n and (i + 1 == n or (i + 1) % max(n // 4, 1) == 0):
            say(f"plot: {path.name} frame {i + 1}/{n} in {time.monotonic() - t0:.0f} s")

    return callback


def plot_spatial_run(r, model, out_dir: Path, gif: bool = True, say=None) -> list[Path]:
    """Write the figures of a spatial run into ``out_dir`` (PNG and SVG; GIF if ``gif``).

    Parameters
    ----------
    r : SimResult
    model : SpatialModel
        The run's compiled model (for the chain's points).
    out_dir : path
    gif : bool
    say : callable, optional
        Receives a line at each quarter of the animation's frames.

    Returns
    -------
    list of Path
    """
    written: list[Path] = []

    def save(fig, stem):
        for ext in ("png", "svg"):
            p = out_dir / f"{stem}.{ext}"
            fig.savefig(p, dpi=120 if ext == "png" else None, bbox_inches="tight")
            written.append(p)
        plt.close(fig)

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for i, c in enumerate("xyz"):
        axes[0, 0].plot(r.t, r.target_q[:, i], label=f"target {c}")
        axes[0, 0].plot(r.t, r.q[:, i], ls="--", label=f"base {c}")
    axes[0, 0].set_ylabel("position [m] (world)")
    for i, c in enumerate(["qx", "qy", "qz", "qw"]):
        axes[0, 1].plot(r.t, r.target_q[:, 3 + i], label=f"target {c}")
    axes[0, 1].set_ylabel("target attitude (quaternion)")
    for i, c in enumerate(["wx", "wy", "wz"]):
        axes[1, 0].plot(r.t, r.target_twist[:, 3 + i], label=f"target {c}")
    axes[1, 0].set_ylabel("target angular velocity [rad/s] (target frame)")
    inv = r.invariants
    scale = np.r_[abs(inv[0, 0]), np.full(6, max(np.abs(inv[0, 1:]).max(), 1e-300))]
    for i, c in enumerate(r.meta["columns"]["invariants"]["columns"]):
        axes[1, 1].semilogy(r.t[1:], np.abs(inv[1:, i] - inv[0, i]) / scale[i] + 1e-18, label=c)
    axes[1, 1].set_ylabel("relative drift")
    for ax in axes.ravel():
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    for ax in axes[1]:
        ax.set_xlabel("time t [s] (after the capture)")
    controlled = r.meta.get("controller", "none") != "none"
    t_on = float((r.meta.get("config") or {}).get("controller", {}).get("t_on", np.inf)) if controlled else np.inf

    def phase(t: float) -> str:  # what the frame at t shows
        return f"{r.meta['controller']}, control" if t > t_on + 1e-12 else "free motion"

    what = f"capture, free motion, {r.meta['controller']} from t_on" if controlled else "Free motion after the capture"
    fig.suptitle(f"{what} ({r.meta.get('structure')}): target, base, invariants")
    fig.tight_layout()
    save(fig, "free_motion")

    if r.meta.get("controller", "none") != "none":
        save(_pose_errors(r), "pose_errors")

    fig, ax = plt.subplots(figsize=(8, 4))
    cmap = plt.get_cmap("tab20" if len(r.meta["joint_names"]) > 10 else "tab10")
    colors = [cmap(i) for i in range(cmap.N)]
    arm_of = [k for k, arm in enumerate(model.robot.arms) for _ in arm.links]
    for i, name in enumerate(r.meta["joint_names"]):  # a colour per joint, a line style per arm
        ax.plot(r.t, r.q[:, 7 + i], label=name, color=colors[i % len(colors)], ls=("-", "--", ":", "-.")[arm_of[i] % 4])
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("joint angle [rad]")
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    save(fig, "joints")

    end = float(r.t[-1])
    # the capture, the end of the free motion (the largest drift), and the control that follows
    times = [0.0, t_on, t_on + 0.1 * (end - t_on), end] if t_on < end else list(np.linspace(0, end, 4))
    ks = [int(np.argmin(np.abs(r.t - t))) for t in times]
    lims = _limits(model, r, ks)
    fig = plt.figure(figsize=(14, 4))
    for i, k in enumerate(ks):
        ax = _axes3d(fig, (1, len(ks), i + 1), lims)
        _chain(ax, model, r.q[k])
        ax.set_title(f"t = {r.t[k]:.2f} s ({phase(r.t[k])})", fontsize=9)
    fig.suptitle(
        "The closed chain after the capture (arms; the target: its equivalent-inertia box and its axes x, "
        "y, z in red, green, blue)"
    )
    save(fig, "snapshots")

    if gif:
        from matplotlib.animation import FuncAnimation, PillowWriter

        frames = np.unique(np.searchsorted(r.t, np.arange(0, r.t[-1] + 1e-9, 0.1)))
        frames = frames[frames < len(r.t)]
        fig = plt.figure(figsize=(5.5, 5.5))
        ax = _axes3d(fig, (1, 1, 1), _limits(model, r, frames))
        artists = _chain(ax, model, r.q[frames[0]])
        title = ax.set_title("")

        def draw(k):
            _chain(ax, model, r.q[k], artists)
            title.set_text(f"t = {r.t[k]:5.2f} s ({phase(r.t[k])})")
            return [*artists, title]

        p = out_dir / "capture.gif"
        FuncAnimation(fig, draw, frames=frames, blit=False).save(p, writer=PillowWriter(fps=10),
                                                                 progress_callback=gif_progress(p, say))  # fmt: skip
        plt.close(fig)
        written.append(p)
    return written
