"""A closed chain regular where the real chain is (issue 21).

The paper's partition of eq. 12-17 (the right arm's joints dependent) is singular where
the right arm is straight; the chain is not. The plant, ``accel`` and ``impact_full``
use no partition; the controller changes its partition where the robot's own is
ill-conditioned. The references are Pinocchio's full-coordinate KKT systems (the target a
free body, the welds as constraints), integrated by SciPy's DOP853.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import reference as ref
from conftest import assert_close
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as hst
from test_robots import random_robot

import capture_ctrl as cc
from capture_ctrl import controller as controller_module
from capture_ctrl.capture import capture_pose
from capture_ctrl.controller import Controller
from capture_ctrl.plant import Plant
from capture_ctrl.sensor import Measurement
from capture_ctrl.trajectory import Reference
from capture_ctrl_core.structure import Structure

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
CLOSED_EXAMPLES = ["paper", "redundant", "asymmetric", "free-arm"]  # single-arm has no second weld


def _full_state(sys, q, qd):
    """``[q; q_l]`` and ``[qd; ql_dot]`` of the Pinocchio system, from its own kinematics."""
    q_full = np.concatenate([q, ref.load_pose_from_primary(sys, q)])
    A, _ = ref.constraint_jacobian(sys, q_full)
    n = len(q)
    ql_dot = -np.linalg.lstsq(A[:, n:], A[:, :n] @ qd, rcond=None)[0]
    return q_full, np.concatenate([qd, ql_dot])


def _relative_drift(inv: np.ndarray) -> np.ndarray:
    """Largest change of energy and of each momentum over a run, relative to its scale."""
    scale = np.maximum(np.abs(inv).max(axis=0), 1e-300)
    scale[1:] = max(scale[1:].max(), 1e-300)  # momenta: relative to the largest one
    return np.abs(inv - inv[0]).max(axis=0) / scale


@pytest.fixture(scope="module")
def paper_free_20s():
    c = cc.Config.preset("corrected").with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 20.0}})
    return cc.simulate(c)


def test_paper_free_motion_crosses_the_straight_right_arm_conserving_invariants(paper_free_20s):
    r = paper_free_20s
    th5 = r.q[:, 7]
    crossing = np.flatnonzero(np.sign(th5[1:]) != np.sign(th5[:-1]))
    assert crossing.size and 10.5 < r.t[crossing[0]] < 11.3  # the posture the paper's partition cannot pass
    assert r.status == "complete"
    assert _relative_drift(r.invariants).max() < 1e-9
    assert r.closure.max() < 1e-10  # the free phase's samples: its dense output's interpolation error


def test_paper_free_motion_through_the_straight_arm_against_a_kkt_integration(paper_free_20s, model):
    """The whole 20 s from the run's own post-impact state, against Pinocchio KKT + DOP853."""
    r = paper_free_20s
    sys = ref.build(cc.Params.paper())
    q_full, v_full = _full_state(sys, r.q[0], r.qd[0])
    sol = ref.kkt_free_motion(sys, q_full, v_full, r.t[-1], rtol=1e-12)
    assert sol.success
    y = sol.sol(r.t)
    X_ref = np.vstack([y[:3], y[9:12]]).T
    assert_close(r.X, X_ref, rtol=0, atol=1e-8, what="X vs KKT over 20 s, through th5 = 0 at 10.9 s")


@pytest.mark.parametrize("name", CLOSED_EXAMPLES + ["single-arm"])
def test_every_example_moves_freely_for_20_s(name):
    c = cc.Config.from_toml(ROBOTS / f"{name}.toml").with_changes(
        {"controller": {"name": "none"}, "simulation": {"t_end": 20.0}}
    )
    r = cc.simulate(c)
    assert r.status == "complete", r.message
    assert _relative_drift(r.invariants).max() < 1e-9, name
    assert r.closure.max() < 1e-10  # (the steps' ends are on the welds to rounding)


def _near_straight_states(config: cc.Config, sigmas=(1e-1, 1e-2, 1e-3)):
    """Welded states of ``config``'s robot whose second gripping arm is nearly straight: its
    inner joints scaled toward 0 by continuation, the other joints of the gripping arms
    closing the welds (Pinocchio kinematics, least-norm Newton). Yields ``(q, sigma)`` with sigma that arm's smallest
    singular value."""
    robot, model = config.robot, cc.load_model(config.robot)
    st = robot.structure
    sys = ref.build(robot)
    q = capture_pose(robot, config.capture).q.copy()
    arm = st.gripping[1]
    inner = list(st.joints(arm))[1:-1]
    start = q[inner].copy()
    closing = [i for k in st.gripping for i in st.joints(k) if i not in inner]
    targets = list(sigmas)
    for s in np.geomspace(1.0, 1e-5, 60):
        q[inner] = s * start
        q = ref.close_welds(sys, q, closing)[: robot.n]
        sigma = model.arm_singular_values(q)[robot.arms[arm].name]
        if targets and sigma <= targets[0]:
            targets.pop(0)
            yield q.copy(), sigma
        if not targets:
            return
    raise AssertionError(f"{config.name}: the arm does not get straight enough")


@pytest.mark.parametrize("name", CLOSED_EXAMPLES)
def test_accel_and_impact_near_a_straight_arm_against_kkt(name):
    """Relative 1e-9 of the KKT references down to a singular value of 1e-3 of the arm's own
    Jacobian, where the robot's fixed partition has none of that accuracy."""
    config = cc.Config.from_toml(ROBOTS / f"{name}.toml")
    model = cc.load_model(config.robot)
    sys = ref.build(config.robot)
    rng = np.random.default_rng(21)
    seen = []
    for q, sigma in _near_straight_states(config):
        seen.append(sigma)
        q_full = np.concatenate([q, ref.load_pose_from_primary(sys, q)])
        for _ in range(2):
            v = ref.admissible_rates(sys, q_full, rng.normal(scale=0.3, size=model.n_f))
            _check_accel_and_impact(model, sys, q_full, v, rng, f"{name}, sigma {sigma:.1e}")
    assert min(seen) <= 1e-3


def _check_accel_and_impact(model, sys, q_full, v, rng, what: str) -> None:
    """``accel`` and ``impact_full`` at a welded state within 1e-9 of Pinocchio's KKT systems."""
    n, q = model.n, q_full[: model.n]
    tau = rng.normal(scale=30, size=n)
    a_ref = ref.kkt_accel(sys, q_full, v, tau)[:n]
    assert_close(model.accel(q, v[:n], tau), a_ref, rtol=1e-9, atol=1e-9 * np.abs(a_ref).max(), what=f"accel {what}")
    v_pre = np.concatenate([rng.normal(scale=0.2, size=n), rng.normal(scale=0.4, size=3)])
    v_post = ref.kkt_impact(sys, q_full, v_pre)
    for got, exp in zip(model.impact_full(q, v_pre[:n], v_pre[n:]), (v_post[:n], v_post[n:])):
        assert_close(got, exp, rtol=1e-9, atol=1e-9 * np.abs(v_post).max(), what=f"impact {what}")


def test_a_fixed_partition_is_ill_conditioned_where_the_chain_is_not(model):
    """At the paper robot's straight right arm G_R is singular; A_w and M_N are not."""
    config = cc.Config.preset("corrected")
    q, sigma = list(_near_straight_states(config, sigmas=(1e-3,)))[0]
    assert np.linalg.cond(model.G_R(q)) > 1e3
    assert np.linalg.cond(model.A_w(q)) < 10
    assert np.linalg.cond(model.null_basis(q)[1]) < 1e5
    model.check_chain(0.0, q, 1e8)  # the plant's guard passes
    best = model.structure.dependent_of(model.best_partition(q))
    assert best != model.dependent
    assert np.linalg.cond(model.A_w(q)[:, [i - 3 for i in best]]) < 100


@pytest.mark.parametrize("controller", ["no-compensation", "mu-only", "computed-torque-exact"])
def test_torques_do_not_depend_on_the_partition(model, capture_q, controller, monkeypatch):
    """Eq. 31 and 47 in two partitions (right arm dependent, left arm dependent): the same tau."""
    monkeypatch.setattr(controller_module, "PARTITION_RETURN", 0.0)  # keep the partition it is given
    c = cc.Config.preset("corrected").with_changes({"controller": {"name": controller}}).controller
    rng = np.random.default_rng(3)
    reference = Reference(model.X(capture_q), np.zeros(6))
    for _ in range(5):
        q = ref.close_welds(ref.build(cc.Params.paper()), capture_q + rng.normal(scale=0.05, size=9), [6, 7, 8])[:9]
        qd = model.qd_full(q, rng.normal(scale=0.1, size=6))[0]
        y = Measurement(q=q, qd=qd, X=model.X(q), X_dot=model.outputs(q, qd)[1])
        taus = []
        for dependent in ([6, 7, 8], [3, 4, 5], [4, 5, 8]):
            ctrl = Controller(c, model, reference, capture_q)
            ctrl._set_partition(model.structure.partition(dependent))
            taus.append(ctrl.step(2.0, y).tau)
            assert ctrl.partition_changes == []
        for tau in taus[1:]:
            assert_close(tau, taus[0], rtol=1e-10, atol=1e-10 * np.abs(taus[0]).max(), what="tau in two partitions")


def test_controller_changes_partition_where_its_own_is_singular(model, capture_q):
    config = cc.Config.preset("corrected").with_changes({"controller": {"name": "no-compensation"}})
    q, _ = list(_near_straight_states(config, sigmas=(1e-4,)))[0]
    ctrl = Controller(config.controller, model, Reference(model.X(capture_q), np.zeros(6)), capture_q)
    qd = np.zeros(9)
    y = Measurement(q=q, qd=qd, X=model.X(q), X_dot=np.zeros(6))
    tau = ctrl.step(2.0, y).tau
    assert np.all(np.isfinite(tau))
    assert len(ctrl.partition_changes) == 1 and "th5" not in ctrl.partition_changes[0][1]
    # the same tau as the law evaluated in a partition chosen by hand
    other = Controller(config.controller, model, Reference(model.X(capture_q), np.zeros(6)), capture_q)
    other._set_partition(model.structure.partition([3, 4, 5]))
    assert_close(tau, other.step(2.0, y).tau, rtol=1e-8, atol=1e-8 * np.abs(tau).max(), what="tau at th5 = 0")
    # and back home away from the singular posture
    y = Measurement(q=capture_q, qd=qd, X=model.X(capture_q), X_dot=np.zeros(6))
    ctrl.step(2.001, y)
    assert len(ctrl.partition_changes) == 2 and ctrl.partition_changes[1][1] == ["th4", "th5", "th6"]


STRUCTURES = [Structure.from_slug(s) for s in ("3g-3g", "4g-3g", "3g-3g-3f", "3g-3g-3g", "3f-3g-3g", "5g-3g")]


_SLOW_HEALTH = [HealthCheck.too_slow, HealthCheck.filter_too_much]


@settings(max_examples=2, deadline=None, suppress_health_check=_SLOW_HEALTH)
@given(hst.sampled_from(STRUCTURES), hst.integers(0, 2**31))
def test_random_robots_move_through_a_straight_arm_conserving_invariants(structure, seed):
    """Random descriptions started with a gripping arm bent by a few degrees, moving so that it
    passes through straight: 20 s of free motion conserve energy and momenta (2 examples here,
    5 in the slow test below)."""
    _move_through_a_straight_arm(structure, seed)


@pytest.mark.slow
@settings(max_examples=5, deadline=None, suppress_health_check=_SLOW_HEALTH)
@given(hst.sampled_from(STRUCTURES), hst.integers(0, 2**31))
def test_more_random_robots_move_through_a_straight_arm_conserving_invariants(structure, seed):
    _move_through_a_straight_arm(structure, seed)


def _move_through_a_straight_arm(structure, seed) -> None:
    rng = np.random.default_rng(seed)
    arm = structure.gripping[1]
    robot, q = random_robot(rng, structure, straighten=arm)
    model = cc.load_model(robot)
    assume(np.linalg.cond(model.null_basis(q)[1]) < 1e6 and np.linalg.cond(model.A_w(q)) < 1e6)  # a regular chain
    plant = Plant(model)
    inner = list(structure.joints(arm))[1:-1]
    N, _ = model.null_basis(q)
    # rates that open the bend: a basis direction with the largest inner-joint component
    k = int(np.argmax(np.abs(N[inner[0]])))
    qd = -np.sign(N[inner[0], k] * q[inner[0]]) * N[:, k] * 0.5 / max(abs(N[inner[0], k]), 1e-3)
    x, tau = np.concatenate([q, qd]), np.zeros(model.n)
    inv, signs = [plant.outputs(x)[3].copy()], [np.sign(q[inner[0]])]
    # 0.5 ms: RK4's own energy error (h^4) of a light random robot can reach 1e-9 at 1 ms
    # (16 times less at 0.5 ms); the crossing itself costs nothing
    for i in range(1, 40001):
        x = plant.step(x, tau, 5e-4)
        signs.append(np.sign(x[inner[0]]))
        if i % 20 == 0:
            inv.append(plant.outputs(x)[3].copy())
    assume(np.any(np.diff(signs) != 0))  # it did pass through straight
    assert np.all(np.isfinite(x))
    assert _relative_drift(np.array(inv)).max() < 1e-9
    assert model.closure(x[: model.n]) < 1e-10


def test_point_mass_links_and_angles_on_the_capture_branch(tmp_path):
    """A link of zero central inertia is valid physics; grips near +-pi keep X on the branch
    of the [capture] angle."""
    head, left, right_and_capture = (ROBOTS / "paper.toml").read_text().split("[[robot.arms]]")
    right, capture = right_and_capture.split("[capture]")
    text = head + "[[robot.arms]]" + right + "[[robot.arms]]" + left + "[capture]" + capture  # right arm primary
    path = tmp_path / "point.toml"
    path.write_text(text.replace("inertia = 2.0", "inertia = 0.0", 1).replace("th_l = 0.0", "th_l = 0.1"))
    config = cc.Config.from_toml(path).with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 0.5}})
    assert config.robot.arms[0].grip.alpha == pytest.approx(math.pi)
    assert min(link.inertia for arm in config.robot.arms for link in arm.links) == 0.0
    r = cc.simulate(config)
    assert r.status == "complete"
    assert r.X_d[0, 5] == pytest.approx(0.1, abs=1e-12) and abs(r.X[0, 5] - 0.1) < 1e-12
    assert np.abs(np.diff(r.X[:, 5])).max() < 0.1  # continuous in time
    assert math.isfinite(r.invariants[-1, 0])


HELD_OUT_LIKE = [  # the held-out kinds: (structure, options)
    ("3f-3g-3g", {}),  # a free arm listed first
    ("5g-3g", {}),
    ("3g-3g", {"primary_alpha": math.pi - 1e-3, "point_mass": True}),  # grips near +-pi, a zero-inertia link
    ("4g-3g", {"target_mass": 5000.0}),  # a 4-link arm on a heavy target
]


@pytest.mark.parametrize("slug,options", HELD_OUT_LIKE, ids=[h[0] for h in HELD_OUT_LIKE])
@pytest.mark.parametrize("seed", [1, 2])
def test_random_welded_states_near_a_straight_arm_against_pinocchio(slug, options, seed):
    """M, H qd, accel and impact_full within 1e-9 relative of Pinocchio and its KKT systems,
    the second gripping arm bent by 5e-2 down to 5e-4 rad."""
    structure = Structure.from_slug(slug)
    arm = structure.gripping[1]
    for bend in (5e-2, 5e-3, 5e-4):
        rng = np.random.default_rng([seed, int(-math.log10(bend))])
        for _ in range(50):  # a pose whose chain is regular (the random primary arm may not be)
            robot, q = random_robot(rng, structure, straighten=arm, bend=bend, **options)
            model = cc.load_model(robot)
            if model.chain_guards(q).max() < 1e7:
                break
        sys, sys_r = ref.build(robot), ref.build(robot, with_load=False)
        n = model.n
        q_full = np.concatenate([q, ref.load_pose_from_primary(sys, q)])
        M_ref = ref.mass_matrix(sys_r, q)
        assert_close(model.M(q), M_ref, rtol=1e-9, atol=1e-9 * np.abs(M_ref).max(), what=f"{slug} M")
        v = ref.admissible_rates(sys, q_full, rng.normal(scale=0.3, size=model.n_f))
        h = ref.nonlinear(sys_r, q, v[:n])
        assert_close(model.H(q, v[:n]) @ v[:n], h, rtol=1e-9, atol=1e-9 * np.abs(h).max(), what=f"{slug} H qd")
        _check_accel_and_impact(model, sys, q_full, v, rng, f"{slug}, bend {bend:g}")


def test_a_chain_with_a_freely_spinning_point_mass_stops_at_once_and_writes_nothing(tmp_path, capsys):
    """A point mass at its own joint (zero inertia, com = 0) on a free arm: N^T M_t N is
    singular; the run stops at t = 0 naming it, and no empty result file is left."""
    import re as _re

    from capture_ctrl import cli

    text = (ROBOTS / "free-arm.toml").read_text()
    head, tool = text.split('name = "tool"')
    last = [line for line in tool.splitlines() if "length" in line][-1]
    point = _re.sub(r"com = [0-9.]+", "com = 0.0", _re.sub(r"inertia = [0-9.]+", "inertia = 0.0", last))
    p = tmp_path / "point.toml"
    p.write_text(head + 'name = "tool"' + tool.replace(last, point, 1))
    out = tmp_path / "r.npz"
    assert cli.main(["simulate", "--config", str(p), "--no-control", "--t-end", "1", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "the closed chain's mass matrix N^T M_t N has condition number" in err and err.count("\n") == 1
    assert not out.exists()
