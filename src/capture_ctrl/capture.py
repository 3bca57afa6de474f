"""The capture pose: inverse kinematics of every arm to its grip on the target."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import CaptureSpec
from .errors import UnreachablePoseError

__all__ = ["CapturePose", "arm_ik", "arm_ik_numeric", "capture_pose"]

#: ``|cos(elbow)|`` above this is a stretched or folded arm: a kinematic singularity.
SINGULAR_COS = 1.0 - 1e-9


def _wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    return math.atan2(math.sin(a), math.cos(a)) if abs(a) > math.pi else a


def arm_ik(
    arm: str, shoulder: np.ndarray, th0: float, hand: np.ndarray, phi_hand: float,
    lengths: tuple[float, float, float], elbow_sign: float,
) -> np.ndarray:  # fmt: skip
    """Relative joint angles of a three-link arm putting its tip at ``hand`` with absolute
    orientation ``phi_hand``.

    Parameters
    ----------
    arm : str
        "left" or "right", for messages.
    shoulder : (2,) array
        Shoulder joint position [m].
    th0 : float
        Base attitude [rad]; the first angle is relative to the base x-axis.
    hand, phi_hand
        Target tip position [m] and absolute orientation [rad].
    lengths : (l_a, l_b, l_c)
        Link lengths [m].
    elbow_sign : float
        Sign of the elbow angle (-1 puts the elbow left of the shoulder-wrist line).

    Raises
    ------
    UnreachablePoseError
        The wrist is out of reach, or the arm would be exactly stretched or folded.
    """
    la, lb, lc = lengths
    wrist = hand - lc * np.array([math.cos(phi_hand), math.sin(phi_hand)])
    d = wrist - shoulder
    D = float(np.hypot(*d))
    c = (D * D - la * la - lb * lb) / (2 * la * lb)
    lo, hi = abs(la - lb), la + lb
    if abs(c) > 1:
        raise UnreachablePoseError(
            f"{arm} arm cannot reach its touch point: shoulder-to-wrist distance {D:.6g} m "
            f"is outside the reachable range [{lo:.6g}, {hi:.6g}] m"
        )
    if abs(c) > SINGULAR_COS:
        raise UnreachablePoseError(
            f"{arm} arm would be singular at its touch point: shoulder-to-wrist distance {D:.6g} m "
            f"equals the {'stretched' if c > 0 else 'folded'} length {hi if c > 0 else lo:.6g} m"
        )
    t2 = elbow_sign * math.acos(c)
    phi1 = math.atan2(d[1], d[0]) - math.atan2(lb * math.sin(t2), la + lb * math.cos(t2))
    t1 = phi1 - th0
    t3 = phi_hand - phi1 - t2
    return np.array([_wrap(t1), _wrap(t2), _wrap(t3)])


@dataclass(frozen=True)
class CapturePose:
    """Robot and load at the instant of capture."""

    q: np.ndarray  # (n,) robot coordinates
    q_l: np.ndarray  # (3,) load pose


def _outward_sign(shoulder: np.ndarray, wrist: np.ndarray, base: np.ndarray) -> float:
    """Elbow sign that puts the elbow on the side of the shoulder-wrist line away from the
    base centre (``+1``: right of the line, ``-1``: left); the paper's "outward"."""
    d, b = wrist - shoulder, base - shoulder
    return 1.0 if d[0] * b[1] - d[1] * b[0] >= 0 else -1.0


def _chain(shoulder, th0, angles, lengths):
    """Tip position, tip angle and the (3, k) Jacobian of ``[tip; angle]`` in the angles."""
    phi = th0 + np.cumsum(angles)
    ends = shoulder + np.cumsum(np.c_[lengths * np.cos(phi), lengths * np.sin(phi)], axis=0)
    tip = ends[-1]
    J = np.zeros((3, len(angles)))
    starts = np.vstack([shoulder, ends[:-1]])
    for j in range(len(angles)):
        r = tip - starts[j]
        J[:, j] = [-r[1], r[0], 1.0]
    return tip, phi[-1], J


def arm_ik_numeric(arm: str, shoulder: np.ndarray, th0: float, hand: np.ndarray, phi_hand: float,
                   lengths, guess) -> np.ndarray:  # fmt: skip
    """Joint angles of an arm of any number of links reaching ``hand`` with orientation
    ``phi_hand``: Newton with minimum-norm steps (damped near singularities) from ``guess``,
    so that a redundant arm takes the solution nearest the guess.

    Parameters
    ----------
    arm : str
        The arm's name, for messages.
    shoulder : (2,) array
        First joint [m].
    th0 : float
        Base attitude [rad].
    hand, phi_hand : (2,) array, float
        Tip position [m] and absolute orientation [rad].
    lengths : sequence of float
        Link lengths [m].
    guess : sequence of float
        Start of Newton (relative joint angles) [rad].

    Raises
    ------
    UnreachablePoseError
        No solution within 1e-10 m / rad from the guess (out of reach, or too few links
        for a position and an orientation).
    """
    lengths = np.asarray(lengths, dtype=float)
    th = np.array(guess, dtype=float)
    goal = np.array([hand[0], hand[1], phi_hand])
    best = (np.inf, th)
    for _ in range(200):
        tip, phi, J = _chain(shoulder, th0, th, lengths)
        r = np.array([tip[0] - goal[0], tip[1] - goal[1], math.remainder(phi - goal[2], 2 * math.pi)])
        err = float(np.linalg.norm(r))
        if err < best[0]:
            best = (err, th.copy())
        if err < 1e-13:
            break
        lam = 1e-9 + min(err, 1.0) * 1e-3  # damping: tiny near the solution (quadratic convergence)
        th = th - J.T @ np.linalg.solve(J @ J.T + lam * np.eye(3), r)
    err, th = best
    if err > 1e-10:
        raise UnreachablePoseError(
            f"{arm} arm cannot reach its grip: the closest pose found from the guess {np.round(guess, 3).tolist()} "
            f"misses by {err:.3g} (m and rad); with {len(lengths)} links the grip may be out of reach or "
            "over-constrained (an arm of 2 links fixes its tip angle by its position)"
        )
    return np.array([_wrap(a) for a in th])


def _guesses(to: np.ndarray, th0: float, k: int, sign: float):
    """Starting poses for Newton: the first joint toward the grip, the others bent as an arc
    or a zigzag, on the asked side first, then on the other."""
    head = math.atan2(to[1], to[0]) - th0
    for s in (sign, -sign):
        for shape in ("arc", "zigzag"):
            for mag in (0.6, 1.0, 0.3):
                bends = [s * mag * ((-1) ** j if shape == "zigzag" else 1.0) for j in range(1, k)]
                yield np.r_[head - 0.5 * sum(bends), bends]


def capture_pose(robot, spec: CaptureSpec) -> CapturePose:
    """Inverse kinematics of every arm at the capture (model.md, generalised).

    A gripping arm puts its tip at its grip point ``p_l + R(th_l) (x, y)`` with its last
    link at ``th_l + alpha``: in closed form for three links (the elbow on the side that
    ``capture.elbow`` asks for the arm, by name; "outward" is away
    from the base centre, the paper's convention), otherwise by Newton from the arm's
    ``rest`` angles, or from bent guesses toward the grip (the asked elbow side first),
    taking the solution nearest the first guess that converges. A free arm takes its
    ``rest`` angles, or points radially out of its mount.

    Parameters
    ----------
    robot : Robot or Params
        The robot (the paper's from flat parameters).
    spec : CaptureSpec
        Base and load poses at contact, and the elbow branches.

    Raises
    ------
    UnreachablePoseError
        Naming the arm that cannot reach its grip.
    """
    from .robot import Robot

    robot = Robot.of(robot)
    x0, y0, th0 = spec.base_pose
    xl, yl, thl = spec.load_pose
    p0, pl = np.array([x0, y0]), np.array([xl, yl])
    R = np.array([[math.cos(thl), -math.sin(thl)], [math.sin(thl), math.cos(thl)]])
    angles = []
    for arm in robot.arms:
        shoulder = p0 + arm.d * np.array([math.cos(th0 + arm.psi), math.sin(th0 + arm.psi)])
        lengths = [link.length for link in arm.links]
        if arm.grip is None:
            angles.append(np.array(arm.rest) if arm.rest is not None else np.r_[arm.psi, np.zeros(len(lengths) - 1)])
            continue
        hand = pl + R @ np.array([arm.grip.x, arm.grip.y])
        phi_hand = thl + arm.grip.alpha
        if len(lengths) == 3 and arm.rest is None:
            wrist = hand - lengths[2] * np.array([math.cos(phi_hand), math.sin(phi_hand)])
            sign = _outward_sign(shoulder, wrist, p0)
            sign = sign if spec.elbow.get(arm.name, "outward") == "outward" else -sign
            angles.append(arm_ik(arm.name, shoulder, th0, hand, phi_hand, tuple(lengths), sign))
            continue
        if arm.rest is not None:
            angles.append(arm_ik_numeric(arm.name, shoulder, th0, hand, phi_hand, lengths, np.array(arm.rest)))
            continue
        sign = _outward_sign(shoulder, hand, p0) * (1 if spec.elbow.get(arm.name, "outward") == "outward" else -1)
        error = None
        for guess in _guesses(hand - shoulder, th0, len(lengths), sign):  # the asked side first
            try:
                angles.append(arm_ik_numeric(arm.name, shoulder, th0, hand, phi_hand, lengths, guess))
                break
            except UnreachablePoseError as exc:
                error = error or exc
        else:
            raise error or UnreachablePoseError(f"arm {arm.name}: no inverse kinematics solution")
    # The target's angle implied by the primary weld, th0 + sum(joints) - alpha, on the branch
    # of the asked one: its last joint takes the whole turns (the same posture).
    pa = robot.structure.primary
    turns = round((th0 + float(np.sum(angles[pa])) - robot.arms[pa].grip.alpha - thl) / (2 * math.pi))
    angles[pa] = np.r_[angles[pa][:-1], angles[pa][-1] - 2 * math.pi * turns]
    q = np.concatenate([[x0, y0, th0], *angles])
    return CapturePose(q=q, q_l=np.array([xl, yl, thl]))
