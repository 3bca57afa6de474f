"""The identification regressor (issue 17, first part): exact, and refused when it cannot identify."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_close

import capture_ctrl as cc
from capture_ctrl.capture import capture_pose
from capture_ctrl.identify import IdentificationError, RecursiveLS, estimate, regressor_rows, truth
from capture_ctrl.simulate import identify


def _theta(robot):
    t = truth(robot)
    m, cx, cy = t["m_l"], t["c_x"], t["c_y"]
    return np.array([m, m * cx, m * cy, t["I_l"] + m * (cx**2 + cy**2)])


@pytest.mark.parametrize("name", ["paper", "asymmetric", "single-arm"])
def test_regressor_equals_the_compiled_momentum_and_energy(name):

    cfg = cc.Config.from_toml(Path(__file__).resolve().parents[1] / "robots" / f"{name}.toml")
    rng = np.random.default_rng(3)
    for _ in range(5):
        robot = cfg.robot.with_target(rng.uniform(10, 200), rng.uniform(2, 80))
        model = cc.load_model(robot)
        q = capture_pose(robot, cfg.capture).q
        qfd = rng.normal(size=model.n_f)
        qd, _ = model.qd_full(q, qfd)
        Y, b = model.fn("id_regressor")(q, qd, model.p)
        inv = model.invariants(q, qfd)  # [T, P_x, P_y, L_z], independent of the regressor's derivation
        assert_close(Y @ _theta(robot) + b, inv[[1, 2, 3, 0]], rtol=1e-10, atol=1e-10, what=f"Y theta + b ({name})")


def test_noise_free_free_motion_recovers_the_target_exactly():
    for m_l, I_l in [(50.0, 20.0), (12.0, 3.0), (180.0, 70.0)]:
        changes = {"load": {"m_l": m_l, "I_l": I_l, "d_L": 0.35}, "controller": {"name": "none"},
                   "simulation": {"t_end": 2.0}}  # fmt: skip
        c = cc.Config.preset("corrected").with_changes(changes)
        r = cc.simulate(c)
        est = estimate(*regressor_rows(cc.load_model(c.robot), r.q, r.qd))
        t = truth(c.robot)
        assert abs(est.m_l - t["m_l"]) <= 1e-8 * t["m_l"] and abs(est.I_l - t["I_l"]) <= 1e-8 * t["I_l"]
        assert_close(est.c, [t["c_x"], t["c_y"]], rtol=0, atol=1e-8, what="c")


def test_recursive_equals_batch():
    c = cc.Config.preset("corrected").with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 1.0}})
    r = cc.simulate(c)
    Y, b = regressor_rows(cc.load_model(c.robot), r.q, r.qd)
    rls = RecursiveLS(np.ones(4))
    for k in range(len(Y)):
        rls.update(Y[k], b[k])
    theta, _ = rls.solution()
    assert_close(theta, _theta(c.robot), rtol=1e-7, atol=1e-7, what="recursive")


def test_a_target_at_rest_is_refused_with_the_condition_number():
    changes = {"capture": {"x_l_dot": 0.0, "y_l_dot": 0.0, "th_l_dot": 0.0}, "controller": {"name": "none"},
               "simulation": {"t_end": 1.0}}  # fmt: skip
    c = cc.Config.preset("corrected").with_changes(changes)
    r = cc.simulate(c)
    with pytest.raises(IdentificationError, match="does not identify the target: the normal equations have condition"):
        estimate(*regressor_rows(cc.load_model(c.robot), r.q, r.qd))
    with pytest.raises(IdentificationError, match="at least 3"):
        estimate(*regressor_rows(cc.load_model(c.robot), r.q[:2], r.qd[:2]))


def test_identify_command_recovers_held_out_targets_without_noise(tmp_path, capsys):
    import json

    from capture_ctrl import cli

    for i, (m_l, I_l, d_L) in enumerate([(50.0, 20.0, 0.5), (120.0, 45.0, 0.3), (15.0, 4.0, 0.7)]):
        cfg = tmp_path / f"c{i}.toml"
        cc.Config.preset("corrected").with_changes({"load": {"m_l": m_l, "I_l": I_l, "d_L": d_L}}).to_toml(cfg)
        out = tmp_path / f"id{i}.json"
        code = cli.main(["identify", "--config", str(cfg), "--scenario", "unknown-target", "--out", str(out), "-q"])
        assert code == 0, capsys.readouterr().err
        est = json.loads(out.read_text())["estimate"]
        assert abs(est["m_l"] - m_l) <= 1e-6 * m_l and abs(est["I_l"] - I_l) <= 1e-6 * I_l
        assert abs(est["c_x"] - d_L) <= 1e-6
    code = cli.main(["identify", "--window", "0,3", "--out", str(tmp_path / "w.json")])
    err = capsys.readouterr().err
    assert code == 2 and "must satisfy 0 <= T0 < T1 <= t_on" in err and err.count("\n") == 1
    code = cli.main(["identify", "--window", "0,2.0000001", "--out", str(tmp_path / "w.json")])
    err = capsys.readouterr().err  # issue 23, C24: the value as given, not rounded to "2"
    assert code == 2 and "--window 0.0,2.0000001:" in err and "t_on = 2.0 s" in err


def test_three_sigma_intervals_cover_the_truth_under_rate_noise():
    """100 seeded draws of the noisy scenario's rate noise on one free motion: the
    bias-compensated estimate's 3-sigma interval holds the true mass and inertia."""
    from capture_ctrl.identify import estimate_noisy

    c = cc.Config.preset("corrected").with_scenario("noisy").with_changes(
        {"controller": {"name": "none"}, "simulation": {"t_end": 2.0}})  # fmt: skip
    r = cc.simulate(c)
    model = cc.load_model(c.robot)
    t, sigma = truth(c.robot), c.scenario.noise_qd
    inside_m = inside_I = 0
    for seed in range(100):
        qd = r.qd + np.random.default_rng(seed).normal(0.0, sigma, r.qd.shape)
        e = estimate_noisy(model, r.q, qd, sigma)
        s = e.std()
        inside_m += abs(e.m_l - t["m_l"]) <= 3 * s["m_l"]
        inside_I += abs(e.I_l - t["I_l"]) <= 3 * s["I_l"]
    assert inside_m >= 95 and inside_I >= 95, (inside_m, inside_I)


def test_controller_on_the_identified_model():
    """model = "identified": at t_on the controller's model is built from the estimate, so
    an uncompensated law on a wrong nominal target behaves as with the true model."""
    base = cc.load_config("unknown-target").with_changes({"simulation": {"t_end": 10.0}})
    exact = cc.simulate(base.with_changes({"controller": {"name": "computed-torque-exact"}}))
    nominal = cc.simulate(base.with_changes({"controller": {"name": "no-compensation"}}))
    ident = cc.simulate(base.with_changes({"controller": {"name": "no-compensation", "model": "identified"}}))
    assert abs(ident.meta["identification"]["estimate"]["m_l"] - 50.0) < 1e-6
    assert np.abs(ident.tau - exact.tau).max() < 1e-6 * np.abs(exact.tau).max()  # the identified model is the true one
    assert np.abs(nominal.tau - exact.tau).max() > 1.0
    for name in ("rfnn-hinf", "mu-only", "rfnn-only", "pd"):
        r = cc.simulate(
            base.with_changes({"controller": {"name": name, "model": "identified"}, "simulation": {"t_end": 3.0}})
        )
        assert r.success and "identification" in r.meta, name


def test_an_unphysical_estimate_is_refused_naming_window_and_noise(monkeypatch):
    """A negative mass is never written or used (issue 23, A5)."""
    from capture_ctrl import identify as ident

    real = ident.estimate

    def negative(*args, **kwargs):
        est = real(*args, **kwargs)
        return dataclasses.replace(est, theta=est.theta * np.array([-1.0, 1.0, 1.0, 1.0]))

    monkeypatch.setattr(ident, "estimate", negative)
    config = cc.Config.preset("corrected")
    match = (
        r"not a physical body \(m_l = -\d+\.?\d* kg; mass and central inertia must be > 0\) from \d+ "
        r"samples \(window 0-2 s, noise_q = 0, noise_qd = 0\)"
    )
    with pytest.raises(ident.IdentificationError, match=match):
        identify(config)


@pytest.mark.parametrize("scenario,window,samples", [("corrected", (0.5, 1.5), 101), ("corrected", (0.0, 2.0), 201),
                                                     ("noisy", (0.5, 2.0), 151)])  # fmt: skip
def test_the_window_holds_every_sample_of_its_closed_interval(scenario, window, samples):
    """Issue 23, mutant: a window that drops its first (or last) sample; 100 Hz samples."""
    from capture_ctrl.config import load_config

    est, record = identify(load_config(scenario), window)
    assert est.n_samples == record["samples"] == samples


# --- spatial robots (issue 34, item 6) -------------------------------------------------------
SPATIAL = {name: cc.load_config(str(Path(__file__).resolve().parents[1] / "src" / "capture_ctrl" / "examples" / "robots"
                                    / f"{name}.toml")) for name in ("spatial-dual", "spatial-7-6")}  # fmt: skip
HELD_OUT = [(40.0, (0.1, -0.05, 0.2), (8.0, 12.0, 9.0, 0.3, -0.2, 0.1)),
            (250.0, (-0.2, 0.15, 0.05), (60.0, 40.0, 70.0, 0.0, 5.0, 0.0))]  # fmt: skip


def _held_out(cfg, mass, com, inertia):
    """The config with another target: its mass centre at ``com`` of the example's target frame."""
    return dataclasses.replace(cfg, robot=cfg.robot.with_target_at(mass, com, inertia))


@pytest.mark.parametrize("name", sorted(SPATIAL))
def test_spatial_regressor_equals_the_generated_invariants(name):
    """``Y theta + b`` (Y composed from the primary hand's frame) against the generated
    momenta and energy of the robot with the target welded, at random targets and states."""
    from capture_ctrl.identify import theta_of

    rng = np.random.default_rng(5)
    base = SPATIAL[name]
    run = cc.simulate(base.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 0.2}}))
    for mass, com, inertia in HELD_OUT:
        robot = base.robot.with_target_at(mass, com, inertia)
        model = cc.load_model(robot)
        for k in (0, len(run.t) - 1):
            V = rng.normal(size=(3, model.nv))  # any rates: the identity holds off the constraint too
            Y, b = model.id_regressor(run.q[k], V)
            for i in range(3):
                inv = model.invariants(run.q[k], V[i])  # [T, P, L]
                assert_close(Y[i] @ theta_of(robot) + b[i], inv[[1, 2, 3, 4, 5, 6, 0]], rtol=1e-11, atol=1e-11,
                             what=f"Y theta + b ({name})")  # fmt: skip
                Y1, b1 = model.id_regressor(run.q[k], V[i])
                assert_close(np.c_[Y1, b1], np.c_[Y[i], b[i]], rtol=1e-14, atol=1e-14, what="batched = one by one")


def test_spatial_identify_command_recovers_held_out_targets_without_noise(tmp_path, capsys):
    """``capture-ctrl identify`` on a spatial run of the unknown-target scenario: mass,
    mass centre (target frame: its origin) and the six inertia entries to 1e-6 relative."""
    import json

    from capture_ctrl import cli

    for i, (mass, com, inertia) in enumerate(HELD_OUT):
        cfg = tmp_path / f"s{i}.toml"
        _held_out(SPATIAL["spatial-dual"], mass, com, inertia).to_toml(cfg)
        out = tmp_path / f"id{i}.json"
        code = cli.main(["identify", "--config", str(cfg), "--scenario", "unknown-target", "--out", str(out), "-q"])
        assert code == 0, capsys.readouterr().err
        rec = json.loads(out.read_text())
        true_inertia = cc.load_config(str(cfg)).robot.target_inertia
        assert abs(rec["mass"] - mass) <= 1e-6 * mass
        assert_close(rec["inertia"], true_inertia, rtol=0, atol=1e-6 * max(map(abs, true_inertia)), what="inertia")
        assert_close(rec["com"], [0.0, 0.0, 0.0], rtol=0, atol=1e-6, what="com (target frame)")
        assert rec["truth"]["inertia"] == list(true_inertia) and rec["truth"]["com"] == [0.0] * 3
        assert len(rec["std"]["com"]) == 3 and len(rec["std"]["inertia"]) == 6 and rec["std"]["mass"] >= 0
        assert rec["interval_3sigma"]["mass"][0] <= rec["mass"] <= rec["interval_3sigma"]["mass"][1]


def test_spatial_three_sigma_intervals_cover_the_truth_under_rate_noise():
    """40 seeded draws of rate noise (1e-5) on 10 s of free motion: the bias-compensated
    estimate is unbiased, its reported standard deviations are those of the draws (within a
    third), and its 3-sigma intervals hold the true mass, mass centre and each inertia
    entry in at least 36 of 40 draws (the tails are heavier than Gaussian: the regressor is
    noisy too; docs/identification.md)."""
    from capture_ctrl.identify import derived, estimate_noisy, theta_of

    c = SPATIAL["spatial-dual"].with_changes({"controller": {"name": "none", "t_on": 10.0},
                                              "simulation": {"t_end": 10.0, "sample_rate": 25.0}})  # fmt: skip
    r = cc.simulate(c)
    model = cc.load_model(c.robot)
    true, _ = derived(theta_of(c.robot))
    sigma, n = 1e-5, 40
    est, std = np.zeros((n, 10)), np.zeros((n, 10))
    for seed in range(n):
        v = r.v + np.random.default_rng(seed).normal(0.0, sigma, r.v.shape)
        e = estimate_noisy(model, r.q, v, sigma)
        est[seed], std[seed] = derived(e.theta)[0], list(e.std().values())
    spread = est.std(axis=0)
    assert np.all(np.abs(est.mean(axis=0) - true) < 0.5 * spread), (est.mean(axis=0) - true) / spread
    assert np.all((0.75 < np.median(std, axis=0) / spread) & (np.median(std, axis=0) / spread < 1.33))
    inside = (np.abs(est - true) <= 3 * std).sum(axis=0)
    assert inside.min() >= 36, inside


def test_a_spatial_target_without_rotation_is_refused():
    """A target captured at rest leaves the regressor constant: refused with the condition number."""
    cfg = SPATIAL["spatial-dual"]
    still = dataclasses.replace(cfg, capture=dataclasses.replace(cfg.capture, target_twist=(0.0,) * 6))
    with pytest.raises(IdentificationError, match="does not identify the target"):
        identify(still)


@pytest.mark.parametrize("loop", ["compiled", "python"])
def test_spatial_controller_on_the_identified_model(loop):
    """As planar: at t_on the controller's model is built from the estimate, so an
    uncompensated law on a wrong nominal target acts as with the true model."""
    base = SPATIAL["spatial-dual"].with_scenario("unknown-target").with_changes({"simulation": {"t_end": 3.0}})
    exact = cc.simulate(base.with_changes({"controller": {"name": "computed-torque-exact"}}), loop=loop)
    nominal = cc.simulate(base.with_changes({"controller": {"name": "no-compensation"}}), loop=loop)
    ident = cc.simulate(
        base.with_changes({"controller": {"name": "no-compensation", "model": "identified"}}), loop=loop
    )
    assert abs(ident.meta["identification"]["mass"] - base.robot.target_mass) < 1e-6 * base.robot.target_mass
    assert np.abs(ident.tau - exact.tau).max() < 1e-6 * np.abs(exact.tau).max()
    assert np.abs(nominal.tau - exact.tau).max() > 1.0
    assert ident.meta["loop"][loop] == exact.meta["loop"][loop] > 0
