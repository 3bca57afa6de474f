"""Uncertainty scenarios: each model differs from the plant in the way it says (issue 9)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_close, rk4_projected

import capture_ctrl as cc
from capture_ctrl.config import SCENARIOS, load_config
from capture_ctrl.simulate import prepare
from capture_ctrl.trajectory import Reference


def test_every_scenario_is_a_named_config():
    for name in SCENARIOS:
        if name != "paper":  # `--config paper` is the printed preset; `--scenario paper` changes nothing
            assert load_config(name).controller.omega == 0.5  # on top of the default (corrected) preset
    assert cc.Config.preset("corrected").with_scenario("paper") == cc.Config.preset("corrected")
    both = cc.Config.preset("corrected").with_scenario("unknown-target+disturbed")
    assert both.scenario.model_m_l_factor == 0.5 and both.scenario.bias == (2.0, -1.0, 1.5)


def test_unknown_target_nominal_model_differs_from_the_plant(model, capture_q):
    c = load_config("unknown-target")
    sc = prepare(c, model)
    ctrl = sc.controller
    assert ctrl.model.robot.target_mass == 25.0 and ctrl.model.robot.target_inertia == 10.0 and ctrl.scale == 1.0
    assert ctrl.model.library is model.library  # same build, other runtime parameters
    M_true, M_hat = sc.model.M_bar_X(capture_q), ctrl.model.M_bar_X(capture_q)
    assert np.abs(M_hat - M_true).max() > 0.05 * np.abs(M_true).max()
    # mass-matrix difference is linear in m_l, I_l: check against the parameter derivative
    P = c.params
    dm = model.with_params(P.replace(m_l=P.m_l + 1)).M_bar(capture_q) - model.with_params(P).M_bar(capture_q)
    dI = model.with_params(P.replace(I_l=P.I_l + 1)).M_bar(capture_q) - model.with_params(P).M_bar(capture_q)
    assert_close(ctrl.model.M_bar(capture_q) - model.with_params(P).M_bar(capture_q), -25 * dm - 10 * dI,
                 rtol=1e-9, atol=1e-9, what="M_bar(halved load) - M_bar(true)")  # fmt: skip


def test_controller_measures_the_true_plant_not_its_model(model, capture_q):
    """With a wrong grip offset in the controller's model, its model's X differs from the
    plant's; the measurement the controller receives is the plant's."""
    c = load_config("unknown-target").with_changes({"scenario": {"model_d_L_factor": 0.5}})
    sc = prepare(c, model)
    x = np.concatenate([capture_q, np.zeros(9)])
    X_true = sc.plant.outputs(x)[0].copy()
    X_model = sc.controller.model.X(capture_q)
    assert np.abs(X_true - X_model).max() > 0.1  # the load pose through a 0.25 m shorter grip
    assert np.array_equal(X_true, model.X(capture_q))
    y = sc.sensor.measure(x[:9], x[9:], *sc.plant.outputs(x)[:2])
    assert np.array_equal(y.X, X_true)


def test_disturbance_forces_are_in_the_plant_only(model, capture_q):
    c = load_config("disturbed")
    d = c.scenario.disturbance()
    rng = np.random.default_rng(0)
    qfd = rng.normal(scale=0.2, size=6)
    qd, _ = model.qd_full(capture_q, qfd)
    w = qd[3:]
    expected = np.concatenate([[2.0, -1.0, 1.5], -2.0 * w - 1.0 * np.tanh(w / 0.01)])
    assert_close(model.disturbance(qd, d), expected, rtol=1e-12, atol=1e-12, what="tau_d")
    # the plant's step integrates accel(tau + tau_d) ...
    x, tau, h = np.concatenate([capture_q, qd]), rng.normal(scale=10, size=9), 1e-3
    expected = rk4_projected(model, x, lambda q, v: tau + model.disturbance(v, d), h)
    assert_close(model.step(x, tau, h, d), expected, rtol=1e-12, atol=1e-12, what="disturbed step")
    assert np.abs(model.step(x, tau, h, d) - model.step(x, tau, h)).max() > 1e-9
    # ... while the controller computes the same input with or without it
    from capture_ctrl.sensor import Measurement

    plain, dist = prepare(cc.Config.preset("corrected"), model).controller, prepare(c, model).controller
    y = Measurement(q=capture_q, qd=qd, X=model.X(capture_q), X_dot=model.J_0(capture_q) @ qfd)
    assert np.array_equal(plain.step(2.0, y).tau, dist.step(2.0, y).tau)


def test_tracking_reference_derivatives_match_finite_differences():
    ref = Reference(np.arange(6.0), np.array([0, 0, 0, 0.2, -0.2, 0.15]), t0=2.0, T=6.0)
    assert np.array_equal(ref(0.0)[0], np.arange(6.0)) and np.allclose(ref(9.0)[0] - np.arange(6.0), ref.move)
    h = 1e-5
    for t in np.linspace(2.1, 7.9, 13):
        X, V, A = ref(t)
        assert_close(V, (ref(t + h)[0] - ref(t - h)[0]) / (2 * h), rtol=1e-6, atol=1e-9, what="X_d_dot")
        assert_close(A, (ref(t + h)[1] - ref(t - h)[1]) / (2 * h), rtol=1e-6, atol=1e-8, what="X_d_ddot")
    for t in (2.0, 8.0):  # rest to rest
        assert np.abs(ref(t)[1]).max() < 1e-12 and np.abs(ref(t)[2]).max() < 1e-12


def test_tracking_run_follows_the_moving_reference(model):
    c = load_config("tracking").with_changes(
        {"controller": {"name": "computed-torque-exact"}, "simulation": {"t_end": 14.0}}
    )
    r = cc.simulate(c, model)
    assert np.abs(r.X_d[-1] - r.X_d[0] - np.array([0, 0, 0, 0.2, -0.2, 0.15])).max() < 1e-12
    assert np.abs(r.X_d[-1] - r.X[-1]).max() < 1e-3


@pytest.mark.parametrize("seed,same", [(1, True), (2, False)])
def test_noise_is_seeded(model, seed, same):
    base = load_config("noisy").with_changes({"controller": {"name": "no-compensation"}, "simulation": {"t_end": 2.5}})
    a = cc.simulate(base, model)
    b = cc.simulate(base.with_changes({"scenario": {"noise_seed": seed}}), model)
    assert np.array_equal(a.tau, b.tau) == same
    quiet = cc.simulate(cc.Config.preset("corrected").with_changes({"controller": {"name": "no-compensation"},
                                                            "simulation": {"t_end": 2.5}}), model)  # fmt: skip
    assert not np.array_equal(a.tau, quiet.tau)
