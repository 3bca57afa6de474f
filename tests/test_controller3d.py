"""Issue 27: the controller of section III on SE(3) x SE(3).

The chain of checks: the task's coordinates against SciPy's quaternions; its rate and
drift against central differences along the plant's own motion; the law's input, pushed
through Pinocchio's closed-chain dynamics (KKT), gives the task acceleration it commands;
the torques are eq. 47's weighted minimum norm and do not depend on the basis of the
welds' rates; the redundant robot's null-space term leaves the task alone; then whole runs.
"""

from __future__ import annotations

import numpy as np
import pytest
from reference3d import build
from scipy.spatial.transform import Rotation

import capture_ctrl as cc
from capture_ctrl.controller3d import SpatialController, reference_rotations, task_space
from capture_ctrl.sensor import Measurement
from capture_ctrl.simulate3d import _controller
from capture_ctrl.spatial import capture_state

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "src" / "capture_ctrl" / "examples" / "robots" / "spatial-dual.toml"
REDUNDANT = ROOT / "src" / "capture_ctrl" / "examples" / "robots" / "spatial-7-6.toml"


@pytest.fixture(scope="module")
def example():
    return cc.load_config(str(EXAMPLE))


@pytest.fixture(scope="module")
def model(example):
    return cc.load_model(example.robot)


@pytest.fixture(scope="module")
def motion(example, model):
    """States on the welds along 1 s of the free motion after capture, every 0.1 s."""
    q0 = capture_state(model, example.capture)
    v0, _ = model.impact_full(q0, np.zeros(model.nv), example.capture.target_twist)
    step, x, states = model.fn("step"), np.r_[q0, v0], []
    for k in range(1000):
        x = step.into(x, np.zeros(model.nv), model.c, 1e-3, example.disturbance())[0].copy()
        if k % 100 == 99:
            states.append(x.copy())
    return q0, states


def _split(model, x):
    return x[: model.nq], x[model.nq :]


def _quat_chart(quat, R_c) -> np.ndarray:
    """``2 eps`` of the turn ``R R_c^T`` (w >= 0), by SciPy."""
    qe = (Rotation.from_quat(quat) * Rotation.from_matrix(R_c).inv()).as_quat()
    return 2 * (qe[:3] if qe[3] >= 0 else -qe[:3])


def test_the_task_is_positions_and_the_quaternion_chart(model, motion):
    q0, states = motion
    ref = reference_rotations(model, q0)
    task = model.fn("task")
    R_b, R_l = ref[:9].reshape(3, 3, order="F"), ref[9:].reshape(3, 3, order="F")
    for x in states:
        q, v = _split(model, x)
        X = task(q, v, ref, model.c)[0]
        pose = model.target_pose(q)
        expect = np.r_[q[:3], _quat_chart(q[3:7], R_b), pose[:3], _quat_chart(pose[3:], R_l)]
        assert np.abs(X - expect).max() < 1e-12
    assert np.abs(task(q0, np.zeros(model.nv), ref, model.c)[0][[3, 4, 5, 9, 10, 11]]).max() < 1e-14


def test_task_rate_and_drift_equal_central_differences_along_the_plant(example, model, motion):
    """``X_dot = J_X v`` and ``X_ddot = J_X v_dot + dX`` against differences of the plant's
    steps forward and back under a held input (error O(h^2))."""
    q0, states = motion
    ref, task, step = reference_rotations(model, q0), model.fn("task"), model.fn("step")
    rng = np.random.default_rng(27)
    h = 1e-4
    for x in states[::3]:
        tau = rng.normal(size=model.nv) * 20
        q, v = _split(model, x)
        X, X_dot, J_X, dX = (a.copy() for a in task(q, v, ref, model.c)[:4])
        fwd, back = (step(x, tau, model.c, s, example.disturbance()) for s in (h, -h))
        out_f, out_b = task(*_split(model, fwd), ref, model.c), task(*_split(model, back), ref, model.c)
        assert np.abs((out_f[0] - out_b[0]) / (2 * h) - X_dot).max() < 1e-7 * max(1.0, np.abs(X_dot).max())
        assert np.abs(J_X @ v - X_dot).max() < 1e-12
        X_ddot = J_X @ model.accel(q, v, tau) + dX
        assert np.abs((out_f[1] - out_b[1]) / (2 * h) - X_ddot).max() < 1e-6 * max(1.0, np.abs(X_ddot).max())


def _law_at(ctrl: SpatialController, model, q, v, t, rng):
    """The controller's input at ``(q, v)`` with a measured output off the reference."""
    X, X_dot = (a.copy() for a in model.fn("task")(q, v, ctrl.ref, model.c)[:2])
    y = Measurement(q, v, X + rng.normal(size=12) * 0.05, X_dot + rng.normal(size=12) * 0.05)
    return y, ctrl.step(t, y).tau


def test_computed_torque_commands_the_task_acceleration_through_pinocchio(example, model, motion):
    """With the true model and no network or mu, Pinocchio's KKT dynamics driven by the
    law's input give ``X_ddot = X_d_ddot + K_v e_dot + K_p e`` (eq. 23-25 with 12 outputs);
    the base wrench does not depend on E, and the joints' torques are E's minimum norm."""
    q0, states = motion
    cfg = example.with_changes({"controller": {"name": "computed-torque-exact", "K_p": [1.0, 2.0, 3.0] * 4,
                                               "K_v": [2.0, 3.0, 4.0] * 4}})  # fmt: skip
    ctrl = _controller(cfg, model, q0)
    ref_dyn = build(cfg.robot)
    rng = np.random.default_rng(1)
    for x in states[1::3]:
        q, v = _split(model, x)
        y, tau = _law_at(ctrl, model, q, v, 3.0, rng)
        J_X, dX = (a.copy() for a in model.fn("task")(q, v, ctrl.ref, model.c)[2:4])
        X_ddot = J_X @ ref_dyn.accel(q, v, tau) + dX
        e, e_dot = ctrl.reference(3.0)[0] - y.X, -y.X_dot
        commanded = ctrl.K_v * e_dot + ctrl.K_p * e
        assert np.abs(X_ddot - commanded).max() < 1e-8 * np.abs(commanded).max()
        ts = task_space(model.fn("task")(q, v, ctrl.ref, model.c))
        assert np.abs(ts.M_X - ts.M_X.T).max() < 1e-9 * np.abs(ts.M_X).max() and np.linalg.eigvalsh(ts.M_X).min() > 0
        # eq. 47: tau / E lies in the span of N (no internal force it could drop), any E
        heavy = _controller(cfg.with_changes({"controller": {"E": list(np.linspace(0.5, 3.0, 12))}}), model, q0)
        tau_E = heavy.step(3.0, y).tau
        assert np.abs(tau_E[:6] - tau[:6]).max() < 1e-8 * np.abs(tau).max()  # the base wrench is the task's
        assert np.abs(tau_E - tau).max() > 1e-3 * np.abs(tau).max()  # the joints share the internal force by E
        w = tau_E / heavy.E
        assert np.abs(w - ts.N @ (ts.N.T @ w)).max() < 1e-9 * np.abs(w).max()
        assert np.abs(J_X @ ref_dyn.accel(q, v, tau_E) + dX - commanded).max() < 1e-8 * np.abs(commanded).max()


def _functions(path):
    """``call(name, *inputs) -> [arrays]`` of the spatial functions of the robot at ``path``, and
    its ``c``: the compiled library of the example (which the suite builds anyway), the
    expressions before compilation for another structure."""
    robot = cc.load_config(str(path)).robot
    if path == EXAMPLE:
        m = cc.load_model(robot)

        def compiled(name, *inputs):
            flat = [np.ravel(x, order="F") for x in inputs]  # matrices column-major, as CasADi's
            return [np.array(o) for o in m.fn(name).into(*flat)]

        return compiled, m.c, robot.structure
    from capture_ctrl_codegen import spatial

    f = {fn.name(): fn for fn in spatial.build_functions(robot.structure)}

    def symbolic(name, *inputs):
        out = f[name](*inputs)
        return [o.full() for o in (out if isinstance(out, tuple) else (out,))]

    return symbolic, f["prepare"](robot.vector()).full().ravel(), robot.structure


@pytest.mark.parametrize("path", [EXAMPLE, REDUNDANT], ids=["6+6", "7+6"])
def test_the_law_does_not_depend_on_the_basis_and_the_null_space_leaves_the_task(path):
    """The generated law at a random state: the same input for a basis ``N T`` of the
    welds' rates as for ``N``; for the 7 + 6 pair (n_f = 13, its expressions before
    compilation) other null-space gains change the input but not the task acceleration."""
    from capture_ctrl.controller import law_settings
    from capture_ctrl.hinf import design_hinf

    call, c, st = _functions(path)
    rng = np.random.default_rng(st.nv)
    q = np.r_[rng.normal(size=3), Rotation.random(random_state=3).as_quat(), rng.uniform(-2, 2, st.nq - 7)]
    v, ref = rng.normal(size=st.nv), Rotation.random(2, random_state=4).as_matrix().transpose(0, 2, 1).ravel()
    outs = call("task", q, v, ref, c)
    J_X, dX, M_t, h_t, N, a_p = outs[2], outs[3].ravel(), outs[5], outs[6].ravel(), outs[7], outs[8].ravel()
    K = np.linspace(1, 2, 12)
    hinf = design_hinf(K, 2 * K, np.full(24, 12.0), np.full(12, 0.2), 0.5)
    y, X_dd, w_phi, e_null = rng.normal(size=24), rng.normal(size=12), rng.normal(size=12), rng.normal(size=st.nv)

    def law(N, K_null=(1.0, 2.0)):
        s = law_settings(K, 2 * K, 0.8, True, np.linspace(1, 2, st.nv - 6), hinf.gain, hinf.BtP,
                         K_null=K_null if st.n_f > 12 else None, frozen=False)  # fmt: skip
        return call("control_law", M_t, h_t, N, a_p, J_X, dX, y, X_dd, w_phi, e_null, v, np.zeros((12, 12)), s)[
            0
        ].ravel()

    tau = law(N)
    T = rng.normal(size=(st.n_f, st.n_f)) + 3 * np.eye(st.n_f)
    assert np.abs(law(N @ T) - tau).max() < 1e-9 * np.abs(tau).max()
    if st.n_f > 12:
        other = law(N, (5.0, 7.0))
        assert np.abs(other - tau).max() > 1e-6 * np.abs(tau).max()  # a small posture term, far above rounding
        acc = [J_X @ call("accel", q, v, u, c)[0].ravel() + dX for u in (tau, other)]
        assert np.abs(acc[0] - acc[1]).max() < 1e-9 * np.abs(acc[0]).max()


def test_a_spatial_capture_is_controlled_with_its_bounds_recorded(example, tmp_path):
    """rfnn-hinf from t_on = 2 s to 6 s: the errors fall, the welds stay closed, the two
    networks' bound is recorded and within its tolerance; the file has the control arrays."""
    from capture_ctrl.cli import main

    out = tmp_path / "run.npz"
    assert main(["-q", "simulate", "--config", str(EXAMPLE), "--t-end", "6", "--out", str(out)]) == 0
    r = cc.SimResult.load(out)
    assert r.status == "complete" and r.closure.max() < 1e-9
    on = np.searchsorted(r.t, 2.0)
    err = np.abs(r.X_d - r.X)
    assert err[-1].max() < 0.3 * err[on].max()
    net = r.meta["rfnn"]
    assert net["subsystems"] == ["base", "target"] and net["err_bound_rel"] <= net["tolerance"]
    assert r.meta["hinf"]["P_eig_min"] > 0 and np.abs(r.u_rfnn[on + 1 :]).max() > 0
    assert r.tau.shape == (len(r.t), 18) and np.abs(r.tau[: on - 1]).max() == 0


@pytest.mark.slow
@pytest.mark.parametrize("path", [EXAMPLE, REDUNDANT], ids=["6+6", "7+6"])
def test_the_capture_pose_is_restored_in_20_s(path):
    """The issue's check: final position errors <= 1e-3 m, attitude errors <= 1e-3 rad for
    base and target, the welds closed to 1e-9, the bound recorded; every baseline runs."""
    cfg = cc.load_config(str(path)).with_changes({"simulation": {"t_end": 20.0}})
    r = cc.simulate(cfg)
    assert max(r.final_errors().values()) <= 1e-3 and r.closure.max() <= 1e-9
    assert r.meta["rfnn"]["err_bound_rel"] <= r.meta["rfnn"]["tolerance"]
    for name in ("no-compensation", "mu-only", "computed-torque-exact", "pd"):
        run = cc.simulate(cfg.with_changes({"controller": {"name": name}}))
        assert max(run.final_errors().values()) <= 1e-3, name


@pytest.mark.parametrize("change,match", [
    ({"controller": {"K_p": [1.0] * 5}}, r"controller.K_p must be a list of 6 or 12 numbers"),
    ({"controller": {"K_p": [1.0, 2.0] * 3}}, r"controller.K_p must have 12 entries for this robot"),
    ({"scenario": {"bias": [1.0, 0.0, 0.0]}}, r"scenario.bias must have 6 entries for this robot"),
    ({"scenario": {"move": [0.1, 0.2] * 3}}, r"scenario.move must have 12 entries for this robot"),
    ({"scenario": {"model_grip_factor": {"lft": 0.9}}}, r"model_grip_factor.lft names no gripping arm.*'left'"),
    ({"controller": {"model": "guessed"}}, r"controller.model must be one of nominal, identified, got .guessed."),
])  # fmt: skip
def test_bad_spatial_controller_settings_are_one_line_errors(example, change, match):
    with pytest.raises(cc.ConfigError, match=match):
        example.with_changes(change)


def test_an_attitude_beyond_the_chart_stops_the_run_by_name(example, model, motion):
    q0, _ = motion
    ctrl = _controller(example, model, q0)
    q = q0.copy()
    q[3:7] = Rotation.from_rotvec([0.0, 0.0, 3.1]).as_quat()  # the base turned by 178 degrees
    with pytest.raises(cc.SimulationError, match=r"the base has turned 177.6 degrees from its capture attitude"):
        _law_at(ctrl, model, q, np.zeros(model.nv), 3.0, np.random.default_rng(0))


def test_compare_and_plot_take_a_spatial_robot(tmp_path):
    """`compare` writes the pose errors of each controller; `plot` draws the pose errors."""
    import csv

    from capture_ctrl.cli import main

    out = tmp_path / "c"
    assert main(["-q", "compare", "--config", str(EXAMPLE), "--controllers", "rfnn-hinf,pd", "--t-end", "2.5",
                 "--out-dir", str(out)]) == 0  # fmt: skip
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert [r["controller"] for r in rows] == ["rfnn-hinf", "pd"]
    run = cc.SimResult.load(out / "runs" / "pd.npz")
    assert float(rows[1]["final_target_attitude"]) == pytest.approx(run.final_errors()["target_attitude"])
    assert "final_base_position" in (out / "metrics.md").read_text()
    assert main(["-q", "plot", str(out / "runs" / "pd.npz"), "--out", str(tmp_path / "f"), "--no-gif"]) == 0
    assert (tmp_path / "f" / "pose_errors.png").is_file()


@pytest.mark.slow
def test_the_spatial_export_replays_the_python_loop(tmp_path):
    """The issue's check: `export-controller` of a spatial robot; `make check` replays the
    Python loop's torques to 1e-9 (the C controller: two networks, the generated task and law)."""
    import shutil
    import subprocess

    from capture_ctrl.cli import main

    if shutil.which("make") is None or shutil.which("cc") is None:
        pytest.skip("needs make and a C compiler")
    out = tmp_path / "exp"
    assert main(["-q", "export-controller", "--config", str(EXAMPLE), "--t-end", "3.5", "--out", str(out)]) == 0
    done = subprocess.run(["make", "-s", "-j2", "-C", str(out), "check"], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    err = float(done.stdout.split("largest torque error ")[1].split()[0])
    assert err <= 1e-9 and done.stdout.count("network: ranks") == 2
    replay = __import__("json").loads((out / "replay.json").read_text())
    assert replay["columns"][2] == "v[18]" and replay["rfnn"]["subsystems"] == ["base", "target"]


def _pinocchio_period(ref, q0, v0, tau, h):
    """Pinocchio's KKT dynamics from (q0, v0) under the constant input ``tau`` for ``h`` s
    (DOP853, rtol 1e-12): a plant that shares nothing with the compiled step."""
    import pinocchio as pin
    from scipy.integrate import solve_ivp

    nq = ref.robot.nq

    def f(_, y):
        q, v = y[:nq], y[nq:]
        x, yq, z, s = q[3:7]
        w = v[3:6]
        dq = 0.5 * np.array([s * w[0] + yq * w[2] - z * w[1], s * w[1] + z * w[0] - x * w[2],
                             s * w[2] + x * w[1] - yq * w[0], -(x * w[0] + yq * w[1] + z * w[2])])  # fmt: skip
        R = pin.Quaternion(s, x, yq, z).toRotationMatrix()
        return np.r_[R @ v[:3], dq, v[6:], ref.accel(q, v, tau)]

    return solve_ivp(f, (0, h), np.r_[q0, v0], method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]


def test_saved_spatial_torques_replay_on_pinocchio_by_the_documented_convention(example, tmp_path):
    """Issue 34, item 5: ``tau[k]`` is the input held from ``t[k]`` on (docs/results.md), in 3D
    as in planar runs. Each saved period's input, applied by Pinocchio's closed-chain
    dynamics from the saved state at ``t[k]``, gives the saved state at ``t[k+1]`` (1e-9);
    the input of the next sample (the convention one period late) does not."""
    from capture_ctrl.cli import main

    cfg = tmp_path / "c.toml"  # a control period of 10 plant steps, sampled once each, from t = 0.02 s
    cfg.write_text(EXAMPLE.read_text().replace("t_end = 20.0", "t_end = 0.15\nsample_rate = 100.0")
                   + "\n[controller]\nrate = 100.0\nt_on = 0.02\n")  # fmt: skip
    out = tmp_path / "run.npz"
    assert main(["-q", "simulate", "--config", str(cfg), "--out", str(out)]) == 0
    r = cc.SimResult.load(out)
    assert r.success and np.ptp(r.tau[2:], axis=0).max() > 1.0  # the input changes from period to period
    ref = build(example.robot)
    worst = late = 0.0
    for k in range(1, len(r.t) - 1):
        h = r.t[k + 1] - r.t[k]
        y = _pinocchio_period(ref, r.q[k], r.v[k], r.tau[k], h)
        y_late = _pinocchio_period(ref, r.q[k], r.v[k], r.tau[k + 1], h)
        want = np.r_[r.q[k + 1], r.v[k + 1]]
        worst, late = max(worst, np.abs(y - want).max()), max(late, np.abs(y_late - want).max())
    assert worst < 1e-9, worst
    assert late > 1e-6, late
