"""Executing a plan (capture_ctrl.approach, ``simulate --plan``), checked from the saved
result against sources outside it: the SymPy derivation (lambdify + NumPy) for the robot's
momentum and for a replay of the saved torques, the target's free motion from the config,
the plan's own prediction, the waiting capture's run, and the missed capture's rule."""

from __future__ import annotations

import json

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl.cli import main
from capture_ctrl.errors import CaptureMissedError, ConfigError
from capture_ctrl.plan import CapturePlan
from capture_ctrl_codegen.lambdified import LambdifiedModel

FREE = {"controller": {"name": "none"}, "simulation": {"t_end": 2.0}}


@pytest.fixture(scope="module")
def config():
    return cc.Config.preset("corrected")


@pytest.fixture(scope="module")
def plan_file(corrected_plan_file):
    return corrected_plan_file  # plan_capture(config), solved once per run (conftest.py)


@pytest.fixture(scope="module")
def plan(plan_file):
    return CapturePlan.load(plan_file)


@pytest.fixture(scope="module")
def run(config, plan):
    return cc.simulate(config.with_changes(FREE), plan=plan)


@pytest.fixture(scope="module")
def reference(config):
    robot = config.robot
    return LambdifiedModel(robot.vector(robot.structure.param_names()), robot.structure)


def target_momentum(config, X, X_dot) -> np.ndarray:
    """``[P_x, P_y, L_z]`` of the target from its pose and rates (columns 3-5 of X)."""
    m, inertia = config.robot.target_mass, config.robot.target_inertia
    x, y, vx, vy, w = X[:, 3], X[:, 4], X_dot[:, 3], X_dot[:, 4], X_dot[:, 5]
    return np.c_[m * vx, m * vy, m * (x * vy - y * vx) + inertia * w]


def test_the_executed_contact_is_the_plans_prediction(run, plan):
    """The issue's 1e-6, on an exact model without disturbance."""
    ap = run.meta["approach"]
    assert ap["planned_contact_gap"]["q"] <= 1e-7 and ap["planned_contact_gap"]["qd"] <= 1e-7
    assert ap["t_contact"] == pytest.approx(plan.t_c, abs=1e-9) and ap["miss_m"] <= 1e-7
    assert run.t[0] == pytest.approx(plan.t[0] - plan.t_c, abs=1e-12) and np.all(np.diff(run.t) > 0)
    assert np.abs(run.q[0] - plan.q[0]).max() == 0.0 and ap["clipped_steps"] == 0
    assert run.meta["impact"]["energy_loss_J"] == pytest.approx(plan.impact["energy_lost"], rel=1e-5)


def test_momentum_holds_from_the_approach_through_the_impact_to_t_on(run, config, reference):
    """Robot (the SymPy derivation) plus target (its pose and rates in X): the joint torques
    and the impact are internal, so P and L stay those of the target at the start."""
    robot = np.array([reference.prim("momentum", q, v).ravel() for q, v in zip(run.q, run.qd)])
    total = robot + target_momentum(config, run.X, run.X_dot)
    scale = np.abs(total[0]).max()
    assert np.abs(total - total[0]).max() <= 1e-8 * scale
    assert np.abs(robot[run.t < 0]).max() <= 1e-8 * scale  # from rest, free-floating: the robot's own stays 0


def test_the_saved_approach_torques_replay_on_another_implementation(run, reference):
    """``tau[k]`` is held from sample k on: one RK4 step of the SymPy model per row of the
    approach reproduces the next row (the plant's steps are RK4 of the compiled model)."""
    n = run.q.shape[1]

    def f(q, v, tau):
        return np.linalg.solve(reference.prim("M", q), tau - reference.prim("H", q, v) @ v)

    k = np.flatnonzero(run.t < 0)
    worst = 0.0
    for i in k[:-1][::7]:  # every 7th step: the check is per step
        q, v, tau, h = run.q[i], run.qd[i], run.tau[i], run.t[i + 1] - run.t[i]
        a1 = f(q, v, tau)
        a2 = f(q + h / 2 * v, v + h / 2 * a1, tau)
        a3 = f(q + h / 2 * (v + h / 2 * a1), v + h / 2 * a2, tau)
        a4 = f(q + h * (v + h / 2 * a2), v + h * a3, tau)
        q1 = q + h * v + h**2 / 6 * (a1 + a2 + a3)
        v1 = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        worst = max(worst, np.abs(q1 - run.q[i + 1]).max(), h * np.abs(v1 - run.qd[i + 1]).max())
    assert worst <= 1e-11
    assert np.all(run.tau[k, :3] == 0.0) and n == 9


def test_the_impact_record_balances(run, config):
    """The hands' linear impulses are minus the target's, which is its momentum change."""
    imp = run.meta["impact"]
    hands, target = np.array(imp["hand_impulses"]), np.array(imp["target_impulse"])
    np.testing.assert_allclose(hands[:, :2].sum(axis=0), -target[:2], rtol=0, atol=1e-9)
    i = np.searchsorted(run.t, 0.0)  # the first sample after the impact
    m = config.robot.target_mass
    np.testing.assert_allclose(target[:2], m * (run.X_dot[i, 3:5] - run.X_dot[i - 1, 3:5]), rtol=0, atol=1e-7)
    np.testing.assert_allclose(imp["base_twist_post"], run.qd[i, :3], rtol=0, atol=0)


def test_the_planned_capture_beats_waiting_on_the_saved_results(run, config):
    """The issue's targets from the two saved runs: impulse and energy lost <= 10 %, the
    base's largest deviation over the approach, the impact and 2 s free no larger."""
    waiting = cc.simulate(config.with_changes(FREE))
    a, w = run.meta["impact"], waiting.meta["impact"]
    assert np.linalg.norm(a["target_impulse"]) <= 0.1 * np.linalg.norm(w["target_impulse"])
    assert a["energy_loss_J"] <= 0.1 * w["energy_loss_J"]
    dev = np.abs(run.q[:, 2] - run.q[0, 2]).max()
    assert dev < np.abs(waiting.q[:, 2] - waiting.q[0, 2]).max()
    assert run.meta["limits"] == []


def test_a_target_off_its_estimate_is_missed_or_caught_by_the_radius(config, plan):
    """The plan knows the estimate; the plant's target is the config's. 5 mm off: gripped
    within plan.capture_radius (1 cm), the arms put onto the welds; 3 cm off: missed, with
    the approach kept and a one-line error."""
    near = cc.simulate(config.with_changes({**FREE, "capture": {"x_l": config.capture.x_l + 0.005}}), plan=plan)
    ap = near.meta["approach"]
    assert near.success and ap["miss_m"] == pytest.approx(0.005, abs=1e-6) and 0 < ap["snap_rad"] < 0.01
    far = config.with_changes({**FREE, "capture": {"x_l": config.capture.x_l + 0.03}})
    with pytest.raises(CaptureMissedError, match=r"missed: the hands came 0.03 m .*plan.capture_radius = 0.01 m") as e:
        cc.simulate(far, plan=plan)
    r = e.value.result
    assert r.status == "incomplete" and r.t[-1] == pytest.approx(0.0, abs=1e-12) and "\n" not in str(e.value)
    assert np.all(r.closure > 0.029)  # never gripped


def test_the_tracking_term_holds_the_approach_against_friction(config, plan):
    friction = {"scenario": {"viscous": [2.0], "coulomb": [1.0]}}
    tracked = cc.simulate(config.with_changes({**FREE, **friction}), plan=plan)
    assert tracked.success and tracked.meta["approach"]["miss_m"] < config.plan.capture_radius
    loose = config.with_changes({**FREE, **friction, "plan": {"track_kp": 0.0, "track_kd": 0.0}})
    assert cc.simulate(loose, plan=plan, check=False).status == "incomplete"


def test_a_plan_of_another_robot_is_refused(plan):
    other = cc.load_config("redundant")
    with pytest.raises(ConfigError, match="the plan is for .* plan again"):
        cc.simulate(other.with_changes(FREE), plan=plan)
    spatial = cc.load_config("spatial-dual")
    with pytest.raises(ConfigError, match="spatial robot"):
        cc.simulate(spatial.with_changes({"simulation": {"t_end": 0.1}}), plan=plan)


def test_the_command_line_runs_a_plan_and_keeps_a_missed_one(plan_file, tmp_path, capsys):
    out = tmp_path / "run.npz"
    assert main(["simulate", "--plan", str(plan_file), "--no-control", "--t-end", "1", "--out", str(out)]) == 0
    back = cc.SimResult.load(out)
    assert back.t[0] < 0 and back.meta["approach"]["miss_m"] <= 1e-7
    assert main(["show", str(out)]) == 0
    assert "approach    planned" in capsys.readouterr().out
    missed = tmp_path / "missed.npz"
    code = main(["simulate", "--plan", str(plan_file), "--no-control", "--set", "capture.x_l=0.35", "--out",
                 str(missed)])  # fmt: skip
    err = capsys.readouterr().err
    assert code != 0 and "capture missed" in err and "Traceback" not in err
    assert cc.SimResult.load(missed).status == "incomplete"
    assert main(["simulate", "--plan", str(tmp_path / "none.npz"), "--out", str(tmp_path / "x.npz")]) != 0
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.slow  # a Dask LocalCluster, as tests/test_sweep.py's
def test_a_sweep_captures_each_sample_as_planned_and_waiting(plan_file, tmp_path):
    """Under an error in the target's estimated position: a 5 cm error is missed by both
    captures, none is gripped by both, the planned one with a tenth of the impulse; the
    captures' statistics and a rerun that reuses every run."""
    from capture_ctrl.sweep import load_sweep, run_sweep

    spec_file = tmp_path / "sweep.toml"
    spec_file.write_text(f"""
[sweep]
base = "corrected"
runs = 4
seed = 2
controllers = ["none"]
t_end = 2.0
plan = "{plan_file}"

[distributions]
"capture.x_l" = {{ dist = "choice", values = [0.3, 0.35] }}
""")
    out = tmp_path / "out"
    counts = run_sweep(load_sweep(spec_file), out, n_workers=2)
    assert counts["total"] == counts["computed"] == 8
    rows = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    by = {(r["sample"], r["capture"]): r for r in rows}
    assert sorted({c for _, c in by}) == ["planned", "waiting"]
    for (i, capture), r in by.items():
        near = r["in:capture.x_l"] == 0.3
        assert r["captured"] is near and (r["status"] == "complete") is near, (i, capture, r.get("error"))
        if near and capture == "planned":
            assert r["impulse"] <= 0.1 * by[i, "waiting"]["impulse"]
            assert r["base_deviation"] < by[i, "waiting"]["base_deviation"]
        if not near:
            assert "capture missed" in r["error"] and r["contact_miss"] > 0.01
    stats = counts["captures"]
    n_near = sum(r["in:capture.x_l"] == 0.3 for r in rows) // 2
    assert stats["none, planned"]["captured"].successes == n_near == stats["none, waiting"]["captured"].successes
    assert run_sweep(load_sweep(spec_file), out, n_workers=1)["reused"] == 8
    other = tmp_path / "other.toml"
    other.write_text(spec_file.read_text().replace('base = "corrected"', 'base = "redundant"'))
    with pytest.raises(ConfigError, match="the plan is for"):
        load_sweep(other)


def test_the_report_and_the_figures_compare_planned_and_waiting(run, config, tmp_path):
    """A results folder with a planned run (planned/run.npz, as `make demo` writes it): the
    report's section and the figure, its ratios from the two saved runs."""
    from capture_ctrl.plotting import plot_all
    from capture_ctrl.report import write_report

    (tmp_path / "runs").mkdir()
    (tmp_path / "planned").mkdir()
    waiting = cc.simulate(config.with_changes(FREE))
    waiting.save(tmp_path / "runs" / "none.npz")
    run.save(tmp_path / "planned" / "run.npz")
    written = plot_all(tmp_path, gif=False, workers=1)
    assert tmp_path / "figures" / "planned_vs_waiting.png" in written
    md = write_report(tmp_path)[0].read_text()
    section = md[md.index("## Planned against waiting capture") :].split("## Figures")[0]
    lost = run.meta["impact"]["energy_loss_J"] / waiting.meta["impact"]["energy_loss_J"]
    assert f"| kinetic energy lost in the impact [J] | {waiting.meta['impact']['energy_loss_J']:.4g} |" in section
    assert f"{lost:.1%} |" in section and lost <= 0.1
