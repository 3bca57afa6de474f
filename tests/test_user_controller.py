"""A controller of the user's own, registered by name (issue 22): the registry of kinds, the
Controller protocol, and the same name in simulate, compare and a Dask sweep."""

from __future__ import annotations

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl.compare import compare
from capture_ctrl.controller import ControlOutput, ControlTerms
from capture_ctrl.kinds import (
    BUILTIN,
    NoCompensation,
    RfnnHinf,
    TaskSpaceLaw,
    controller_kind,
    register_controller,
    unregister_controller,
)
from capture_ctrl.sweep import load_sweep, run_sweep


class JointPD:
    """A joint-space PD toward the capture posture: tau = -K_p (q - q_capture) - K_d qd."""

    def __init__(self, settings, model, reference, q_capture, max_condition):
        self.q_capture, self.n = np.asarray(q_capture, dtype=float), model.n

    def step(self, t, y):
        tau = -400.0 * (y.q - self.q_capture) - 800.0 * y.qd
        return ControlOutput(tau=tau, terms=ControlTerms())


class WrongSize(JointPD):
    def step(self, t, y):
        return ControlOutput(tau=np.zeros(3), terms=ControlTerms())


@pytest.fixture
def joint_pd():
    kind = register_controller("joint-pd", JointPD, label="joint-space PD")
    yield kind
    unregister_controller("joint-pd")


def test_the_builtin_kinds_say_what_each_uses():
    assert all(k.cls is None or issubclass(k.cls, TaskSpaceLaw) for k in BUILTIN)  # classes, as user ones
    assert all(k.compiled == k.acts and k.builtin for k in BUILTIN)
    uses = {k.name: (k.network, k.mu, k.exact_model, k.frozen_gains, k.exportable, k.acts) for k in BUILTIN}
    assert uses["rfnn-hinf"] == (True, True, False, False, True, True)
    assert uses["pd"] == (False, False, False, True, False, True)
    assert uses["none"][-1] is False and uses["computed-torque-exact"][2] is True
    with pytest.raises(cc.ConfigError, match="unknown controller 'rfnn-hinv'.*did you mean 'rfnn-hinf'"):
        controller_kind("rfnn-hinv")
    with pytest.raises(cc.ConfigError, match="is built in"):
        register_controller("pd", JointPD)


def test_a_user_controller_runs_in_simulate_and_compare(joint_pd, tmp_path):
    config = cc.Config.preset("corrected").with_changes({"controller": {"name": "joint-pd"},
                                                         "simulation": {"t_end": 12.0}})  # fmt: skip
    r = cc.simulate(config)
    free = cc.simulate(config.with_changes({"controller": {"name": "none"}}))
    assert r.status == "complete" and r.meta["controller"] == "joint-pd"
    err, err_free = np.abs(r.X_d[-1] - r.X[-1]).max(), np.abs(free.X_d[-1] - free.X[-1]).max()
    assert err < 0.05 * err_free  # it brings the chain back toward the capture pose
    results, rows = compare(config, ["joint-pd", "no-compensation"], tmp_path, quiet=True)
    assert set(results) == {"joint-pd", "no-compensation"} and (tmp_path / "runs" / "joint-pd.npz").is_file()
    unregister_controller("joint-pd")
    with pytest.raises(cc.ConfigError, match="controller.name must be one of rfnn-hinf, .*got 'joint-pd'"):
        config.controller.__class__(name="joint-pd")


def test_a_user_controller_with_a_wrong_torque_size_is_named(tmp_path):
    register_controller("wrong-size", WrongSize)
    try:
        config = cc.Config.preset("corrected").with_changes({"controller": {"name": "wrong-size"},
                                                             "simulation": {"t_end": 2.1}})  # fmt: skip
        with pytest.raises(
            cc.ConfigError,
            match=r"controller wrong-size: step\(\) returned tau of shape \(3,\), not \(9,\) \(the base.s 3 entries",
        ):
            cc.simulate(config)
    finally:
        unregister_controller("wrong-size")


@pytest.mark.slow
def test_a_user_controller_runs_in_a_dask_sweep(joint_pd, tmp_path):
    p = tmp_path / "s.toml"
    head = '[sweep]\nbase = "corrected"\nruns = 2\nseed = 3\ncontrollers = ["joint-pd"]\nt_end = 3.0\n\n'
    p.write_text(head + '[distributions]\n"load.m_l" = { dist = "uniform", low = 0.8, high = 1.2, mode = "factor" }\n')
    counts = run_sweep(load_sweep(p), tmp_path / "out", n_workers=1)
    assert counts["computed"] == 2 and counts["complete"] == 2, counts


class JointHold:
    """One class for both dimensions, through the model interface: a joint-space PD toward
    the capture posture on the joints (the base and the target left free)."""

    def __init__(self, settings, model, reference, q_capture, max_condition):
        self.nv, self.base = model.nv, (3, 3) if model.dimension == 2 else (7, 6)  # base coordinates in q, v
        self.q_joints = np.asarray(q_capture, dtype=float)[self.base[0] :]

    def step(self, t, y):
        tau = np.zeros(self.nv)
        tau[self.base[1] :] = -200.0 * (y.q[self.base[0] :] - self.q_joints) - 400.0 * y.qd[self.base[1] :]
        return ControlOutput(tau=tau, terms=ControlTerms())


def test_a_user_controller_registered_once_runs_on_a_planar_and_a_spatial_robot():
    """Issue 34, item 6: the same registered class on the paper robot and on spatial-dual
    (the Python loop runs it); it holds the joints nearer the capture posture than free motion."""
    register_controller("joint-hold", JointHold)
    try:
        for cfg, base, base_rates in ((cc.Config.preset("corrected"), 3, 3), (cc.load_config("spatial-dual"), 7, 6)):
            cfg = cfg.with_changes({"controller": {"name": "joint-hold", "t_on": 0.5},
                                    "simulation": {"t_end": 3.0}})  # fmt: skip
            r = cc.simulate(cfg)
            free = cc.simulate(cfg.with_changes({"controller": {"name": "none"}}))
            assert r.status == "complete" and r.meta["controller"] == "joint-hold" and r.meta["loop"]["python"] > 0
            drift, held = (np.abs(x.q[-1, base:] - x.q[0, base:]).max() for x in (free, r))
            assert held < 0.5 * drift, (held, drift)
            assert np.abs(r.tau[:, :base_rates]).max() == 0.0 and np.abs(r.tau[-1, base_rates:]).max() > 0
    finally:
        unregister_controller("joint-hold")


class DoubleGainNoCompensation(NoCompensation):
    """A variant of a built-in law: the same terms, so the compiled form is the generated law."""

    label = "no compensation (variant)"


class HinfOnTrueModel(TaskSpaceLaw):
    """A law of eq. 34 that no built-in is: the H-infinity term on the exact model."""

    mu, model = True, "true"


@pytest.mark.parametrize("dimension", [2, 3])
def test_a_user_law_class_runs_compiled_on_either_robot(dimension):
    """Issue 34, item 4: a subclass of TaskSpaceLaw registered once has a compiled form on a
    planar and a spatial robot; with a built-in's terms it is that built-in to the bit, and the
    compiled loop equals the Python one."""
    base = cc.Config.preset("corrected") if dimension == 2 else cc.load_config("spatial-dual")
    base = base.with_changes({"simulation": {"t_end": 2.5}})
    register_controller("nc-variant", DoubleGainNoCompensation)
    register_controller("hinf-true", HinfOnTrueModel)
    try:
        kind = controller_kind("nc-variant")
        assert kind.compiled and not kind.builtin and kind.label == "no compensation (variant)"
        twin = cc.simulate(base.with_changes({"controller": {"name": "no-compensation"}}))
        mine = cc.simulate(base.with_changes({"controller": {"name": "nc-variant"}}))
        assert np.array_equal(mine.tau, twin.tau) and mine.meta["loop"]["python"] == 0
        cfg = base.with_changes({"controller": {"name": "hinf-true"}})
        compiled, python = cc.simulate(cfg), cc.simulate(cfg, loop="python")
        assert compiled.success and compiled.meta["loop"]["python"] == 0 and python.meta["loop"]["compiled"] == 0
        np.testing.assert_allclose(compiled.tau, python.tau, rtol=0, atol=1e-9 * np.abs(python.tau).max())
        exact = cc.simulate(base.with_changes({"controller": {"name": "computed-torque-exact"}}))
        assert not np.array_equal(compiled.tau, exact.tau)  # the mu term acts
    finally:
        unregister_controller("nc-variant")
        unregister_controller("hinf-true")


def test_a_controller_class_that_is_not_a_law_is_named():
    """A law's class is a TaskSpaceLaw; ``law_of`` says so of any other controller."""
    from capture_ctrl.kinds import law_of

    assert law_of("rfnn-hinf") is RfnnHinf
    register_controller("joint-pd", JointPD)
    try:
        assert controller_kind("joint-pd").law is None and not controller_kind("joint-pd").compiled
        with pytest.raises(cc.ConfigError, match="controller 'joint-pd' is not a law of eq. 34"):
            law_of("joint-pd")
    finally:
        unregister_controller("joint-pd")


def test_a_built_in_class_under_another_name_is_a_user_entry_and_a_bad_law_is_refused():
    """Registering a built-in class again makes a user entry (removable), and a law class
    that names a model other than nominal, true or frozen is refused as it is written."""
    kind = register_controller("rfnn-again", RfnnHinf)
    assert not kind.builtin and kind.compiled and kind.network and kind.mu
    unregister_controller("rfnn-again")
    with pytest.raises(cc.ConfigError, match="unknown controller 'rfnn-again'"):
        controller_kind("rfnn-again")
    with pytest.raises(TypeError, match="a law's model is 'nominal', 'true' or 'frozen'"):
        type("Bogus", (TaskSpaceLaw,), {"model": "guessed"})
