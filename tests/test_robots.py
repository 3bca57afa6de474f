"""Any planar robot from a description (issue 14): schema, dynamics against Pinocchio,
closed-chain acceleration against a KKT solve, the impact against a projection, free
motion invariants, and the controller on every example robot."""

from __future__ import annotations

import math
import re
import zlib
from pathlib import Path

import numpy as np
import pytest
import reference as ref
from conftest import assert_close
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import capture_ctrl as cc
from capture_ctrl import cli
from capture_ctrl_core.structure import Structure

ROBOTS = Path(__file__).resolve().parents[1] / "robots"
EXAMPLES = ["paper", "single-arm", "redundant", "asymmetric", "free-arm"]


@pytest.fixture(scope="module")
def examples():
    return {name: cc.Config.from_toml(ROBOTS / f"{name}.toml") for name in EXAMPLES}


# --- the description ------------------------------------------------------------------


def test_paper_description_is_the_paper_robot(examples):
    r = examples["paper"].robot
    assert r.structure == cc.Robot.paper().structure
    assert np.array_equal(r.vector(), cc.Robot.paper().vector())
    assert r.to_params() == cc.Params.paper()


def test_description_round_trips(tmp_path, examples):
    for name, cfg in examples.items():
        p = tmp_path / f"{name}.toml"
        cfg.to_toml(p)
        back = cc.Config.from_toml(p)
        assert back.robot == cfg.robot and back.as_tables() == cfg.as_tables(), name
        assert cc.Robot.from_mapping(cfg.robot.as_dict()) == cfg.robot


ARM = '{ name = "a", mount = { d = 1.0, psi = 0.0 }, grip = { x = 0.0, y = -0.5, alpha = 1.57 }, links = LINKS }'
LINK = "{ length = 2.0, mass = 10.0, inertia = 5.0, com = 0.5 }"


def _robot_file(tmp_path, arm=ARM, links=(LINK,) * 3, extra=""):
    text = ("[robot]\nbase = { mass = 200.0, inertia = 50.0 }\ntarget = { mass = 50.0, inertia = 20.0 }\n"
            f"arms = [{arm.replace('LINKS', '[' + ', '.join(links) + ']')}]\n{extra}"
            "[capture]\nx0 = 0.0\ny0 = 0.0\nth0 = 0.0\nx_l = 0.0\ny_l = 4.0\nth_l = 0.0\n")  # fmt: skip
    p = tmp_path / "r.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "arm,links,match",
    [
        (ARM.replace(", grip = { x = 0.0, y = -0.5, alpha = 1.57 }", ""), (LINK,) * 3, "no arm of the robot grips"),
        (ARM.replace("psi", "psy"), (LINK,) * 3, "unknown key .*mount.psy.*did you mean 'psi'"),
        (ARM, (LINK.replace("com = 0.5", "com = 1.5"),) * 3, r"robot.arms\[0\].links\[0\].com must be in \[0, 1\]"),
        (
            ARM,
            (LINK, LINK.replace("mass = 10.0", "mass = -1.0")),
            r"robot.arms\[0\].links\[1\].mass must be > 0 \[kg\]",
        ),
        (ARM, (), "has 0 links; 1 to 8 are supported"),
        (ARM, (LINK,) * 9, "has 9 links; 1 to 8 are supported"),
        (ARM.replace("grip", "gripp"), (LINK,) * 3, "unknown key .*gripp.*did you mean 'grip'"),
        (ARM.replace('name = "a"', 'name = "a b"'), (LINK,) * 3, "arm name must be a word"),
    ],
)
def test_bad_descriptions_are_one_line_errors(tmp_path, capsys, arm, links, match):
    p = _robot_file(tmp_path, arm, links)
    with pytest.raises(cc.ConfigError, match=match):
        cc.Config.from_toml(p)
    assert cli.main(["simulate", "--config", str(p), "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_flat_keys_still_describe_the_paper_robot(examples):
    flat = cc.Config.preset("corrected")
    assert flat.robot.structure == examples["paper"].robot.structure
    assert np.array_equal(flat.robot.vector(), examples["paper"].robot.vector())


def test_a_description_alone_is_a_runnable_scenario(tmp_path, capsys):
    out = tmp_path / "r.npz"
    code = cli.main(
        ["simulate", "--config", str(ROBOTS / "single-arm.toml"), "--t-end", "2.5", "--out", str(out), "-q"]
    )
    assert code == 0, capsys.readouterr().err
    r = cc.SimResult.load(out)
    assert r.q.shape[1] == 6 and r.tau.shape[1] == 6 and r.meta["structure"] == "3g"
    assert r.meta["columns"]["q"]["columns"] == ["x0", "y0", "th0", "th1", "th2", "th3"]


def test_fewer_than_six_degrees_of_freedom_is_refused(tmp_path, capsys):
    two = '{ name = "b", mount = { d = 1.0, psi = 3.1 }, grip = { x = -0.5, y = 0.0, alpha = 0.0 }, links = LINKS2 }'
    p = _robot_file(tmp_path, ARM + ", " + two.replace("LINKS2", f"[{LINK}, {LINK}]"))
    cfg = cc.Config.from_toml(p)
    assert cfg.robot.structure.n_f == 5
    code = cli.main(["simulate", "--config", str(p), "--out", str(tmp_path / "x.npz")])
    err = capsys.readouterr().err
    assert code == 2 and "has 5 degrees of freedom, fewer than the 6" in err and err.count("\n") == 1


# --- dynamics against Pinocchio ----------------------------------------------------------------


def random_robot(rng, structure: Structure, straighten: int | None = None, bend: float = 0.05,
                 primary_alpha: float | None = None, point_mass: bool = False,
                 target_mass: float | None = None) -> tuple[cc.Robot, np.ndarray]:  # fmt: skip
    """Random numbers on ``structure`` and a random pose that the welds close at: the
    primary grip is random, every other grip is put where that arm's tip is. With
    ``straighten``, that arm's inner joints are bent by at most ``bend`` rad;
    ``primary_alpha`` fixes the primary grip angle, ``point_mass`` gives the first link
    zero central inertia, ``target_mass`` fixes the target's mass."""
    arms = []
    for k, a in enumerate(structure.arms):
        links = tuple(cc.Link(rng.uniform(0.4, 2.5), rng.uniform(1, 15), rng.uniform(0.2, 6), rng.uniform(0.1, 0.9))
                      for _ in range(a.n_links))  # fmt: skip
        if point_mass and k == 0:
            links = (cc.Link(links[0].length, links[0].mass, 0.0, links[0].com), *links[1:])
        grip = None
        if a.grips:  # (the draws in this order, so that seeded robots stay the same)
            x, y, alpha = rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7), rng.uniform(-math.pi, math.pi)
            grip = cc.Grip(x, y, primary_alpha if primary_alpha is not None and k == structure.primary else alpha)
        arms.append(cc.Arm(f"a{k}", rng.uniform(0.3, 1.5), rng.uniform(-math.pi, math.pi), links, grip))
    m0, I0, m_l, I_l = rng.uniform(50, 300), rng.uniform(10, 80), rng.uniform(5, 150), rng.uniform(2, 60)
    robot = cc.Robot(m0, I0, m_l if target_mass is None else target_mass, I_l, tuple(arms))
    q = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-math.pi, math.pi, robot.n - 2)])
    if straighten is not None:
        inner = list(structure.joints(straighten))[1:-1]
        q[inner] = rng.uniform(-bend, bend, len(inner))
    sys = ref.build(robot)
    q_l = ref.load_pose_from_primary(sys, q)
    c, s = math.cos(q_l[2]), math.sin(q_l[2])
    for k in structure.gripping[1:]:  # weld the other arms where their tips are
        tip, phi = ref.frame_pose(sys, np.concatenate([q, q_l]), f"tip{k}")
        local = np.array([[c, s], [-s, c]]) @ (tip - q_l[:2])
        a = arms[k]
        arms[k] = cc.Arm(a.name, a.d, a.psi, a.links, cc.Grip(local[0], local[1], phi - q_l[2]))
    return cc.Robot(robot.base_mass, robot.base_inertia, robot.target_mass, robot.target_inertia, tuple(arms)), q


STRUCTURES = [Structure.from_slug(s) for s in ("3g-3g", "3g", "4g-3g", "3g-3g-3f", "3g-2g")]


def _check_against_pinocchio(robot: cc.Robot, q: np.ndarray, rng) -> None:
    model = cc.load_model(robot)
    n, nf = model.n, model.n_f
    sys, sys_r = ref.build(robot), ref.build(robot, with_load=False)
    q_full = np.concatenate([q, ref.load_pose_from_primary(sys, q)])
    assert np.abs(ref.weld_residual(sys, robot, q_full)).max() < 1e-9
    assert model.closure(q) < 1e-9
    M_ref = ref.mass_matrix(sys_r, q)
    assert_close(model.M(q), M_ref, rtol=1e-9, atol=1e-9 * np.abs(M_ref).max(), what=f"M {robot.structure.slug}")
    qd = rng.normal(size=n)
    h = ref.nonlinear(sys_r, q, qd)
    assert_close(model.H(q, qd) @ qd, h, rtol=1e-9, atol=1e-9 * np.abs(h).max(), what="H qd vs RNEA")
    idx = list(model.independent)
    full_idx = idx  # the robot's independent coordinates index the full system too (robot first)
    pr = ref.projection(sys, q_full, rng.normal(scale=0.3, size=nf), full_idx)
    tau = rng.normal(scale=30, size=n)
    a_ref = ref.kkt_accel(sys, q_full, pr.v, tau)
    a = model.accel(q, pr.v[:n], tau)
    assert_close(a, a_ref[:n], rtol=1e-8, atol=1e-9 * max(1.0, np.abs(a_ref).max()), what="accel vs KKT")
    qd_pre, ql_pre = rng.normal(scale=0.2, size=n), rng.normal(scale=0.4, size=3)
    v_post = ref.plastic_impact(sys, q_full, np.concatenate([qd_pre, ql_pre]), full_idx)
    qd_post, ql_post = model.impact_full(q, qd_pre, ql_pre)
    assert_close(qd_post, v_post[:n], rtol=1e-9, atol=1e-10, what="impact robot rates")
    assert_close(ql_post, v_post[n:], rtol=1e-9, atol=1e-10, what="impact load rates")


@pytest.mark.parametrize("structure", STRUCTURES, ids=[s.slug for s in STRUCTURES])
def test_random_robots_against_pinocchio(structure):
    rng = np.random.default_rng(zlib.crc32(structure.slug.encode()))  # hash() of a str changes per process
    done = 0
    while done < 4:
        robot, q = random_robot(rng, structure)
        model = cc.load_model(robot)
        if not model.guards(q, np.zeros(model.n_f)).max() <= 1e6:  # keep well-conditioned states (NaN: not)
            continue
        _check_against_pinocchio(robot, q, rng)
        done += 1


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(STRUCTURES), st.integers(0, 2**31))
def test_hypothesis_descriptions_against_pinocchio(structure, seed):
    rng = np.random.default_rng(seed)
    robot, q = random_robot(rng, structure)
    model = cc.load_model(robot)
    if not model.guards(q, np.zeros(model.n_f)).max() <= 1e6:  # NaN (a failed Cholesky bound) is not
        return
    _check_against_pinocchio(robot, q, rng)


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_capture_conserves_momentum_and_energy(examples, name):
    c = examples[name].with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 0.5}})
    r = cc.simulate(c)
    imp = r.meta["impact"]
    assert_close(imp["invariants_post"][1:], imp["invariants_pre"][1:], rtol=1e-10, atol=1e-9, what="impact momenta")
    for k in range(4):
        assert_close(r.invariants[:, k], np.full(len(r.t), r.invariants[0, k]), rtol=1e-9, atol=1e-10, what=name)
    assert r.closure.max() < 1e-10  # the free phase's samples: its dense output between projected steps


@pytest.mark.parametrize("name", EXAMPLES)
def test_controller_restores_the_capture_pose_of_every_example(examples, name):
    r = cc.simulate(examples[name])
    assert r.success
    e = np.abs(r.X_d[-1] - r.X[-1]).max()
    assert np.abs(r.X_d - r.X)[r.t >= 2.0].max() > 1e-2  # it had something to do
    assert e <= 1e-3, (name, e)
    assert r.closure.max() <= 1e-9


def test_compare_show_plot_and_report_for_a_robot_of_another_size(tmp_path, capsys):
    """Three joints instead of six: metrics, the summary, the tables and the figures follow."""
    cfg = ROBOTS / "single-arm.toml"
    out = tmp_path / "cmp"
    code = cli.main(["compare", "--config", str(cfg), "--controllers", "rfnn-hinf,pd", "--t-end", "3",
                     "--out-dir", str(out), "-q"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert "peak_tau3" in (out / "metrics.csv").read_text() and "peak_tau4" not in (out / "metrics.csv").read_text()
    assert cli.main(["show", str(out / "runs" / "pd.npz")]) == 0
    assert "tau3" in capsys.readouterr().out
    assert cli.main(["plot", "--results", str(out), "--no-gif", "-q"]) == 0
    assert cli.main(["report", "--results", str(out), "-q"]) == 0
    assert "Robot `3g`" in (out / "report.md").read_text()


def test_scenarios_apply_to_any_robot(examples):
    """unknown-target scales the target, and a grip factor the grip of the arm it names (an
    arm the robot lacks is refused: test_a_setting_of_an_arm_that_does_not_exist...)."""
    for name, grip in (("single-arm", {"arm": 1.1}), ("free-arm", {"right": 0.9})):
        changes = {"simulation": {"t_end": 2.2}, "scenario": {"model_grip_factor": grip}}
        c = examples[name].with_scenario("unknown-target+noisy").with_changes(changes)
        r = cc.simulate(c, check=False)
        assert r.success, (name, r.message)
        assert c.controller_robot.target_mass == 0.5 * c.robot.target_mass


@pytest.mark.slow
def test_every_controller_restores_the_redundant_robot(tmp_path):
    """The baselines too: the constant-gain pd takes its task matrix at the capture pose and
    projects it on the current task space, so it does not drive the internal motion."""
    from capture_ctrl.compare import compare
    from capture_ctrl.names import COMPARED

    cfg = cc.Config.from_toml(ROBOTS / "redundant.toml")
    _, rows = compare(cfg, list(COMPARED), tmp_path, quiet=True)
    assert {r["controller"]: r["restored"] for r in rows} == dict.fromkeys(COMPARED, True)


@pytest.mark.parametrize("arms,match", [
    ("[]", r"a robot description needs 1 to 4 arms \(\[\[robot.arms\]\] tables\), got none"),
    ("[" + ", ".join([ARM.replace('"a"', f'"a{k}"').replace("y = -0.5", f"y = {k / 10}").replace("LINKS", f"[{LINK}]")
                      for k in range(4)]) + "]", "is over-constrained: its 4 gripping arms add 9 weld equations"),
])  # fmt: skip
def test_no_arm_and_over_constrained_robots_are_refused_before_any_work(tmp_path, capsys, arms, match):
    """Issue 23, B7 and C17: config show refuses them too, and nothing is generated."""
    text = ("[robot]\nbase = { mass = 200.0, inertia = 50.0 }\ntarget = { mass = 50.0, inertia = 20.0 }\n"
            f"arms = {arms}\n")  # fmt: skip
    p = tmp_path / "r.toml"
    p.write_text(text)
    for argv in (["config", "show", "--config", str(p)], ["generate", "--robot", str(p)]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert re.search(match, err) and err.count("\n") == 1, err
    assert not list(ROBOTS.parent.glob("generated/1g-1g-1g-1g"))


def test_a_whole_turn_of_a_joint_is_no_null_space_error():
    """Issue 23, mutant: the redundant robot's null-space posture error is taken modulo 2 pi,
    so a joint a whole turn away gives the same torque, and half a turn another one."""
    from capture_ctrl.capture import capture_pose
    from capture_ctrl.controller import Controller
    from capture_ctrl.sensor import Measurement
    from capture_ctrl.trajectory import Reference

    cfg = cc.Config.from_toml(ROBOTS / "redundant.toml").with_changes({"controller": {"name": "no-compensation"}})
    model = cc.load_model(cfg.robot)
    q0 = capture_pose(cfg.robot, cfg.capture).q
    reference = Reference(model.X(q0), np.zeros(6))
    qd = model.qd_full(q0, np.r_[np.zeros(6), 0.01])[0]

    def tau(shift):
        q = q0.copy()
        q[4] += shift  # the left arm's second joint: it moves the internal motion
        y = Measurement(q=q, qd=qd, X=model.X(q0), X_dot=model.outputs(q0, qd)[1])
        return Controller(cfg.controller, model, reference, q0).step(2.0, y).tau

    assert np.array_equal(tau(0.0), tau(0.0)) and np.abs(tau(2 * math.pi) - tau(0.0)).max() < 1e-9
    assert np.abs(tau(0.5) - tau(0.0)).max() > 1e-3


def test_the_rate_guard_reads_the_rates_of_any_robot():
    """Issue 22: on the redundant robot (n = 10) the guard once took q[9] for a rate."""
    cfg = cc.Config.from_toml(ROBOTS / "redundant.toml").with_changes(
        {"controller": {"name": "none"}, "simulation": {"t_end": 2.0, "max_rate": 1.0}}
    )
    r = cc.simulate(cfg)
    assert r.status == "complete" and np.abs(r.qd).max() < 1.0 < np.abs(r.q[:, 3:]).max()
    with pytest.raises(cc.DivergenceError, match=r"\|qd\[\d\]\| = 0\.\d+ exceeds simulation.max_rate = 0.1"):
        cc.simulate(cfg.with_changes({"simulation": {"max_rate": 0.1}}))


@pytest.mark.parametrize("robot,changes,match", [
    ("single-arm", {"capture": {"elbow_R": "inward"}}, r"capture.elbow.right names no arm of this robot \(arms: arm\)"),
    ("single-arm", {"capture": {"elbow": {"rigth": "inward"}}}, r"capture.elbow.rigth names no arm .*arms: arm\)"),
    ("single-arm", {"scenario": {"model_d_R_factor": 0.5}}, r"scenario.model_grip_factor.right names no arm"),
    ("free-arm", {"scenario": {"model_grip_factor": {"tool": 0.5}}},
     r"model_grip_factor.tool names no gripping arm of this robot \(gripping arms: left, right\)"),
    ("free-arm", {"capture": {"elbow": {"left": "sideways"}}}, r"capture.elbow.left must be one of outward, inward"),
])  # fmt: skip
def test_a_setting_of_an_arm_that_does_not_exist_is_an_error(examples, robot, changes, match):
    """Issue 22: per-arm settings are keyed by arm name; one for an arm the robot lacks was
    once ignored silently."""
    with pytest.raises(cc.ConfigError, match=match):
        examples[robot].with_changes(changes)


def test_per_arm_settings_act_on_the_arm_they_name(examples):
    """The elbow of the arm named, not of an index: flipping ``right`` moves only its joints,
    and the paper's spelling ``elbow_R`` is the same setting."""
    from capture_ctrl.capture import capture_pose

    c = examples["free-arm"]
    q0 = capture_pose(c.robot, c.capture).q
    flipped = c.with_changes({"capture": {"elbow": {"right": "inward"}}})
    q1 = capture_pose(flipped.robot, flipped.capture).q
    moved = np.flatnonzero(np.abs(q1 - q0) > 1e-9)
    assert list(moved) == [6, 7, 8]  # th4..th6: the right arm's joints
    assert flipped.capture == c.with_changes({"capture": {"elbow_R": "inward"}}).capture


def test_one_robot_type_for_both_dimensions():
    """Issue 34, item 1: cc.Robot is the description of planar and spatial robots alike; the
    kind follows the description (its base: planar or free-flyer), for TOML and URDF."""
    from capture_ctrl.robot import PlanarRobot
    from capture_ctrl.robot3d import SpatialRobot

    root = __import__("pathlib").Path(__file__).resolve().parents[1] / "src" / "capture_ctrl" / "examples" / "robots"
    planar, spatial = cc.Robot.from_toml(root / "redundant.toml"), cc.Robot.from_toml(root / "spatial-dual.toml")
    urdf = cc.Robot.from_urdf(
        root / "urdf" / "satellite-dual.urdf", "bus", {"left": "left_tool", "right": "right_tool"}
    )
    for r, dim, kind in ((planar, 2, PlanarRobot), (spatial, 3, SpatialRobot), (urdf, 3, SpatialRobot)):
        assert isinstance(r, cc.Robot) and type(r) is kind and r.dimension == dim
        assert (r.nq, r.nv) == (r.structure.nq, r.structure.nv) and len(r.joint_names) == r.nv - (3 if dim == 2 else 6)
        assert cc.Robot.from_mapping(r.as_dict()) == r and cc.Robot.of(r) is r
    assert (planar.nq, planar.nv, spatial.nq, spatial.nv) == (10, 10, 19, 18)
    paper = cc.Robot.paper()
    assert cc.Robot(paper.base_mass, paper.base_inertia, paper.target_mass, paper.target_inertia, paper.arms) == paper
    with pytest.raises(cc.ConfigError, match=r"robot.dimension must be 2 \(planar\) or 3 \(spatial\), got 4"):
        cc.Robot.from_mapping({**spatial.as_dict(), "dimension": 4})


def test_one_model_interface_for_both_dimensions(model, capture_q):
    """Issue 34, item 2: cc.load_model gives a cc.Model of either kind with the same members;
    a planar model's invariants from its full rates (the interface) equal those from the
    independent rates of its fixed partition (eq. 14), two generated routes."""
    from capture_ctrl.model import PlanarModel
    from capture_ctrl.spatial import SpatialModel, capture_state

    spatial_cfg = cc.load_config("spatial-dual")
    spatial = cc.load_model(spatial_cfg.robot)
    members = ("nq", "nv", "n_f", "joint_names", "M", "bias", "accel", "impact_full", "momentum", "invariants",
               "target_pose", "weld_residual", "with_params", "hash", "dimension")  # fmt: skip
    for m, kind, dim in ((model, PlanarModel, 2), (spatial, SpatialModel, 3)):
        assert isinstance(m, cc.Model) and type(m) is kind and m.dimension == dim
        assert all(hasattr(m, k) for k in members) and m.joint_names == m.robot.joint_names
        q = np.zeros(m.nq)
        q[6 if dim == 3 else 0] = 1.0  # the spatial base's unit quaternion (x, y, z, w)
        assert m.M(q).shape == (m.nv, m.nv) and m.bias(q, np.zeros(m.nv)).shape == (m.nv,)
    rng = np.random.default_rng(3)
    qfd = rng.normal(size=model.n_f)
    qd = model.qd_full(capture_q, qfd)[0]
    assert np.allclose(model.invariants(capture_q, qd), model.invariants(capture_q, qfd), rtol=1e-12, atol=1e-12)
    assert np.array_equal(model.momentum(capture_q, qd), model.invariants(capture_q, qd)[1:])
    assert np.allclose(model.target_pose(capture_q), model.X(capture_q)[3:], atol=1e-12)
    assert np.abs(model.weld_residual(capture_q)).max() < 1e-12
    q0 = capture_state(spatial, spatial_cfg.capture)
    assert np.abs(spatial.weld_residual(q0)).max() < 1e-9 and spatial.target_pose(q0).shape == (7,)
