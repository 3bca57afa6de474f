"""The capture pose: closed-form inverse kinematics of both arms to the touch points."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import CaptureSpec
from .errors import UnreachablePoseError
from .params import Params

__all__ = ["CapturePose", "arm_ik", "capture_pose"]

#: |cos(elbow)| above this is a stretched or folded arm: a kinematic singularity.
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

    q: np.ndarray  # (9,) robot coordinates
    q_l: np.ndarray  # (3,) load pose


def capture_pose(params: Params, spec: CaptureSpec) -> CapturePose:
    """Inverse kinematics of both arms to the touch points of the load (model.md).

    The hands grip the load at ``b'_L = p_l + R(th_l)[-d_L, 0]`` and
    ``b'_R = p_l + R(th_l)[d_R, 0]`` with orientations ``th_l + alpha_L`` and
    ``th_l + alpha_R``. "outward" elbows: left elbow left of its shoulder-wrist line,
    right elbow right of it.

    Parameters
    ----------
    params : Params
        Physical parameters (link lengths, shoulder placement, grip).
    spec : CaptureSpec
        Base and load poses at contact, and the elbow branches.
    """
    P = params
    x0, y0, th0 = spec.base_pose
    xl, yl, thl = spec.load_pose
    p0, pl = np.array([x0, y0]), np.array([xl, yl])
    R = np.array([[math.cos(thl), -math.sin(thl)], [math.sin(thl), math.cos(thl)]])
    out = {}
    for arm, psi, d, alpha, lengths, outward_sign, elbow in (
        ("left", P.psi1, -P.d_L, P.alpha_L, (P.l1, P.l2, P.l3), -1.0, spec.elbow_L),
        ("right", P.psi2, P.d_R, P.alpha_R, (P.l4, P.l5, P.l6), 1.0, spec.elbow_R),
    ):
        shoulder = p0 + P.d0 * np.array([math.cos(th0 + psi), math.sin(th0 + psi)])
        hand = pl + R @ np.array([d, 0.0])
        sign = outward_sign if elbow == "outward" else -outward_sign
        out[arm] = arm_ik(arm, shoulder, th0, hand, thl + alpha, lengths, sign)
    q = np.concatenate([[x0, y0, th0], out["left"], out["right"]])
    return CapturePose(q=q, q_l=np.array([xl, yl, thl]))
