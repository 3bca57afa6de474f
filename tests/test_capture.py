"""Capture pose, impact map and free motion (issue 3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import reference as ref
from conftest import assert_close, rk4_projected

import capture_ctrl as cc
from capture_ctrl.capture import capture_pose
from capture_ctrl.impact import capture_impact
from capture_ctrl.results import SimResult
from capture_ctrl.simulate import simulate


def test_capture_pose_closes_both_welds_and_matches_model_md(paper_config, model, capture_q):
    P = paper_config.params
    sys = ref.build(P)
    q12 = np.concatenate([capture_q, paper_config.capture.load_pose])
    assert np.abs(ref.weld_residual(sys, P, q12)).max() < 1e-12
    # model.md: near (120, -60, -60) and (60, 60, 60) deg, elbows outward.
    assert_close(np.degrees(capture_q[3:]), [120, -60, -60, 60, 60, 60], rtol=0, atol=0.2, what="joint angles")


def test_inward_elbows_are_the_other_branch(paper_config):
    c = paper_config.with_changes({"capture": {"elbow": {"left": "inward", "right": "inward"}}})
    q = capture_pose(c.robot, c.capture).q
    assert q[4] > 0 and q[7] < 0


@pytest.mark.parametrize(
    "changes,match",
    [
        ({"capture": {"y_l": 9.0}}, r"left arm cannot reach its touch point: shoulder-to-wrist distance .* outside"),
        ({"robot": {"l4": 0.5, "l5": 0.5}}, r"right arm cannot reach"),
    ],
)
def test_unreachable_pose_names_the_arm(paper_config, changes, match):
    c = paper_config.with_changes(changes)
    with pytest.raises(cc.UnreachablePoseError, match=match):
        capture_pose(c.params, c.capture)


def test_stretched_arm_is_singular():
    from capture_ctrl.capture import arm_ik

    with pytest.raises(cc.UnreachablePoseError, match=r"left arm would be singular.*stretched"):
        arm_ik("left", np.zeros(2), 0.0, np.array([4.5, 0.0]), 0.0, (2.0, 2.0, 0.5), -1.0)


def _impact_cases(model, capture_q, n=6, seed=0):
    rng = np.random.default_rng(seed)
    yield capture_q, np.zeros(9), np.array([-0.4, -0.2, -0.3])
    for _ in range(n):
        yield capture_q, rng.normal(scale=0.2, size=9), rng.normal(scale=0.5, size=3)


def test_impact_conserves_momentum_and_dissipates_energy(model, capture_q):
    for q, qd_pre, ql_pre in _impact_cases(model, capture_q):
        r = capture_impact(model, q, qd_pre, ql_pre)
        pre, post = r.invariants_pre, r.invariants_post
        scale = np.abs(pre[1:]).max()
        assert_close(post[1:], pre[1:], rtol=1e-10, atol=1e-10 * scale, what="momentum across the impact")
        assert r.energy_loss >= -1e-12 * pre[0]


def test_impact_momentum_from_pinocchio(model, capture_q, paper_config):
    """Momentum computed by Pinocchio (CCRBA) of the 12-coordinate system, not by the model."""
    import pinocchio as pin

    P = paper_config.params
    sys = ref.build(P)
    r = capture_impact(model, capture_q, np.zeros(9), np.array([-0.4, -0.2, -0.3]))
    q12 = np.concatenate([capture_q, paper_config.capture.load_pose])

    def momentum(v):
        pin.computeCentroidalMomentum(sys.model, sys.data, q12, v)
        h = sys.data.hg
        com = pin.centerOfMass(sys.model, sys.data, q12)
        m = sum(i.mass for i in sys.model.inertias)
        lin = h.linear[:2]
        ang = h.angular[2] + m * (com[0] * lin[1] / m - com[1] * lin[0] / m)
        return np.array([*lin, ang])

    before = momentum(np.concatenate([np.zeros(9), [-0.4, -0.2, -0.3]]))
    after = momentum(np.concatenate([r.qd_post, r.ql_dot_post]))
    assert_close(after, before, rtol=1e-10, atol=1e-10, what="Pinocchio momentum")
    assert_close(r.invariants_pre[1:], before, rtol=1e-10, atol=1e-10, what="model vs Pinocchio momentum")


def test_impact_equals_plastic_projection(model, capture_q, paper_config):
    """qfd(+) = (T^T M T)^-1 T^T M v(-): the velocity closest to v(-) in the kinetic metric."""
    P = paper_config.params
    sys = ref.build(P)
    q12 = np.concatenate([capture_q, paper_config.capture.load_pose])
    pr = ref.projection(sys, q12, np.zeros(6))
    M = ref.mass_matrix(sys, q12)
    for q, qd_pre, ql_pre in _impact_cases(model, capture_q, seed=1):
        v_pre = np.concatenate([qd_pre, ql_pre])
        expected = np.linalg.solve(pr.M_bar, pr.T.T @ M @ v_pre)
        assert_close(model.impact(q, qd_pre, ql_pre), expected, rtol=1e-9, atol=1e-12, what="impact vs projection")


@pytest.fixture(scope="module")
def free_run(paper_config):
    c = paper_config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 2.0}})
    return simulate(c)


def test_free_motion_conserves_energy_momenta_and_closure(free_run):
    inv = free_run.invariants
    for k, what in enumerate(["energy", "P_x", "P_y", "L_z"]):
        assert_close(inv[:, k], np.full(len(inv), inv[0, k]), rtol=1e-8, atol=0, what=what)
    assert free_run.closure.max() < 1e-10
    assert np.abs(free_run.tau).max() == 0


def test_free_motion_state_is_sampled_at_100_hz_with_exact_end(free_run, paper_config):
    c = paper_config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 0.1234}})
    r = simulate(c)
    assert r.t[-1] == pytest.approx(0.1234, abs=1e-15)
    assert np.allclose(np.diff(r.t[:-1]), 0.01)
    assert len(free_run.t) == 201 and free_run.t[-1] == 2.0
    for name, shape in [("q", 9), ("qd", 9), ("X", 6), ("tau", 9)]:
        assert getattr(free_run, name).shape == (201, shape)


def test_free_motion_against_independent_integrator(free_run, paper_config, model):
    """scipy's DOP853 on the Pinocchio projection dynamics reaches the same 2 s state."""
    from scipy.integrate import solve_ivp

    P = paper_config.params
    sys = ref.build(P)

    def rhs(_, y):
        q12 = ref.weld_state(sys, P, y[:6])
        pr = ref.projection(sys, q12, y[6:])
        return np.concatenate([y[6:], np.linalg.solve(pr.M_bar, -pr.h_bar)])

    y0 = np.concatenate([free_run.q[0, :6], free_run.qd[0, :6]])
    sol = solve_ivp(rhs, (0, 0.5), y0, method="DOP853", rtol=1e-10, atol=1e-12)
    k = int(np.argmin(np.abs(free_run.t - 0.5)))
    assert_close(free_run.q[k, :6], sol.y[:6, -1], rtol=0, atol=1e-8, what="q_f(0.5 s)")


def test_result_round_trip_is_bit_identical(free_run, tmp_path):
    for name in ("r.npz", "r.csv"):
        path = free_run.save(tmp_path / name)
        back = SimResult.load(path)
        for k, a in free_run.arrays().items():
            assert np.array_equal(getattr(back, k), a), (name, k)
        assert back.meta == free_run.meta
    with pytest.raises(cc.ConfigError, match="exists; pass force=True"):
        free_run.save(tmp_path / "r.npz")


def test_meta_records_provenance(free_run, model):
    m = free_run.meta
    assert m["library_hash"] == model.hash and m["status"] == "complete"
    assert m["params"]["m0"] == 200 and "controller" in m["config"]
    assert 0 < m["impact"]["energy_loss_fraction"] < 1
    assert math.isclose(m["config"]["simulation"]["t_end"], 2.0)


def test_ill_conditioned_state_stops_with_time_and_quantity(paper_config):
    """The plant's guard measures the closed chain itself (its weld Jacobian) and names the arms."""
    c = paper_config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 1.0, "max_condition": 2.0}})
    with pytest.raises(cc.SingularConfigurationError, match=r"t = 0.0000 s: the welds are not independent: the weld "
                       r"Jacobian A_w has condition number \d\.\d+ > simulation.max_condition = 2; nearest to "
                       r"singular: arm '(left|right)'") as info:  # fmt: skip
        simulate(c)
    partial = info.value.result
    assert partial.meta["status"] == "incomplete" and "A_w" in partial.meta["message"]


def test_diverging_state_stops_and_keeps_the_partial_result(paper_config):
    c = paper_config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 2.0, "max_rate": 0.2}})
    with pytest.raises(cc.DivergenceError, match=r"t = \d\.\d+ s: \|qd\[\d\]\| = .* exceeds simulation.max_rate = 0.2"):
        simulate(c)


def test_generated_step_equals_the_straightforward_path(model, capture_q):
    """One generated call (RK4 + projection) vs RK4 in NumPy on the public accel and projections."""
    rng = np.random.default_rng(7)
    x = np.concatenate([capture_q, model.qd_full(capture_q, rng.normal(scale=0.1, size=6))[0]])
    tau, h = rng.normal(scale=20, size=9), 1e-3
    assert_close(model.step(x, tau, h), rk4_projected(model, x, lambda q, v: tau, h), rtol=1e-12, atol=1e-12,
                 what="step")  # fmt: skip


def test_inverse_kinematics_returns_wrapped_angles():
    """Issue 23, mutant: unwrapped IK angles. Poses whose raw angles pass +-pi."""
    from capture_ctrl.capture import arm_ik, arm_ik_numeric

    for th0 in (-3.0, 3.0, 2.5):
        shoulder, hand, phi_hand = np.array([0.0, 0.0]), np.array([-2.0, -1.5]), -2.9
        closed = arm_ik("left", shoulder, th0, hand, phi_hand, (2.0, 2.0, 0.5), 1.0)
        numeric = arm_ik_numeric("left", shoulder, th0, hand, phi_hand, [2.0, 2.0, 0.5], [0.3, 1.0, 0.5])
        for angles in (closed, numeric):
            assert np.all(angles > -math.pi) and np.all(angles <= math.pi), (th0, angles)
            phi = th0 + np.cumsum(angles)  # and it still reaches: tip and orientation
            tip = shoulder + [2.0, 2.0, 0.5] @ np.array([np.cos(phi), np.sin(phi)]).T
            assert np.allclose(tip, hand, atol=1e-9)
            assert math.isclose(math.remainder(phi[-1] - phi_hand, 2 * math.pi), 0.0, abs_tol=1e-9)
