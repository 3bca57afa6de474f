"""H-infinity design, RFNN, torque distribution and the closed loop (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest
import reference as ref
from conftest import assert_close, random_qf_near_capture

import capture_ctrl as cc
from capture_ctrl.controller import Controller, law_settings
from capture_ctrl.hinf import design_hinf
from capture_ctrl.rfnn import RFNN, DenseRFNN, bind_kernel, memberships
from capture_ctrl.simulate import simulate
from capture_ctrl.trajectory import Reference


def test_printed_hinf_values_have_no_riccati_solution():
    c = cc.Config.preset("paper").controller
    with pytest.raises(cc.RiccatiError) as info:
        design_hinf(c.K_p, c.K_v, c.Q, c.Gamma, c.omega)
    msg = str(info.value)
    assert "Hamiltonian has 12 eigenvalues on the imaginary axis" in msg
    assert "omega = 0.05" in msg and "= -390 I" in msg and "Gamma_ii < 2 omega^2 = 0.005" in msg
    assert "sufficient" in msg


def test_riccati_solvability_is_decided_by_the_hamiltonian_not_the_sufficient_condition():
    """omega = 0.5, Gamma = 0.51 I breaks 2 Gamma^-1 > omega^-2 I and still has a stabilising P > 0."""
    c = cc.Config.preset("corrected").controller
    d = design_hinf(c.K_p, c.K_v, c.Q, [0.51] * 6, 0.5)
    A, B = d.A, d.B
    S = np.eye(6) / 0.5**2 - 2 * np.eye(6) / 0.51  # indefinite weight of eq. 39, written out here
    res = d.P @ A + A.T @ d.P + d.P @ B @ S @ B.T @ d.P + 12 * np.eye(12)
    assert np.abs(res).max() < 1e-9
    assert np.linalg.eigvalsh(d.P).min() == pytest.approx(4.29, abs=0.01)
    assert np.linalg.eigvals(A + B @ S @ B.T @ d.P).real.max() < 0  # stabilising


@pytest.mark.parametrize("Gamma", [[0.5] * 6, [0.5] * 3 + [0.2] * 3])
def test_the_boundary_gamma_equal_2_omega_squared_is_solvable(Gamma):
    """Issue 23, C15: there eq. 39 loses its quadratic term (a Lyapunov equation where all
    Gamma_ii = 2 omega^2); the solution is checked against scipy's Lyapunov solver."""
    c = cc.Config.preset("corrected").controller
    d = design_hinf(c.K_p, c.K_v, c.Q, Gamma, 0.5)
    S = np.diag(1 / 0.5**2 - 2 / np.asarray(Gamma))
    res = d.P @ d.A + d.A.T @ d.P + d.P @ d.B @ S @ d.B.T @ d.P + 12 * np.eye(12)
    assert np.abs(res).max() < 1e-9 and np.linalg.eigvalsh(d.P).min() > 0
    if len(set(Gamma)) == 1:
        import scipy.linalg

        P_lyap = scipy.linalg.solve_continuous_lyapunov(d.A.T, -12 * np.eye(12))
        assert_close(d.P, P_lyap, rtol=1e-10, atol=1e-10, what="P at the boundary")
        assert np.linalg.eigvalsh(d.P).min() == pytest.approx(3.51, abs=0.01)


@pytest.mark.parametrize("preset", ["corrected", "gamma-reduced"])
def test_corrected_presets_solve_eq_39(preset):
    c = cc.Config.preset(preset).controller
    d = design_hinf(c.K_p, c.K_v, c.Q, c.Gamma, c.omega)
    A = np.block([[np.zeros((6, 6)), np.eye(6)], [-np.eye(6) * c.K_p[0], -np.eye(6) * c.K_v[0]]])
    B = np.vstack([np.zeros((6, 6)), np.eye(6)])
    S = np.eye(6) / c.omega**2 - 2 * np.diag(1 / np.array(c.Gamma))
    res = d.P @ A + A.T @ d.P + d.P @ B @ S @ B.T @ d.P + 12 * np.eye(12)
    assert np.abs(res).max() < 1e-9
    assert np.linalg.eigvalsh(d.P).min() > 0
    # closed loop of eq. 37 with mu: A - B Gamma^-1 B^T P is Hurwitz
    assert np.linalg.eigvals(A - B @ d.gain).real.max() < 0


def test_paper_config_stops_with_the_riccati_message():
    with pytest.raises(cc.RiccatiError, match="eq. 39 has no stabilising positive definite solution"):
        simulate(cc.Config.preset("paper").with_changes({"simulation": {"t_end": 2.5}}))


def _weld_qs(n=10, seed=0):
    rng = np.random.default_rng(seed)
    P = cc.Params.paper()
    sys = ref.build(P)
    from capture_ctrl.capture import capture_pose

    q_cap = capture_pose(P, cc.Config().capture).q
    out = []
    while len(out) < n:
        try:
            out.append(ref.weld_state(sys, P, random_qf_near_capture(rng, q_cap))[:9])
        except cc.UnreachablePoseError:
            pass
    return out


def distribute(model, tau_bar, Omega, E):
    """The generated control law with only W^T Phi = tau_bar (M_X = H_X = 0, no mu): eq. 25, 47."""
    z = np.zeros(6)
    settings = law_settings(z, z, 1.0, False, E)
    return model.fn("control_law")(np.zeros(36), np.zeros(36), Omega.ravel(order="F"), z, np.zeros(12), z,
                                   tau_bar, settings)[0]  # fmt: skip


def test_distribution_realises_tau_bar_with_least_weighted_norm(model):
    rng = np.random.default_rng(3)
    for q in _weld_qs():
        tau_bar = rng.normal(scale=100, size=6)
        E = rng.uniform(0.2, 5.0, size=6)
        tau = distribute(model, tau_bar, model.Omega(q), E)
        assert_close(model.U(q) @ tau, tau_bar, rtol=1e-9, atol=1e-9, what="U tau = tau_bar")
        # independent: minimise tau^T E^-1 tau s.t. Omega tau = b via the pseudo-inverse of Omega E^1/2
        Om = model.Omega(q)
        ref_arms = np.sqrt(E) * (np.linalg.pinv(Om * np.sqrt(E)) @ tau_bar[3:])
        assert_close(tau[3:], ref_arms, rtol=1e-9, atol=1e-9, what="weighted minimum norm")
        null = np.linalg.svd(Om)[2][3:]
        for v in null:
            other = tau[3:] + 0.1 * v
            assert other @ (other / E) > tau[3:] @ (tau[3:] / E)


def _kernel(model):
    return bind_kernel(model.library)


@pytest.mark.parametrize(
    "m,recurrence,leakage,max_norm,steps",
    [(6, 0.0, 0.0, 0.0, 40), (6, 0.3, 0.5, 0.0, 40), (8, -0.2, 0.0, 0.0, 40), (6, 0.0, 0.0, 0.05, 60),
     (5, 0.1, 400.0, 0.0, 200)],  # the last one prunes (decay 0.6 per step) and compacts
)  # fmt: skip
def test_dual_rfnn_equals_dense(model, m, recurrence, leakage, max_norm, steps):
    args = (m, [-0.5, 0.0, 0.5], [0.5] * 3, 6, 0.01)
    fast = RFNN(*args, kernel=_kernel(model), recurrence=recurrence, leakage=leakage, max_norm=max_norm, capacity=8)
    dense = DenseRFNN(*args, recurrence=recurrence, leakage=leakage, max_norm=max_norm)
    rng = np.random.default_rng(m)
    for _ in range(steps):
        x = rng.normal(scale=0.4, size=m)
        mu_f, mu_d = fast.memberships(x), dense.memberships(x)
        assert np.array_equal(mu_f, mu_d)
        out_d = dense.output(mu_d)
        out_f = fast.output(mu_f)
        assert_close(out_f, out_d, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(out_d).max()), what="W^T Phi")
        g = rng.normal(size=6)
        fast.update(mu_f, g, 1e-3, out=out_f)
        dense.update(mu_d, g, 1e-3)
        assert fast.weight_norm() == pytest.approx(dense.weight_norm(), rel=1e-9)
    assert fast.weight_norm_exact() == pytest.approx(dense.weight_norm(), rel=1e-9)
    if max_norm:
        assert dense.weight_norm() <= max_norm * (1 + 1e-12)
    if leakage > 100:
        assert fast.n_terms < 100  # old terms were dropped


@pytest.mark.slow
def test_dual_rfnn_equals_dense_full_network(model):
    args = (12, [-0.5, 0.0, 0.5], [0.5] * 3, 6, 0.01)
    fast, dense = RFNN(*args, kernel=_kernel(model)), DenseRFNN(*args)
    assert dense.n_rules == 531441
    rng = np.random.default_rng(12)
    for _ in range(4):
        x = rng.normal(scale=0.3, size=12)
        mu = fast.memberships(x)
        dense.memberships(x)
        out_d = dense.output(mu)
        assert_close(fast.output(mu), out_d, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(out_d).max()), what="full")
        g = rng.normal(size=6)
        fast.update(mu, g, 1e-3)
        dense.update(mu, g, 1e-3)


def test_memberships_follow_eq_19_and_the_recurrence_by_hand():
    """Eq. 19 and the recurrence reading, written out element by element (no shared code)."""
    import math

    a, b, r = [-0.5, 0.0, 0.5], 0.5, 0.3
    net = DenseRFNN(2, a, [b] * 3, 1, 1.0, recurrence=r)
    xs = [[0.1, -0.3], [0.4, 0.2], [-0.7, 0.05]]
    prev = None
    for x in xs:
        got = net.memberships(x)
        for i in range(2):
            for j in range(3):
                u = x[i] + (r * prev[i][j] if prev is not None else 0.0)
                assert got[i, j] == pytest.approx(math.exp(-((u - a[j]) ** 2) / b**2), rel=1e-14)
        prev = got.tolist()
    static = DenseRFNN(2, a, [b] * 3, 1, 1.0)
    static.memberships(xs[0])
    assert np.array_equal(static.memberships(xs[1]), memberships(xs[1], np.array(a), np.full(3, b)))
    assert not np.array_equal(net.memberships(xs[1]), static.memberships(xs[1]))


def _measure(model, q, qfd):
    from capture_ctrl.sensor import Measurement

    return Measurement(q=q, qd=model.qd_full(q, qfd)[0], X=model.X(q), X_dot=model.J_0(q) @ qfd)


def test_controller_sees_only_the_nominal_model(paper_config, model, capture_q):
    ctrl = Controller(paper_config.controller, model, Reference(model.X(capture_q), np.zeros(6)), capture_q)
    q, qfd = capture_q, np.array([0.01, -0.02, 0.03, 0.05, -0.04, 0.02])
    terms = ctrl.step(2.0, _measure(model, q, qfd)).terms
    X_dot = model.J_0(q) @ qfd
    e = model.X(capture_q) - model.X(q)
    v = ctrl.K_v * (-X_dot) + ctrl.K_p * e
    M_hat = 0.8 * model.M_bar_X(q)
    expected = M_hat @ v + 0.8 * model.H_bar_X(q, qfd) @ X_dot
    assert_close(terms.model, expected, rtol=1e-12, atol=1e-12, what="M_X_hat v + H_X_hat X_dot")
    y = np.concatenate([e, -X_dot])
    mu = M_hat @ np.diag(1 / ctrl.hinf.Gamma) @ ctrl.hinf.B.T @ ctrl.hinf.P @ y  # eq. 38
    assert_close(terms.mu, mu, rtol=1e-12, atol=1e-12, what="mu")
    # the first adaptive step stores c = T / Lambda * M_hat^-T B^T P y (eq. 40)
    c = ctrl.dt / ctrl.rfnn.gain * np.linalg.solve(M_hat.T, ctrl.hinf.B.T @ ctrl.hinf.P @ y)
    # so W = Phi c^T, and the network now answers c |Phi|^2 at the same sample
    mu_ = memberships(y, ctrl.rfnn.centres, ctrl.rfnn.widths)
    phi2 = np.prod(np.sum(mu_**2, axis=1))
    assert_close(ctrl.rfnn.output(mu_), c * phi2, rtol=1e-10, atol=1e-14, what="eq. 40 coefficient")


@pytest.fixture(scope="module")
def closed_loops(paper_config):
    out = {}
    for name in ("rfnn-hinf", "no-compensation", "computed-torque-exact"):
        c = paper_config.with_changes({"controller": {"name": name}, "simulation": {"t_end": 12.0}})
        out[name] = simulate(c)
    return out


def test_closed_loop_restores_the_capture_pose(closed_loops):
    for name, r in closed_loops.items():
        e = r.X_d - r.X
        assert np.abs(e[200]).max() > 0.1, name  # disturbed at t = 2 s
        assert np.abs(e[-1]).max() < 2e-3, (name, np.abs(e[-1]).max())
        assert r.closure.max() < 1e-10


def test_plant_is_driven_by_U_tau(closed_loops, model):
    """The recorded inputs realise the controller's tau_bar exactly through U."""
    r = closed_loops["rfnn-hinf"]
    for k in range(210, len(r.t), 97):
        tau_bar = r.u_model[k] + r.u_rfnn[k] + r.u_mu[k]
        # inputs are held: compare at samples that are control instants
        assert_close(model.U(r.q[k]) @ r.tau[k], tau_bar, rtol=1e-9, atol=1e-9, what="U tau")


def test_weight_norm_cap_without_leakage_does_not_underflow():
    """The projection shrinks W every sample; its common factor must not reach zero."""
    c = cc.Config.preset("corrected").with_changes({"controller": {"max_weight_norm": 0.1},
                                                    "simulation": {"t_end": 4.0}})  # fmt: skip
    r = simulate(c)
    assert r.success and np.isfinite(r.w_norm).all()
    assert r.w_norm.max() <= 0.1 * (1 + 1e-12) and r.w_norm[-1] == pytest.approx(0.1)


def test_projected_rfnn_stays_exact_over_many_shrinking_updates(model):
    args = (4, [-0.5, 0.0, 0.5], [0.5] * 3, 3, 1e-6)
    fast = RFNN(*args, kernel=_kernel(model), max_norm=1e-3, capacity=8)
    dense = DenseRFNN(*args, max_norm=1e-3)
    rng = np.random.default_rng(5)
    for _ in range(1500):  # the common factor shrinks by ~0.5 a step: 1e-450 without renormalisation
        mu = fast.memberships(rng.normal(scale=0.3, size=4))
        g = rng.normal(size=3) * 1e3
        fast.update(mu, g, 1e-3)
        dense.update(mu, g, 1e-3)
    assert np.isfinite(fast.weight_norm_exact())
    assert fast.weight_norm_exact() == pytest.approx(dense.weight_norm(), rel=1e-9)
    assert_close(fast.output(mu), dense.output(mu), rtol=1e-9, atol=1e-15, what="W^T Phi after 1500 projections")
