"""The capture impact (paper eq. 9, 15): plastic, both welds closing at once."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import PlanarModel

__all__ = ["ImpactResult", "capture_impact"]


@dataclass(frozen=True)
class ImpactResult:
    """Rates, invariants and impulses just before and just after the capture.

    ``invariants_*`` are ``[T, P_x, P_y, L_z]`` of robot + load (see
    :meth:`Model.invariants`). ``hand_impulses`` are what the target gives each gripping
    hand, ``target_impulse`` what the hands give the target (its linear part is minus the
    hands' sum: momentum is conserved).
    """

    q: np.ndarray  # (n,) pose at impact
    qd_pre: np.ndarray  # (n,)
    ql_dot_pre: np.ndarray  # (3,)
    qfd: np.ndarray  # (n_f,) post-impact independent rates (the robot's partition)
    qd_post: np.ndarray  # (n,)
    ql_dot_post: np.ndarray  # (3,)
    invariants_pre: np.ndarray  # (4,)
    invariants_post: np.ndarray  # (4,)
    hand_impulses: np.ndarray  # (g, 3) on each gripping hand [N s, N s, N m s] (world; the moment about the hand)
    target_impulse: np.ndarray  # (3,) on the target [N s, N s, N m s] (world; the moment about its mass centre)

    @property
    def energy_loss(self) -> float:
        """Kinetic energy dissipated by the plastic impact [J] (>= 0)."""
        return float(self.invariants_pre[0] - self.invariants_post[0])

    @property
    def energy_loss_fraction(self) -> float:
        return self.energy_loss / float(self.invariants_pre[0]) if self.invariants_pre[0] > 0 else 0.0


def capture_impact(model: PlanarModel, q, qd_pre, ql_dot_pre) -> ImpactResult:
    """Apply eq. 15 at pose ``q`` (on the weld manifold).

    Parameters
    ----------
    model : PlanarModel
    q : (n,) array
        Robot pose at contact; the load pose is the one the left weld implies.
    qd_pre : (n,) array
        Robot rates just before contact (zeros in the paper).
    ql_dot_pre : (3,) array
        Load rates just before contact [m/s, m/s, rad/s].
    """
    q = np.asarray(q, dtype=float)
    qd_pre = np.asarray(qd_pre, dtype=float)
    ql_dot_pre = np.asarray(ql_dot_pre, dtype=float)
    qd_post, ql_dot_post = model.impact_full(q, qd_pre, ql_dot_pre)
    # The hands' impulses: M (qd+ - qd-) = J^T Lambda (the base takes no other impulse).
    hands = np.linalg.lstsq(model.J(q).T, model.M(q) @ (qd_post - qd_pre), rcond=None)[0]
    robot = model.robot
    M_l = np.array([robot.target_mass, robot.target_mass, robot.target_inertia])
    return ImpactResult(
        q=q, qd_pre=qd_pre, ql_dot_pre=ql_dot_pre, qfd=qd_post[list(model.independent)], qd_post=qd_post,
        ql_dot_post=ql_dot_post, invariants_pre=model.open_invariants(q, qd_pre, ql_dot_pre),
        invariants_post=model.open_invariants(q, qd_post, ql_dot_post), hand_impulses=hands.reshape(-1, 3),
        target_impulse=M_l * (ql_dot_post - ql_dot_pre),
    )  # fmt: skip
