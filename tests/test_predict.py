"""The target's predicted free motion (capture_ctrl.predict) against closed forms, the
invariants of a torque-free body and an independent integration (rotation matrices and the
angular velocity by Euler's equations, classical RK4: no code shared with the predictor)."""

from __future__ import annotations

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl.errors import ConfigError
from capture_ctrl.predict import free_motion, predict_target
from capture_ctrl.robot3d import quat_from_matrix, rpy_matrix

#: An asymmetric body spun near its intermediate axis (it flips over: the hardest case).
I_ASYM = np.array([[30.0, 1.5, -0.8], [1.5, 45.0, 0.6], [-0.8, 0.6, 60.0]])
OMEGA_ASYM = np.array([0.02, 0.6, 0.03])


def hat(w: np.ndarray) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def rk4_rotation(R0: np.ndarray, w0: np.ndarray, J: np.ndarray, T: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """R(T), omega(T) by RK4 on dR/dt = R hat(w), J dw/dt = (J w) x w, n steps (negative T: backwards)."""
    J_inv = np.linalg.inv(J)

    def f(R, w):
        return R @ hat(w), J_inv @ np.cross(J @ w, w)

    h, R, w = T / n, R0.copy(), w0.copy()
    for _ in range(n):
        k1 = f(R, w)
        k2 = f(R + h / 2 * k1[0], w + h / 2 * k1[1])
        k3 = f(R + h / 2 * k2[0], w + h / 2 * k2[1])
        k4 = f(R + h * k3[0], w + h * k3[1])
        R = R + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w = w + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return R, w


def rotation_angle(A: np.ndarray, B: np.ndarray) -> float:
    """The angle between two rotations, from |A - B|_F = 2 sqrt(2) sin(angle / 2) (exact near 0)."""
    return float(2 * np.arcsin(min(np.linalg.norm(A - B) / (2 * np.sqrt(2)), 1.0)))


def test_a_planar_target_moves_uniformly_in_closed_form():
    t = np.linspace(-3.0, 5.0, 17)
    m = free_motion([0.3, 4.1], [-0.4, -0.2], 0.1, -0.3, 12.0, 5.5, t)
    np.testing.assert_array_equal(m.position, np.column_stack([0.3 - 0.4 * t, 4.1 - 0.2 * t]))
    np.testing.assert_array_equal(m.attitude, 0.1 - 0.3 * t)
    mom = m.momentum()
    assert np.ptp(mom, axis=0).max() <= 1e-14 * np.abs(mom).max()
    assert np.ptp(m.energy()) <= 1e-15 * m.energy()[0]


def test_the_paper_target_before_contact():
    config = cc.Config.preset("paper")
    cap = config.capture
    m = predict_target(config, [-2.0, 0.0])
    assert m.position[1].tolist() == [cap.x_l, cap.y_l] and m.attitude[1] == cap.th_l
    np.testing.assert_allclose(m.position[0], [cap.x_l + 2 * 0.4, cap.y_l + 2 * 0.2], rtol=0, atol=1e-15)
    assert m.attitude[0] == pytest.approx(cap.th_l + 2 * 0.3, abs=1e-15)
    assert m.mass == config.robot.target_mass
    other = predict_target(config, [0.0], mass=2 * m.mass, inertia=3.0)
    assert other.mass == 2 * m.mass and other.inertia[0, 0] == 3.0


def test_an_axisymmetric_tumbler_against_its_closed_form():
    """I = diag(I1, I1, I3): R(t) = Rot(L_w, |L| t / I1) R0 Rot(e3, lambda t), lambda =
    omega_3 (I1 - I3) / I1, and the body rate precesses about e3."""
    I1, I3 = 40.0, 15.0
    J = np.diag([I1, I1, I3])
    R0, w0 = rpy_matrix([0.3, -0.2, 1.1]), np.array([0.2, -0.1, 0.7])
    t = np.linspace(-30.0, 30.0, 61)
    m = free_motion(np.zeros(3), np.zeros(3), quat_from_matrix(R0), w0, 100.0, J, t)
    L_w = R0 @ J @ w0
    lam = w0[2] * (I1 - I3) / I1
    from scipy.spatial.transform import Rotation

    for k, tk in enumerate(t):
        R = Rotation.from_rotvec(L_w / I1 * tk).as_matrix() @ R0 @ Rotation.from_rotvec([0, 0, lam * tk]).as_matrix()
        assert rotation_angle(m.rotation()[k], R) <= 1e-11, tk


@pytest.mark.parametrize("T", [20.0, -20.0])
def test_an_asymmetric_tumbler_keeps_its_invariants_and_matches_an_independent_integration(T):
    R0 = rpy_matrix([0.4, 0.1, -0.7])
    p0, v0 = np.array([1.0, -2.0, 3.0]), np.array([0.05, -0.02, 0.01])
    t = np.linspace(0.0, T, 401)
    m = free_motion(p0, v0, quat_from_matrix(R0), OMEGA_ASYM, 250.0, I_ASYM, t)
    mom, E = m.momentum(), m.energy()
    assert np.abs(mom - mom[0]).max() <= 1e-14 * np.abs(mom[0]).max()  # the issue asks 1e-12
    assert np.abs(E - E[0]).max() <= 1e-14 * E[0]
    assert abs(E[0] - 0.5 * (250.0 * v0 @ v0 + OMEGA_ASYM @ I_ASYM @ OMEGA_ASYM)) <= 1e-15 * E[0]
    R_ref, w_ref = rk4_rotation(R0, OMEGA_ASYM, I_ASYM, T, 10_000)  # its own error: about 2e-13 rad
    assert rotation_angle(m.rotation()[-1], R_ref) <= 2e-12
    np.testing.assert_allclose(m.omega[-1], w_ref, rtol=0, atol=1e-13 * np.abs(w_ref).max())


def test_the_intermediate_axis_flips_within_the_horizon():
    """The prediction follows the tumble (the body rate's y component changes sign), not a
    linearisation about the initial spin."""
    m = free_motion(np.zeros(3), np.zeros(3), [0, 0, 0, 1], OMEGA_ASYM, 1.0, I_ASYM, np.linspace(0, 60, 601))
    assert m.omega[:, 1].min() < 0 < m.omega[:, 1].max()


def test_backwards_then_forwards_returns_to_the_state():
    q0 = quat_from_matrix(rpy_matrix([0.2, 0.5, -0.3]))
    back = free_motion(np.zeros(3), np.zeros(3), q0, OMEGA_ASYM, 1.0, I_ASYM, [-15.0])
    again = free_motion(np.zeros(3), np.zeros(3), back.attitude[0], back.omega[0], 1.0, I_ASYM, [15.0])
    assert rotation_angle(again.rotation()[0], rpy_matrix([0.2, 0.5, -0.3])) <= 1e-11
    np.testing.assert_allclose(again.omega[0], OMEGA_ASYM, rtol=0, atol=1e-12)


def test_a_spatial_config_predicts_from_its_capture():
    config = cc.load_config("spatial-dual")
    cap = config.capture
    m = predict_target(config, [-1.0, 0.0, 1.0])
    np.testing.assert_allclose(m.twist()[1], cap.target_twist, rtol=0, atol=1e-14)
    np.testing.assert_allclose(m.position[1], cap.target.xyz, rtol=0, atol=0)
    assert rotation_angle(m.rotation()[1], rpy_matrix(cap.target.rpy)) <= 1e-15
    assert np.ptp(m.energy()) <= 1e-13 * m.energy()[0]


@pytest.mark.parametrize(
    ("args", "match"),
    [((np.zeros(3), np.zeros(3), [0, 0, 0, 1], np.zeros(3), -1.0, np.eye(3), [1.0]), "mass = -1 kg"),
     ((np.zeros(3), np.zeros(3), [0, 0, 0, 1], np.zeros(3), 1.0, np.diag([1.0, 1.0, 0.0]), [1.0]), "positive definite"),
     ((np.zeros(2), np.zeros(2), 0.0, 0.0, 1.0, 1.0, [np.nan]), "finite seconds")],
)  # fmt: skip
def test_a_non_physical_body_or_time_is_refused(args, match):
    with pytest.raises(ConfigError, match=match):
        free_motion(*args)
