"""The error-controlled free phases (issue 38, item 1): the generated DOP853 pair is SciPy's,
step for step; the default integrator keeps the earlier checks (20 s free motions against the
independent KKT references, energy and momenta to 1e-10) on every example robot; both loops
take the same steps; interrupts, stiffness and guards in a free phase."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import reference as ref
from conftest import assert_close

import capture_ctrl as cc
from capture_ctrl import compiled_loop
from capture_ctrl.errors import SimulationError
from capture_ctrl.loop import FreeStats, LoopState, Schedule, free_phase, next_step_size, phase_end

ROBOTS = Path(__file__).resolve().parents[1] / "robots"


def _relative_drift(inv: np.ndarray) -> float:
    """Largest change of energy and of each momentum over a run, relative to its scale (the
    momenta to the largest one)."""
    scale = np.maximum(np.abs(inv).max(axis=0), 1e-300)
    scale[1:] = max(scale[1:].max(), 1e-300)
    return float((np.abs(inv - inv[0]).max(axis=0) / scale).max())


def test_the_generated_pair_is_scipy_s_dop853(model):
    """One step from the post-impact state: the error norm and the dense output of SciPy's
    DOP853 (its own tableau, its rk_step and _estimate_error_norm, its dense output) on the
    generated right-hand side; the step's end is SciPy's put on the welds."""
    from scipy.integrate._ivp.rk import DOP853, rk_step

    from capture_ctrl.loop import GeneratedPair

    cfg = cc.Config.preset("corrected")
    r = cc.simulate(cfg.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 0.01}}), model)
    n, d = model.n, model.no_disturbance
    rhs = model.fn("rhs")

    def f(_, y):
        return np.asarray(rhs(y[:n], y[n:], np.zeros(n), model.p, d), dtype=float).ravel()

    x = np.r_[r.q[0], r.qd[0]]
    rtol, atol, h = 1e-10, 1e-12, 0.2
    s = DOP853(f, 0.0, x, 1.0, rtol=rtol, atol=atol)
    y_new, f_new = rk_step(f, 0.0, x, f(0.0, x), h, s.A, s.B, s.C, s.K)
    error = s._estimate_error_norm(s.K, h, atol + np.maximum(np.abs(x), np.abs(y_new)) * rtol)
    s.t_old, s.t, s.y_old, s.y, s.f, s.h_previous = 0.0, h, x, y_new, f_new, h
    dense = s._dense_output_impl()
    pair = GeneratedPair(model, model.p, d)
    x_next, e, F = pair.free_step(x, np.zeros(n), h, np.array([rtol, atol]))
    # the norm is a difference of stages (E5 sums to 0) over tolerances of 1e-10: rounding shows at 1e-5
    assert e == pytest.approx(error, rel=1e-4) and e > 1e-3  # a step that tests the norm, not a zero
    assert_close(x_next, y_new, rtol=0, atol=1e-9, what="the step's end (SciPy's, projected)")
    for theta in (0.1, 0.37, 0.8):
        assert_close(pair.dense(x, F, theta), dense(theta * h), rtol=0, atol=1e-9, what=f"dense output at {theta}")


def test_the_step_rule_is_scipy_s():
    """``next_step_size`` against SciPy's constants: grow at most 10x, shrink at most 5x, no
    growth right after a rejection; NaN counts as too large."""
    from scipy.integrate._ivp import rk

    from capture_ctrl import loop

    assert (loop.SAFETY, loop.MIN_FACTOR, loop.MAX_FACTOR) == (rk.SAFETY, rk.MIN_FACTOR, rk.MAX_FACTOR)
    assert loop.ERROR_EXPONENT == -1 / (rk.DOP853.error_estimator_order + 1)
    assert next_step_size(1.0, 0.0, True, False) == 10.0
    assert next_step_size(1.0, 1e-16, True, False) == 10.0
    assert next_step_size(1.0, 0.5, True, False) == pytest.approx(0.9 * 0.5 ** (-1 / 8))
    assert next_step_size(1.0, 1e-3, True, True) == 1.0 and next_step_size(1.0, 1e-3, True, False) > 2
    assert next_step_size(1.0, 1e9, False, False) == 0.2 and next_step_size(1.0, float("nan"), False, False) == 0.2
    assert next_step_size(1.0, 2.0, False, False) == pytest.approx(0.9 * 2.0 ** (-1 / 8))


def test_a_free_phase_ends_at_the_first_control_period():
    clock = Schedule(dt=1e-3, n_steps=20000, n_sub=4, n_samp=10, t_on=2.0005, t_end=20.0)
    assert phase_end(clock, 0, 20000, True) == 2004  # the first period at or after t_on
    assert phase_end(clock, 2004, 20000, True) == 2004  # from t_on on, steps of dt (no control yet at 2001: still
    assert phase_end(clock, 2001, 20000, True) == 2001  # RK4 of dt, the sample-and-hold loop's steps)
    assert phase_end(clock, 0, 20000, False) == 20000


@pytest.mark.parametrize("name", ["paper", "redundant", "asymmetric", "free-arm", "single-arm"])
def test_every_planar_example_keeps_its_invariants_to_1e_10_over_20_s(name):
    c = cc.Config.from_toml(ROBOTS / f"{name}.toml").with_changes(
        {"controller": {"name": "none"}, "simulation": {"t_end": 20.0}}
    )
    r = cc.simulate(c)
    assert r.status == "complete" and r.meta["integrator"]["free"] == "dop853", r.message
    assert r.meta["integrator"]["accepted"] < 1000  # the steps the tolerance needs, not 20,000
    assert _relative_drift(r.invariants) < 1e-10, name
    assert r.closure.max() < 1e-10  # samples between the projected steps' ends


@pytest.mark.parametrize("name", ["paper", "redundant", "asymmetric", "free-arm"])
def test_every_closed_planar_example_agrees_with_the_kkt_reference_over_20_s(name):
    """q within 1e-8 of Pinocchio's KKT dynamics integrated by SciPy's DOP853 at rtol 1e-12."""
    from test_partition import _full_state

    c = cc.Config.from_toml(ROBOTS / f"{name}.toml").with_changes(
        {"controller": {"name": "none"}, "simulation": {"t_end": 20.0}}
    )
    r = cc.simulate(c)
    sys = ref.build(c.robot)
    sol = ref.kkt_free_motion(sys, *_full_state(sys, r.q[0], r.qd[0]), 20.0, rtol=1e-12)
    assert sol.success
    assert_close(r.q, sol.sol(r.t)[: r.q.shape[1]].T, rtol=0, atol=1e-8, what=f"{name}: q vs KKT over 20 s")


@pytest.mark.parametrize("name", ["spatial-dual", "spatial-7-6"])
def test_every_spatial_example_agrees_with_the_kkt_reference_over_20_s(name):
    """q within 1e-8 of Pinocchio's KKT dynamics (DOP853, rtol 1e-11); invariants to 1e-10."""
    from test_spatial import _kkt_reference

    c = cc.load_config(name).with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 20.0}})
    r = cc.simulate(c)
    assert r.status == "complete" and _relative_drift(r.invariants) < 1e-10
    sol = _kkt_reference(c.robot, r.q[0], r.v[0], 20.0)
    assert_close(r.q, sol.sol(r.t)[: r.q.shape[1]].T, rtol=0, atol=1e-8, what=f"{name}: q vs KKT over 20 s")


@pytest.mark.parametrize("name", ["spatial-dual", "spatial-7-6"])
def test_spatial_examples_keep_their_invariants_to_1e_10_over_20_s(name):
    c = cc.load_config(name).with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 20.0}})
    a, b = (cc.simulate(c, loop=loop) for loop in ("compiled", "python"))
    assert a.status == "complete" and _relative_drift(a.invariants) < 1e-10 and a.closure.max() < 1e-10
    assert np.array_equal(a.q, b.q) and a.meta["integrator"] == b.meta["integrator"]


def test_rk4_stays_available_and_agrees(paper_config, model):
    free = paper_config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 5.0}})
    a = cc.simulate(free, model)
    b = cc.simulate(free.with_changes({"simulation": {"integrator": "rk4"}}), model)
    assert b.meta["integrator"] == {"free": "rk4", "control": "rk4", "dt": 1e-3} and "free" not in b.meta["loop"]
    assert np.array_equal(a.t, b.t) and np.abs(a.q - b.q).max() < 1e-9


def test_an_interrupt_in_a_free_phase_keeps_the_samples_before_it(paper_config, model, monkeypatch):
    """A signal's exception arriving while a free phase records (the Python recorder; the
    compiled one between two kernel calls): the run stops there, its samples those of the
    uninterrupted run."""
    import sys

    recorder = sys.modules["capture_ctrl.simulate"]._Recorder
    free = paper_config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 5.0}})
    full = cc.simulate(free, model)
    calls = {"n": 0}

    def interrupt_at(n):
        calls["n"] += 1
        if calls["n"] == n:
            raise KeyboardInterrupt

    real_add, real_run = recorder.add, compiled_loop.FreeKernel.run

    def add(self, *args):
        interrupt_at(150)
        return real_add(self, *args)

    def run(self, st, plant, clock, i0, i1, stats, record, many=None):
        def many_then_interrupt(ts, xs):
            done = many(ts, xs)
            interrupt_at(5)
            return done

        return real_run(self, st, plant, clock, i0, i1, stats, record, many_then_interrupt)

    for loop, patch in (("python", (recorder, "add", add)), ("compiled", (compiled_loop.FreeKernel, "run", run))):
        calls["n"] = 0
        with monkeypatch.context() as m:
            m.setattr(*patch)
            with pytest.raises(cc.Interrupted) as info:
                cc.simulate(free, model, loop=loop)
        r = info.value.result
        assert r.status == "incomplete" and "interrupted by SIGINT" in r.message and 10 < len(r.t) < len(full.t)
        k = len(r.t) - 1  # the last row is the state where it stopped
        assert np.array_equal(r.q[:k], full.q[:k]) and r.t[k] > r.t[k - 1]


def test_a_step_that_cannot_meet_the_tolerance_is_a_clear_error(paper_config, model):
    """A state whose every trial step is not finite: both drivers shrink the step to its floor
    and stop with the same one-line error."""
    import sys

    simulate = sys.modules["capture_ctrl.simulate"]
    sc = simulate.prepare(paper_config, model)
    x = np.concatenate([sc.q_capture, sc.impact.qd_post])
    x[3] = np.nan
    plant, clock = simulate._PlanarPlant(sc), simulate._clock(sc)
    messages = []
    for run in ("python", "compiled"):
        st = LoopState(t=0.0, x=x.copy(), tau=np.zeros(model.n))
        with pytest.raises(SimulationError, match=r"t = 0.0000 s: the error-controlled step fell below 1e-12 s") as e:
            if run == "python":
                free_phase(st, plant, clock, 0, 100, np.array([1e-10, 1e-12]), FreeStats(), lambda t, x: None)
            else:
                kernel = compiled_loop.FreeKernel(model, model.p, sc.plant.d, 2, sc.config.simulation)
                kernel.run(st, plant, clock, 0, 100, FreeStats(), lambda t, x: None)
        messages.append(str(e.value))
    assert messages[0] == messages[1] and "simulation.integrator = 'rk4'" in messages[0]


def test_a_free_phase_stops_at_a_rate_bound_in_both_loops(paper_config, model):
    free = paper_config.with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 5.0, "max_rate": 0.05}})
    a, b = (cc.simulate(free, model, check=False, loop=loop) for loop in ("python", "compiled"))
    assert a.status == "incomplete" and "exceeds simulation.max_rate = 0.05" in a.message
    assert (a.message, len(a.t)) == (b.message, len(b.t)) and np.array_equal(a.q, b.q)
