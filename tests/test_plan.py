"""A planned capture (capture_ctrl.plan) checked outside the optimiser: its torques
re-integrated by SciPy's DOP853 on the SymPy derivation (lambdify + NumPy, no CasADi), the
grips at the predicted target, the robot's momentum over the approach, the bounds, and
the impact recomputed by the compiled model."""

from __future__ import annotations

import json
import pathlib

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import capture_ctrl as cc
from capture_ctrl.capture import capture_pose
from capture_ctrl.cli import main
from capture_ctrl.errors import ConfigError, PlanError
from capture_ctrl.plan import CapturePlan, plan_capture
from capture_ctrl_codegen.lambdified import LambdifiedModel


@pytest.fixture(scope="module")
def config():
    return cc.Config.preset("corrected")


@pytest.fixture(scope="module")
def plan(corrected_plan_file):
    return CapturePlan.load(corrected_plan_file)  # plan_capture(config), solved once per run (conftest.py)


@pytest.fixture(scope="module")
def reference(config):
    robot = config.robot
    return LambdifiedModel(robot.vector(robot.structure.param_names()), robot.structure)


def replay(plan: CapturePlan, ref: LambdifiedModel) -> np.ndarray:
    """The plan's torques held over its intervals on M v_dot + H v = tau, from its start."""
    n = plan.q.shape[1]

    def rhs(_t, y, tau):
        q, v = y[:n], y[n:]
        return np.concatenate([v, np.linalg.solve(ref.prim("M", q), tau - ref.prim("H", q, v) @ v)])

    y = np.concatenate([plan.q[0], plan.v[0]])
    for k, tau in enumerate(plan.tau):
        y = solve_ivp(rhs, plan.t[k : k + 2], y, args=(tau,), method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
    return y


def test_the_plan_converges_from_rest_in_the_waiting_pose(plan, config):
    assert plan.solver["status"] == "Solve_Succeeded"
    np.testing.assert_allclose(plan.q[0], capture_pose(config.robot, config.capture).q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plan.v[0], 0.0, rtol=0, atol=1e-12)
    assert config.plan.t_c_min - 1e-9 <= plan.t_c <= config.plan.t_c_max + 1e-9
    assert plan.grip_distance[0].min() > 0.1 and plan.grip_distance[-1].max() <= 1e-9  # it approaches, then grips
    assert np.all(plan.tau[:, :3] == 0.0)  # the base is not actuated
    assert np.abs(plan.tau).max() <= config.plan.max_torque * (1 + 1e-8)


def test_its_torques_reach_the_grips_on_the_predicted_target(plan, reference, config):
    """The contact state, integrated independently, is the plan's (the issue asks 1e-6) and
    puts both hands on their grips at the target's predicted pose."""
    y = replay(plan, reference)
    n = plan.q.shape[1]
    assert np.abs(y[:n] - plan.q[-1]).max() <= 1e-8
    assert np.abs(y[n:] - plan.v[-1]).max() <= 1e-8
    target = cc.predict_target(config, [plan.t_c])
    pose = np.array([*target.position[0], target.attitude[0]])
    assert np.abs(reference.prim("weld", y[:n], ql=pose)).max() <= 1e-8


def test_the_robot_keeps_zero_momentum_over_the_approach(plan, reference, config):
    """Free-floating and started at rest: linear and angular momentum stay 0 (to 1e-8 of
    the momentum the target brings, the collocation's and IPOPT's tolerance)."""
    mom = np.array([reference.prim("momentum", q, v).ravel() for q, v in zip(plan.q, plan.v)])
    target = cc.predict_target(config, [0.0]).momentum()[0]
    assert np.abs(mom).max() <= 1e-8 * np.abs(target).max()


def test_the_planned_impact_is_soft_against_waiting(plan, config):
    """Recomputed by the compiled model's impact (eq. 15): the default weights trade a base
    disturbance for an impact of a few per cent of the waiting capture's."""
    model = cc.load_model(config.robot)
    cap = config.capture
    rates = np.array([cap.x_l_dot, cap.y_l_dot, cap.th_l_dot])
    M_l = np.diag([config.robot.target_mass, config.robot.target_mass, config.robot.target_inertia])

    def impact(q, v):
        v_post, rates_post = model.impact_full(q, v, rates)
        energy = 0.5 * (v @ model.M(q) @ v + rates @ M_l @ rates)
        lost = energy - 0.5 * (v_post @ model.M(q) @ v_post + rates_post @ M_l @ rates_post)
        return np.linalg.norm(M_l @ (rates_post - rates)), lost

    planned, waiting = impact(plan.q[-1], plan.v[-1]), impact(plan.q[0], plan.v[0])
    assert planned[0] == pytest.approx(np.linalg.norm(plan.impact["impulse"]), rel=1e-6)
    assert waiting[1] == pytest.approx(plan.waiting["energy_lost"], rel=1e-9)
    assert planned[0] <= 0.1 * waiting[0] and planned[1] <= 0.1 * waiting[1]
    hands = np.array(plan.impact["hand_impulses"])
    np.testing.assert_allclose(hands[:, :2].sum(axis=0), plan.impact["impulse"][:2], rtol=0, atol=1e-9)


def test_the_run_goes_on_from_the_planned_impact(plan, config):
    """simulate from the plan's contact state (the capture moved there): its impact is the
    plan's prediction, and the base's largest deviation over the approach, the impact and
    the 2 s free interval is below the waiting capture's (the issue's target)."""
    free = {"controller": {"name": "none"}, "simulation": {"t_end": 2.0}}
    after = cc.simulate(plan.contact_config(config).with_changes(free))
    waiting = cc.simulate(config.with_changes(free))
    assert after.success and waiting.success
    assert after.meta["impact"]["energy_loss_J"] == pytest.approx(plan.impact["energy_lost"], rel=1e-6)
    assert waiting.meta["impact"]["energy_loss_J"] == pytest.approx(plan.waiting["energy_lost"], rel=1e-9)
    np.testing.assert_allclose(after.q[0], plan.q[-1], rtol=0, atol=1e-9)
    th0 = plan.q[0, 2]
    planned = max(plan.base_deviation(), float(np.abs(after.q[:, 2] - th0).max()))
    assert planned < float(np.abs(waiting.q[:, 2] - th0).max())


def test_a_plan_file_round_trips_and_a_bad_one_is_refused(plan, tmp_path):
    path = tmp_path / "plan.npz"
    plan.save(path)
    back = CapturePlan.load(path)
    np.testing.assert_array_equal(back.tau, plan.tau)
    assert back.t_c == plan.t_c and back.impact == plan.impact and back.meta == plan.meta
    np.testing.assert_array_equal(back.torque(plan.t[0]), plan.tau[0])
    np.testing.assert_array_equal(back.torque(plan.t_c + 1.0), 0.0)
    (tmp_path / "bad.npz").write_bytes(b"not a plan")
    (tmp_path / "cut.npz").write_bytes(path.read_bytes()[:2000])  # truncated
    for bad in ("bad.npz", "cut.npz"):
        with pytest.raises(ConfigError, match="not a capture plan"):
            CapturePlan.load(tmp_path / bad)
    with np.load(path) as f:  # a file of another version: a field of its meta missing
        arrays = dict(f)
    meta = json.loads(str(arrays.pop("meta")))
    del meta["target"]
    np.savez(tmp_path / "old.npz", **arrays, meta=np.array(json.dumps(meta)))
    with pytest.raises(ConfigError, match="without target .*plan again"):
        CapturePlan.load(tmp_path / "old.npz")


def test_a_plan_out_of_reach_names_the_active_bound(config):
    """Torques of 1 mN m cannot bring the hands to the grips in time."""
    tight = config.with_changes({"plan": {"max_torque": 1e-3, "t_c_min": -3.9, "t_c_max": -3.5, "max_iter": 25,
                                          "t_free": 0.0}})  # fmt: skip
    with pytest.raises(PlanError, match="IPOPT found no plan .*active at its last iterate"):
        plan_capture(tight)


def test_the_command_line_writes_the_plan(tmp_path, capsys):
    out = tmp_path / "plan.npz"
    args = ["plan", "--config", "corrected", "--set", "plan.intervals=8", "--set", "plan.t_free=0", "--out", str(out)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "IPOPT Solve_Succeeded" in text and "energy lost" in text and CapturePlan.load(out).tau.shape[0] == 8
    assert main(args) != 0  # exists: refused without --force
    assert "exists" in capsys.readouterr().err
    assert main(["show", str(out)]) == 0 and "capture     t_c = " in capsys.readouterr().out
    assert main(["plot", str(out), "--out", str(tmp_path / "fig")]) == 0
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert names == [f"plan_{k}.{e}" for k in ("base_attitude", "grips", "torques") for e in ("png", "svg")]
    assert all(p.stat().st_size > 1000 for p in (tmp_path / "fig").iterdir())


def test_a_signal_during_the_solve_stops_the_command_without_a_file(tmp_path):
    """SIGTERM while IPOPT iterates (CasADi swallows the handler's exception; the plan
    raises it again): exit 143, one line, no plan written. The free-arm robot's plan takes
    minutes, so the signal arrives before it ends on any machine."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "plan.npz"
    cmd = [sys.executable, "-m", "capture_ctrl.cli", "plan", "--config", "robots/free-arm.toml", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=pathlib.Path(__file__).resolve().parents[1], stderr=subprocess.PIPE, text=True)
    time.sleep(5.0)  # past the start-up (about 0.2 s); the solve takes minutes
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "interrupted by SIGTERM" in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.iterdir())
