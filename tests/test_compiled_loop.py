"""The compiled sample-and-hold loop (core/kernels/loop.c) against the Python loop, the
reference: the same trajectory on every scenario and controller, the same hand-over where
the compiled loop declines a step (guards, partition changes, the identified model), the
same errors, partial results and interrupts."""

from __future__ import annotations

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl import compiled_loop
from capture_ctrl import controller as controller_module
from capture_ctrl.config import SCENARIOS, load_config
from capture_ctrl.errors import ConfigError, DivergenceError
from capture_ctrl.names import CONTROLLERS

ARRAYS = ("t", "q", "qd", "X", "X_dot", "X_d", "tau", "closure", "invariants", "u_model", "u_rfnn", "u_mu", "w_norm",
          "rfnn_err_bound")  # fmt: skip


def both(config, model=None):
    """The run of ``config`` in each loop."""
    return (cc.simulate(config, model, check=False, loop="python"),
            cc.simulate(config, model, check=False, loop="compiled"))  # fmt: skip


def assert_same_run(a, b, compiled_share: float = 0.0):
    """Every array to 1e-12 of its largest entry (the closure, a rounding-level residual, to
    1e-12 m and rad), the same status, message and meta; and the compiled loop ran at least
    ``compiled_share`` of the plant steps."""
    assert a.t.shape == b.t.shape, (a.message, b.message)
    for k in ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        floor = 1.0 if k == "closure" else 1e-300  # the weld residual is rounding itself: 1e-12 m and rad
        scale = max(float(np.abs(x).max(initial=0.0)), floor)
        assert float(np.abs(x - y).max(initial=0.0)) <= 1e-12 * scale, k
    assert (a.status, a.message) == (b.status, b.message)
    skip = ("wall_time_s", "loop")
    assert {k: v for k, v in a.meta.items() if k not in skip} == {k: v for k, v in b.meta.items() if k not in skip}
    assert a.meta["loop"]["compiled"] == 0
    steps = b.meta["loop"]
    assert steps["compiled"] >= compiled_share * (steps["compiled"] + steps["python"]), steps


@pytest.fixture(scope="module")
def short(paper_config):
    """2 s of free motion, then 1.5 s of control."""
    return paper_config.with_changes({"simulation": {"t_end": 3.5}})


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_controller_gives_the_same_trajectory(short, model, controller):
    a, b = both(short.with_changes({"controller": {"name": controller}}), model)
    assert a.success
    assert_same_run(a, b, compiled_share=1.0)


@pytest.mark.parametrize("scenario", [s for s in SCENARIOS if s != "paper"])
@pytest.mark.parametrize("controller", ["rfnn-hinf", "pd"])
def test_every_scenario_gives_the_same_trajectory(short, model, scenario, controller):
    config = short.with_scenario(scenario).with_changes({"controller": {"name": controller}})
    a, b = both(config, model)
    assert a.success
    assert_same_run(a, b, compiled_share=1.0)  # under noise the default network is the exact dual form


def test_the_dual_form_with_leakage_projection_and_recurrence(short, model):
    """The dual form's stored terms, decay, pruning and norm projection; Python makes room
    when its arrays are full (capacity 4096 terms: the 5th second of control)."""
    config = short.with_changes({"simulation": {"t_end": 7.0}, "controller": {
        "rfnn_algorithm": "dual", "leakage": 10.0, "max_weight_norm": 20.0, "recurrence": 0.2}})  # fmt: skip
    a, b = both(config, model)
    assert a.success and 0 < a.meta["rfnn"]["terms"] < 5000  # pruned by the leakage
    assert np.isclose(a.w_norm.max(), 20.0)  # the projection acted
    assert_same_run(a, b, compiled_share=0.99)
    assert b.meta["loop"]["python"] >= 1  # RFNN._make_room


def test_noisy_low_rank_network_in_the_compiled_loop(short, model):
    """The sensor's noise is the same stream in both loops (drawn by the Python sensor)."""
    config = short.with_scenario("noisy").with_changes({"controller": {"rfnn_algorithm": "low-rank"}})
    a, b = both(config, model)
    assert np.abs(a.u_rfnn).max() > 0
    assert_same_run(a, b, compiled_share=1.0)


def test_a_redundant_robot_and_its_pd(short):
    robot = load_config("redundant")
    for name in ("rfnn-hinf", "pd"):  # pd projects its frozen gains on each state's task space (NumPy's matmul)
        a, b = both(robot.with_changes({"simulation": {"t_end": 3.0}, "controller": {"name": name}}))
        assert a.success
        assert_same_run(a, b, compiled_share=1.0)


def test_the_identified_model_is_built_at_t_on_and_the_compiled_loop_goes_on(short, model):
    a, b = both(short.with_changes({"controller": {"model": "identified"}}), model)
    assert "identification" in b.meta
    assert_same_run(a, b, compiled_share=0.99)
    assert b.meta["loop"]["python"] == 1  # the step at t_on


def test_partition_changes_hand_over_and_back(paper_config, model, monkeypatch):
    """Bounds between the values the robot's own partition takes: the controller switches
    away (in Python) and back (Python), and the compiled loop runs whenever it holds its own."""
    config = paper_config.with_changes({"simulation": {"t_end": 20.0}, "controller": {"name": "no-compensation"}})
    free = cc.simulate(config, model)
    f, part = model.fn("ctrl_model"), model.default_partition.ravel(order="F")
    own = np.array([f(q, qd[list(model.independent)], part, model.p)[-1][0] for q, qd in zip(free.q, free.qd)])
    lo, hi = np.percentile(own[free.t > 2.0], [40, 60])
    monkeypatch.setattr(controller_module, "PARTITION_SWITCH", float(hi))
    monkeypatch.setattr(controller_module, "PARTITION_RETURN", float(lo))
    a, b = both(config, model)
    changes = b.meta["partition"]["changes"]
    assert len(changes) >= 2
    assert_same_run(a, b, compiled_share=0.2)


@pytest.mark.parametrize(
    "changes,match",
    [({"max_closure": 1e-18}, "exceeds simulation.max_closure"),
     ({"max_position": 3.0}, "load position"),
     ({"max_rate": 0.05}, "exceeds simulation.max_rate")],
)  # fmt: skip
def test_guards_stop_both_loops_with_the_same_error_and_partial_result(short, model, changes, match):
    a, b = both(short.with_changes({"simulation": changes}), model)
    assert a.status == "incomplete" and match in a.message
    assert_same_run(a, b)
    with pytest.raises(DivergenceError, match=match):
        cc.simulate(short.with_changes({"simulation": changes}), model, loop="compiled")


def test_an_interrupt_between_chunks_keeps_what_the_kernel_did(short, model, monkeypatch):
    short = short.with_changes({"simulation": {"integrator": "rk4"}})  # the free motion in chunks too
    real, calls = compiled_loop.CompiledLoop.run, {"n": 0}

    def run(self, st, i0, i1):
        out = real(self, st, i0, i1)
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt  # as a signal's handler raises it when the call returns
        return out

    monkeypatch.setattr(compiled_loop.CompiledLoop, "run", run)
    with pytest.raises(cc.Interrupted) as info:
        cc.simulate(short, model, loop="compiled")
    r = info.value.result
    assert r.status == "incomplete" and "interrupted by SIGINT" in r.message
    full = cc.simulate(short, model, loop="python")
    k = len(r.t) - 1  # the last row is the state where it stopped: 3 chunks of plant steps
    assert r.t[-1] == pytest.approx(3 * 1000 * short.simulation.dt)
    np.testing.assert_array_equal(r.q[:k], full.q[:k])


def test_a_bad_loop_name_is_refused(short, model, monkeypatch):
    with pytest.raises(ConfigError, match="loop = 'fast'"):
        cc.simulate(short, model, loop="fast")
    monkeypatch.setenv("CAPTURE_CTRL_LOOP", "python")
    assert cc.simulate(short.with_changes({"simulation": {"t_end": 0.1}}), model).meta["loop"]["compiled"] == 0


# --- spatial robots: the kernel runs the steps between two samples, Python records ---------

SPATIAL_ARRAYS = ("t", "q", "v", "X", "X_dot", "X_d", "tau", "u_model", "u_rfnn", "u_mu", "w_norm", "rfnn_err_bound",
                  "invariants", "closure", "target_q", "target_twist")  # fmt: skip


def assert_same_spatial_run(a, b, compiled_share: float = 1.0):
    assert a.t.shape == b.t.shape, (a.message, b.message)
    for k in SPATIAL_ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert float(np.abs(x - y).max(initial=0.0)) <= 1e-12 * max(float(np.abs(x).max(initial=0.0)), 1e-300), k
    assert (a.status, a.message) == (b.status, b.message)
    skip = ("wall_time_s", "loop")
    assert {k: v for k, v in a.meta.items() if k not in skip} == {k: v for k, v in b.meta.items() if k not in skip}
    steps = b.meta["loop"]
    assert a.meta["loop"]["compiled"] == 0
    assert steps["compiled"] >= compiled_share * (steps["compiled"] + steps["python"]), steps


@pytest.fixture(scope="module")
def spatial_short():
    return load_config("spatial-dual").with_changes({"simulation": {"t_end": 2.5}})


@pytest.mark.parametrize("controller", ["rfnn-hinf", "pd", "mu-only", "none"])
def test_spatial_controllers_give_the_same_trajectory(spatial_short, controller):
    a, b = both(spatial_short.with_changes({"controller": {"name": controller}}))
    assert a.success
    assert_same_spatial_run(a, b)


@pytest.mark.parametrize("scenario,form", [("tracking", "auto"), ("noisy", "auto"), ("noisy", "low-rank")])
def test_spatial_scenarios_give_the_same_trajectory(spatial_short, scenario, form):
    """Under noise ``auto`` is the dual form (its two networks' stored terms)."""
    config = spatial_short.with_scenario(scenario).with_changes({"controller": {"rfnn_algorithm": form}})
    a, b = both(config)
    assert_same_spatial_run(a, b)


def test_a_redundant_spatial_robot():
    a, b = both(load_config("spatial-7-6").with_changes({"simulation": {"t_end": 2.3}}))
    assert a.success and a.meta["rfnn"]["peak_ranks"]
    assert_same_spatial_run(a, b)


def test_spatial_guards_and_interrupts(spatial_short, monkeypatch):
    a, b = both(spatial_short.with_changes({"simulation": {"max_rate": 0.3}}))
    assert a.status == "incomplete" and "max_rate" in a.message
    assert_same_spatial_run(a, b, compiled_share=0.0)
    real, calls = compiled_loop.SpatialLoop.run, {"n": 0}

    def run(self, st, k0, k1):
        out = real(self, st, k0, k1)
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return out

    monkeypatch.setattr(compiled_loop.SpatialLoop, "run", run)
    with pytest.raises(cc.Interrupted) as info:
        cc.simulate(spatial_short.with_changes({"simulation": {"integrator": "rk4"}}), loop="compiled")
    r = info.value.result
    # two calls a sample (the step that decides the input held from the sample, then the rest): the fifth
    # call is the first step after t = 0.02 s; the state where it stopped is the last sample, as in planar runs
    assert r.status == "incomplete" and r.message == "t = 0.0210 s: interrupted by SIGINT"
    assert r.t[-2:] == pytest.approx([0.02, 0.021])


def _calls(monkeypatch, loop_class) -> dict:
    """Counts the calls of ``loop_class.run`` (one per chunk unless the kernel hands a step back)."""
    real, calls = loop_class.run, {"n": 0}

    def run(self, *args):
        calls["n"] += 1
        return real(self, *args)

    monkeypatch.setattr(loop_class, "run", run)
    return calls


def test_the_kernels_rate_guard_reads_the_rates_and_a_nan_guard_declines(paper_config, model, monkeypatch):
    """Issue 35, D20: the compiled loop's own guards, not hidden by the Python fallback. A
    bound on |qd| that the rates keep but the angles (up to 2 rad) exceed: the kernel runs the
    whole free motion in one call a chunk (a guard reading q would hand back every step). A
    state whose chain guards are NaN: the kernel declines its first step (NaN fails the
    bound), it does not step it."""
    from capture_ctrl.loop import LoopState
    from capture_ctrl.simulate import CHUNK, _Recorder, prepare

    free = paper_config.with_changes(
        {"controller": {"name": "none"}, "simulation": {"t_end": 2.0, "integrator": "rk4"}}
    )
    ref = cc.simulate(free, model, loop="python")
    top = np.abs(ref.qd).max()
    assert np.abs(ref.q[:, 2:]).max() > 2 * top  # the bound below lies between the rates and the angles
    calls = _calls(monkeypatch, compiled_loop.CompiledLoop)
    r = cc.simulate(free.with_changes({"simulation": {"max_rate": 1.5 * top}}), model, loop="compiled")
    assert r.success and r.meta["loop"] == {"compiled": 2000, "python": 0}
    assert calls["n"] == 2000 // CHUNK
    sc = prepare(free, model)
    x = np.concatenate([sc.q_capture, sc.impact.qd_post])
    x[3] = np.nan
    assert sc.n_sub == 1 and sc.n_samp == 10  # step 1: a control period's guards, no sample's closure check
    st = LoopState(t=sc.config.simulation.dt, x=x, tau=np.zeros(sc.model.n), ctrl=sc.controller)
    kernel = compiled_loop.CompiledLoop(sc, _Recorder(sc))
    assert kernel.run(st, 1, 10) == compiled_loop.DECLINE and kernel.spec.stop == 1


def test_the_spatial_kernels_rate_guard_reads_the_rates(spatial_short, monkeypatch):
    """As above in 3D: two calls a sample (the step that decides the held input, then the rest)."""
    free = spatial_short.with_changes(
        {"controller": {"name": "none"}, "simulation": {"t_end": 0.5, "integrator": "rk4"}}
    )
    ref = cc.simulate(free, loop="python")
    top = np.abs(ref.v).max()
    assert np.abs(ref.q[:, 7:]).max() > 2 * top
    calls = _calls(monkeypatch, compiled_loop.SpatialLoop)
    r = cc.simulate(free.with_changes({"simulation": {"max_rate": 1.5 * top}}), loop="compiled")
    assert r.success and r.meta["loop"] == {"compiled": 500, "python": 0} and calls["n"] == 2 * 50


def test_a_spatial_pose_must_hold_a_unit_quaternion(spatial_short):
    """Issue 35, D20: the tolerance on |quaternion|^2 - 1 (2e-6), pinned from both sides."""
    model = cc.load_model(spatial_short.robot)
    q, v = np.zeros(model.nq), np.zeros(model.nv)
    q[6] = 1.0
    model.accel(q, v, v)
    q[6] = np.sqrt(1 + 1e-6)
    model.accel(q, v, v)
    for w in (np.sqrt(1 + 3e-6), 1.01, 0.5, 2.0):
        q[6] = w
        with pytest.raises(ValueError, match=r"q\[3:7\] must be a unit quaternion \(x, y, z, w\), its norm is"):
            model.accel(q, v, v)


# --- one layout table (issue 34, item 3) ------------------------------------------------------
def test_the_ctypes_mirrors_are_the_header_tables_checked_offset_by_offset(model, monkeypatch):
    """The mirrors come from cc_kernels.h's tables and agree with the compiled structs at
    every field; a mirror that keeps the size but moves a field is refused."""
    import ctypes

    compiled_loop.check_layout(model.library)
    for table, spec in (("loop", compiled_loop._LoopSpec), ("loop3d", compiled_loop._SpatialSpec)):
        assert [name for name, _ in spec._fields_] == [name for _, name, _ in compiled_loop.TABLES[table]]
    fields = list(compiled_loop._LoopSpec._fields_)
    moved = [f for f in fields if f[0] != "n_inv"] + [("n_inv", ctypes.c_long)]  # same size, one field moved

    class Moved(ctypes.Structure):
        _fields_ = moved

    assert ctypes.sizeof(Moved) == ctypes.sizeof(compiled_loop._LoopSpec)
    monkeypatch.setattr(compiled_loop, "_LAYOUT_CHECKED", __import__("weakref").WeakSet())  # checked again
    monkeypatch.setattr(compiled_loop, "_LoopSpec", Moved)
    with pytest.raises(RuntimeError, match=r"cc_loop and its mirror differ at field 5 \(n_inv compiled, "
                                           r"n_chain_guards here\)"):  # fmt: skip
        compiled_loop.check_layout(model.library)
    grown = fields[:-1] + [("t", ctypes.c_double), ("extra", ctypes.c_long)]  # the names agree up to a new field

    class Grown(ctypes.Structure):
        _fields_ = grown

    monkeypatch.setattr(compiled_loop, "_LoopSpec", Grown)
    with pytest.raises(RuntimeError, match=r"differ at field 86 \(none compiled, extra here\)"):
        compiled_loop.check_layout(model.library)


def test_the_kernels_are_declared_once_in_their_header():
    """Every C file that calls or defines a kernel includes cc_kernels.h and declares none itself."""
    import re
    from pathlib import Path

    from capture_ctrl_core import KERNELS

    export_c = Path(cc.__file__).parent / "export_c"
    header = (KERNELS / "cc_kernels.h").read_text()
    kernels = set(re.findall(r"^\w[\w\s\*]*?\b(cc_\w+)\(", header, flags=re.M))
    assert {"cc_loop_run", "cc_lr_update", "cc_memberships", "cc_loop3d_offsets"} <= kernels
    for path in [*KERNELS.glob("*.c"), *export_c.rglob("*.c")]:
        text = path.read_text()
        assert '#include "cc_kernels.h"' in text or not any(k in text for k in kernels), path
        declared = set(re.findall(r"^\w[\w\s\*]*?\b(cc_\w+)\([^;{]*\);", text, flags=re.M | re.S))
        assert not declared & kernels, (path.name, declared & kernels)
