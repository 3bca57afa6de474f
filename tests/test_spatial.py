"""Issue 24: spatial robots against Pinocchio built from the same description.

The compiled library of two 6-joint gripping arms (``s6g-6g``, the example robot's) is
checked at random descriptions of that structure (numbers are runtime inputs); other
structures (7 + 6 joints, one arm, two gripping arms and a free one) through the same
CasADi expressions before compilation, so that the suite builds one spatial library.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from reference3d import build, target_inertia_matrix
from scipy.integrate import solve_ivp

import capture_ctrl as cc
from capture_ctrl.config import SpatialConfig
from capture_ctrl.robot3d import Pose, SpatialArm, SpatialLink, SpatialRobot
from capture_ctrl.spatial import capture_state, quat_from_matrix
from capture_ctrl_core.structure import ArmStructure, Structure

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "src" / "capture_ctrl" / "examples" / "robots" / "spatial-dual.toml"
TOL = 1e-9


def random_inertia(rng, scale: float) -> list[float]:
    """A tensor with non-zero products of inertia (an ellipsoid's, rotated)."""
    R = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
    a, b, c = rng.uniform(0.2, 1.0, 3) * scale
    T = R @ np.diag([b + c, a + c, a + b]) @ R.T
    return [T[0, 0], T[1, 1], T[2, 2], T[0, 1], T[0, 2], T[1, 2]]


def random_robot(rng, sizes, grips) -> SpatialRobot:
    """Rotated joint origins, arbitrary axes, mass centres off the axes, full inertia tensors."""

    def pose(s):
        return Pose(tuple(rng.normal(size=3) * s), tuple(rng.uniform(-np.pi, np.pi, 3)))

    arms = []
    for k, (n, g) in enumerate(zip(sizes, grips)):
        links = tuple(SpatialLink(pose(0.4), tuple(rng.normal(size=3)), float(rng.uniform(1, 10)),
                                  tuple(rng.normal(size=3) * 0.3), tuple(random_inertia(rng, 0.5)))
                      for _ in range(n))  # fmt: skip
        arms.append(SpatialArm(f"arm{k}", links, pose(0.2), pose(0.5) if g else None))
    return SpatialRobot(float(rng.uniform(100, 500)), tuple(random_inertia(rng, 50)), float(rng.uniform(20, 100)),
                        tuple(random_inertia(rng, 10)), tuple(arms))  # fmt: skip


def random_state(rng, nq, nv):
    q = np.r_[rng.normal(size=3), pin.Quaternion(pin.SE3.Random().rotation).coeffs(), rng.uniform(-3, 3, nq - 7)]
    return q, rng.normal(size=nv)


def rel(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(b).max(), 1e-300))


@pytest.fixture(scope="module")
def example():
    return cc.load_config(str(EXAMPLE))


@pytest.fixture(scope="module")
def model(example):
    return cc.load_model(example.robot)


def test_the_example_reads_as_a_spatial_robot(example, model):
    assert isinstance(example, SpatialConfig) and isinstance(example.robot, SpatialRobot)
    assert isinstance(cc.Robot.from_toml(EXAMPLE), SpatialRobot)
    assert (model.nq, model.nv, model.n_f) == (19, 18, 12)  # 7 + 12, 6 + 12, nv + 6 - 6 g
    assert model.joint_names[:2] == ["left_1", "left_2"] and len(model.joint_names) == 12
    assert "nq = 19" in repr(model)


@settings(max_examples=6, deadline=None)
@given(seed=hst.integers(0, 2**32 - 1))
def test_compiled_dynamics_equal_pinocchio(model, seed):
    """M, bias, accel, impact_full of random s6g-6g descriptions at random states, 1e-9."""
    rng = np.random.default_rng(seed)
    robot = random_robot(rng, (6, 6), (True, True))
    m, ref = model.with_params(robot), build(robot)
    q, v = random_state(rng, m.nq, m.nv)
    tau, tw = rng.normal(size=m.nv) * 10, rng.normal(size=6)
    assert rel(m.M(q), ref.M(q)) < TOL
    assert rel(m.bias(q, v), ref.bias(q, v)) < TOL
    assert rel(m.accel(q, v, tau), ref.accel(q, v, tau)) < TOL
    v_plus, tw_plus = m.impact_full(q, v, tw)
    v_ref, tw_ref = ref.impact(q, v, tw, target_inertia_matrix(robot))
    assert rel(v_plus, v_ref) < TOL and rel(tw_plus, tw_ref) < TOL
    assert rel(m.momentum(q, v), ref.momentum(q, v)) < TOL
    J_t, oMt = ref.target_jacobian(q)
    pose = m.target_pose(q)
    assert np.abs(pose[:3] - oMt.translation).max() < TOL
    assert np.abs(quat_from_matrix(oMt.rotation) - pose[3:]).max() < TOL


@pytest.mark.parametrize("sizes,grips", [((7, 6), (True, True)), ((6,), (True,)), ((6, 6, 3), (True, True, False)),
                                         ((3, 6), (False, True))])  # fmt: skip
def test_the_derivation_of_other_structures_equals_pinocchio(sizes, grips):
    """The same expressions for a 7 + 6 pair, a single arm, a free third arm, a free first
    arm (evaluated by CasADi before compilation: one library per structure is not built here)."""
    from capture_ctrl_codegen import spatial

    rng = np.random.default_rng(sum(sizes))
    robot = random_robot(rng, sizes, grips)
    st = robot.structure
    f = {fn.name(): fn for fn in spatial.build_functions(st)}
    p, ref = f["prepare"](robot.vector()).full().ravel(), build(robot)  # the functions take c = prepare(p)
    for _ in range(2):
        q, v = random_state(rng, st.nq, st.nv)
        tau, tw = rng.normal(size=st.nv), rng.normal(size=6)
        assert rel(f["M"](q, p).full(), ref.M(q)) < TOL
        assert rel(f["bias"](q, v, p).full().ravel(), ref.bias(q, v)) < TOL
        assert rel(f["accel"](q, v, tau, p).full().ravel(), ref.accel(q, v, tau)) < TOL
        v_plus, _ = f["impact_full"](q, v, tw, p)
        assert rel(v_plus.full().ravel(), ref.impact(q, v, tw, target_inertia_matrix(robot))[0]) < TOL
    assert st.n_f == st.nv + 6 - 6 * sum(grips)


def test_M_equals_a_second_derivation_in_sympy():
    """The CRBA in axis frames against SymPy's derivatives of the URDF-composed transforms
    (tests/sympy3d.py), for a gripping 3-link arm and a free 2-link arm (the expressions
    before compilation; the compiled library in the slow test below)."""
    from sympy3d import mass_matrix

    from capture_ctrl_codegen import spatial

    rng = np.random.default_rng(7)
    robot = random_robot(rng, (3, 2), (True, False))
    f = {fn.name(): fn for fn in spatial.build_functions(robot.structure)}
    c = f["prepare"](robot.vector()).full().ravel()
    q, _ = random_state(rng, robot.structure.nq, robot.structure.nv)
    assert rel(f["M"](q, c).full(), mass_matrix(robot, q)) < 1e-12


@pytest.mark.slow
def test_the_compiled_M_equals_the_sympy_derivation(model):
    from sympy3d import mass_matrix

    rng = np.random.default_rng(8)
    robot = random_robot(rng, (6, 6), (True, True))
    q, _ = random_state(rng, model.nq, model.nv)
    assert rel(model.with_params(robot).M(q), mass_matrix(robot, q)) < 1e-12


def test_capture_closes_every_weld_and_the_impact_keeps_momentum(example, model):
    q = capture_state(model, example.capture)
    assert np.linalg.norm(model.weld_residual(q)) < 1e-10
    pose = model.target_pose(q)
    assert np.abs(pose[:3] - np.array(example.capture.target.xyz)).max() < 1e-10
    v_plus, tw_plus = model.impact_full(q, np.zeros(model.nv), example.capture.target_twist)
    ref = build(example.robot)
    J_t, oMt = ref.target_jacobian(q)
    before = np.zeros(6)  # the target's momentum before (the robot at rest), world, about the origin
    tw = np.asarray(example.capture.target_twist)
    R = oMt.rotation
    P = example.robot.target_mass * (R @ tw[:3])
    before = np.r_[P, np.cross(oMt.translation, P) + R @ (target_inertia_matrix(example.robot)[3:, 3:] @ tw[3:])]
    assert rel(model.momentum(q, v_plus), before) < 1e-12
    assert np.abs(model.target_twist(q, v_plus) - tw_plus).max() < 1e-12


def _kkt_reference(robot, q0, v0, t_end):
    """Pinocchio's KKT dynamics integrated by DOP853 (rtol 1e-11), q from the quaternion's
    kinematics: independent of the compiled step and its projections."""
    ref = build(robot)
    nq = ref.robot.nq

    def f(_, y):
        q, v = y[:nq], y[nq:]
        qt = q[3:7]
        R = pin.Quaternion(qt[3], *qt[:3]).toRotationMatrix()
        w = v[3:6]
        x, yq, z, s = qt
        dq = 0.5 * np.array([s * w[0] + yq * w[2] - z * w[1], s * w[1] + z * w[0] - x * w[2],
                             s * w[2] + x * w[1] - yq * w[0], -(x * w[0] + yq * w[1] + z * w[2])])  # fmt: skip
        return np.r_[R @ v[:3], dq, v[6:], ref.accel(q, v, np.zeros(ref.robot.nv))]

    return solve_ivp(f, (0, t_end), np.r_[q0, v0], method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)


def test_free_motion_after_capture_equals_an_independent_kkt_integration(example, tmp_path):
    """5 s after the capture (`simulate --no-control`): q within 1e-6 of Pinocchio's KKT
    dynamics integrated by SciPy; energy and both momenta kept to 1e-9 relative."""
    from capture_ctrl.cli import main

    assert main(["-q", "simulate", "--config", str(EXAMPLE), "--no-control", "--t-end", "5",
                        "--out", str(tmp_path / "run.npz")]) == 0  # fmt: skip
    r = cc.SimResult.load(tmp_path / "run.npz")
    assert r.status == "complete" and r.q.shape == (501, 19) and r.v.shape == (501, 18)
    assert r.target_q.shape == (501, 7) and r.target_twist.shape == (501, 6) and r.invariants.shape == (501, 7)
    assert r.meta["columns"]["q"]["units"][:7] == ["m", "m", "m", "1", "1", "1", "1"]
    sol = _kkt_reference(example.robot, r.q[0], r.v[0], 5.0)
    y = sol.sol(r.t).T
    assert np.abs(y[:, : r.q.shape[1]] - r.q).max() < 1e-6
    inv = r.invariants
    scale = np.r_[abs(inv[0, 0]), np.full(6, np.abs(inv[0, 1:]).max())]
    assert (np.abs(inv - inv[0]) / scale).max() < 1e-9
    assert r.closure.max() < 1e-9


@pytest.mark.parametrize("edit,match", [
    ("\ndimension = 3", r"robot.dimension must be 2 \(planar\) or 3 \(spatial\), got 4"),
    ("axis = [0.0, 0.0, 1.0]", r"axis = \[0.0, 0.0, 0.0\] must be a nonzero vector"),
    ("inertia = [83.0, 83.0, 83.0, 0.0, 0.0, 0.0]", r"base.inertia = .* is not the inertia tensor of a body"),
    ("mass = 5.0", r"links\[0\].mass must be >= 0"),
])  # fmt: skip
def test_bad_spatial_descriptions_are_one_line_errors(tmp_path, edit, match):
    text = EXAMPLE.read_text()
    bad = {"\ndimension = 3": "\ndimension = 4", "axis = [0.0, 0.0, 1.0]": "axis = [0.0, 0.0, 0.0]",
           "inertia = [83.0, 83.0, 83.0, 0.0, 0.0, 0.0]": "inertia = [1.0, 1.0, 83.0, 0.0, 0.0, 0.0]",
           "mass = 5.0": "mass = -5.0"}[edit]  # fmt: skip
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(edit, bad, 1))
    with pytest.raises(cc.ConfigError, match=match):
        cc.load_config(str(path))


def test_an_unreachable_grip_and_a_robot_without_12_degrees_of_freedom_are_refused(tmp_path):
    path = tmp_path / "far.toml"
    path.write_text(EXAMPLE.read_text().replace("xyz = [0.0, 3.0, 0.0]", "xyz = [0.0, 30.0, 0.0]"))
    with pytest.raises(cc.UnreachablePoseError, match="arm 'left' cannot put its hand on its grip"):
        cc.simulate(cc.load_config(str(path)))
    example = cc.load_config(str(EXAMPLE))
    short = dataclasses.replace(example.robot, arms=tuple(dataclasses.replace(a, links=a.links[:3])
                                                          for a in example.robot.arms))  # fmt: skip
    with pytest.raises(cc.ConfigError, match=r"\(s3g-3g\) has 6 degrees of freedom, fewer than the 12 of the task"):
        cc.simulate(dataclasses.replace(example, robot=short))  # refused before its library is built


def test_structure_slug_and_json_round_trip():
    st = Structure((ArmStructure(7, True), ArmStructure(6, True)), 3)
    assert st.slug == "s7g-6g" and Structure.from_slug("s7g-6g") == st and Structure.from_json(st.as_json()) == st
    assert (st.nq, st.nv, st.n_f, st.n_constraints) == (20, 19, 13, 6)


URDF = ROOT / "src" / "capture_ctrl" / "examples" / "robots" / "urdf" / "satellite-dual.urdf"
HANDS = {"left": "left_tool", "right": "right_tool"}
GRIPS = {"left": {"xyz": [-0.5, -0.4, 0.0], "rpy": [0.0, 0.0, 1.5707963267948966]},
         "right": {"xyz": [0.5, -0.4, 0.0], "rpy": [0.0, 0.0, 1.5707963267948966]}}  # fmt: skip


def _edited_urdf(edit: str) -> str:
    """The example URDF with one of the edits of the Pinocchio comparison."""
    text = URDF.read_text()
    i = text.index('<link name="left_wrist_roll_link">')
    j = text.index("</link>", i)
    if edit == "massless":  # a link without <inertial> between two joints, as URDF allows
        return text[:i] + '<link name="left_wrist_roll_link">\n' + text[j:]
    if edit == "zero mass, with a tensor":  # Pinocchio keeps the rotational inertia of a zero mass
        return text[:i] + ('<link name="left_wrist_roll_link"><inertial><origin xyz="0.05 0 0" rpy="0.3 0 0"/>'
                           '<mass value="0"/><inertia ixx="0.05" iyy="0.06" izz="0.03" ixy="0.001" ixz="0" iyz="0"/>'
                           '</inertial>\n') + text[j:]  # fmt: skip
    if edit == "fingers and a sensor, locked":  # joints on no arm's path: fixed at 0 and merged, as buildReducedModel
        body = ('<inertial><origin xyz="0.01 0.02 0.0" rpy="0.2 0 0"/><mass value="{m}"/><inertia ixx="0.002" '
                'iyy="0.003" izz="0.001" ixy="0.0001" ixz="0" iyz="0"/></inertial>')  # fmt: skip
        joints = [("finger_a", "revolute", "left_flange", 0.3, '<origin xyz="0.05 0.01 0" rpy="0 0.3 0"/><axis '
                   'xyz="0 0 1"/>'), ("finger_b", "prismatic", "left_flange", 0.2, '<origin xyz="0.05 -0.01 0" '
                   'rpy="0.1 0 0"/><axis xyz="0 1 0"/>'), ("sensor_pan", "continuous", "camera", 1.5,
                   '<origin xyz="0.1 0 0.2" rpy="0 0 0.4"/><axis xyz="0 0 1"/>')]  # fmt: skip
        extra = "".join(f'<link name="{n}_link">{body.format(m=m)}</link><joint name="{n}" type="{t}"><parent '
                        f'link="{p}"/><child link="{n}_link"/>{o}<limit lower="-1" upper="1" effort="1" velocity="1"/>'
                        "</joint>" for n, t, p, m, o in joints)  # fmt: skip
        return text.replace("</robot>", extra + "</robot>")
    assert edit == "rotated fixed chains"  # two fixed joints in a row, each rotated and moved, with masses
    body = ('<inertial><origin xyz="0.02 0.01 -0.03" rpy="0.4 -0.1 0.7"/><mass value="{m}"/><inertia ixx="0.3" '
            'iyy="0.2" izz="0.25" ixy="0.02" ixz="-0.01" iyz="0.03"/></inertial>')  # fmt: skip
    text = text.replace('<origin xyz="0 0.9 0.8" rpy="0 0 0"/>', '<origin xyz="0 0.9 0.8" rpy="0.2 0.4 -0.3"/>')
    text = text.replace('<origin xyz="0.05 0 0" rpy="0 0 0"/></joint>', '<origin xyz="0.05 0.02 0" rpy="0.5 0.1 0.2"/>'
                        '</joint>', 1)  # the left flange  # fmt: skip
    return text.replace("</robot>", f'<link name="lens">{body.format(m=7.0)}</link><joint name="lens_mount" '
                        'type="fixed"><parent link="camera"/><child link="lens"/><origin xyz="0.1 0.2 0.3" '
                        f'rpy="0.3 -0.2 0.5"/></joint><link name="probe">{body.format(m=0.8)}</link><joint '
                        'name="probe_mount" type="fixed"><parent link="left_flange"/><child link="probe"/><origin '
                        'xyz="0.03 -0.04 0.05" rpy="-0.6 0.3 1.1"/></joint></robot>')  # fmt: skip


@pytest.mark.parametrize(
    "edit",
    ["as shipped", "massless", "zero mass, with a tensor", "rotated fixed chains", "fingers and a sensor, locked"],
)
def test_a_urdf_robot_equals_pinocchios_model_of_the_same_file(model, tmp_path, edit):
    """The imported robot's M and bias at random states equal those of Pinocchio's
    buildModelFromUrdf (free flyer at the base link), mapped by joint names and by the base
    frame's move to the merged base's mass centre (fixed joints merged: the camera, flanges);
    also with a link without <inertial>, one of zero mass with a tensor, and chains of two
    rotated fixed joints with masses on the base and on an arm."""
    path = URDF
    if edit != "as shipped":
        path = tmp_path / "edited.urdf"
        path.write_text(_edited_urdf(edit))
    target = {"mass": 100.0, "inertia": [20, 25, 30, 0, 0, 0]}
    lock = {"finger_a": 0.7, "finger_b": 0.03, "sensor_pan": 0.5} if edit == "fingers and a sensor, locked" else None
    robot = cc.Robot.from_urdf(path, "bus", HANDS, grips=GRIPS, target=target, lock=lock)
    m = model.with_params(robot)  # the same structure as the example: s6g-6g
    pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    if edit == "fingers and a sensor, locked":
        q_ref = pin.neutral(pm)
        for name, value in lock.items():  # a continuous joint is (cos, sin) in Pinocchio
            j = pm.getJointId(name)
            at = pm.idx_qs[j]
            q_ref[at : at + pm.nqs[j]] = [np.cos(value), np.sin(value)] if pm.nqs[j] == 2 else value
        pm = pin.buildReducedModel(pm, [pm.getJointId(n) for n in lock], q_ref)
    pm.gravity = pin.Motion.Zero()
    d = pm.createData()
    # the base's mass centre in the bus frame (Pinocchio's subtree of the root: everything fixed to it)
    base_inertia = pm.inertias[1]
    c = base_inertia.lever
    idx = {pm.names[j]: pm.idx_vs[j] for j in range(2, pm.njoints)}
    perm = [idx[n] for n in m.joint_names]
    T = np.zeros((pm.nv, m.nv))
    T[:3, :3], T[:3, 3:6], T[3:6, 3:6] = np.eye(3), pin.skew(c), np.eye(3)
    for i, k in enumerate(perm):
        T[k, 6 + i] = 1.0
    rng = np.random.default_rng(7)
    for _ in range(3):
        q, v = random_state(rng, m.nq, m.nv)
        R = pin.Quaternion(q[6], *q[3:6]).toRotationMatrix()
        q_pin = np.zeros(pm.nq)
        q_pin[:3], q_pin[3:7] = q[:3] - R @ c, q[3:7]
        for i, n in enumerate(m.joint_names):  # a continuous joint is (cos, sin) in Pinocchio
            j = pm.getJointId(n)
            at = pm.idx_qs[j]
            q_pin[at : at + pm.nqs[j]] = [np.cos(q[7 + i]), np.sin(q[7 + i])] if pm.nqs[j] == 2 else q[7 + i]
        M_pin = pin.crba(pm, d, q_pin)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        h_pin = pin.rnea(pm, d, q_pin, T @ v, np.zeros(pm.nv))
        assert rel(m.M(q), T.T @ M_pin @ T) < TOL
        assert rel(m.bias(q, v), T.T @ h_pin) < TOL
    assert robot.base_mass == pytest.approx({"rotated fixed chains": 507.0, "fingers and a sensor, locked": 501.5}.get(
        edit, 500.0))  # fmt: skip
    assert len(m.joint_names) == 12
    assert cc.Robot.from_urdf(path, "bus", HANDS).arms[0].grip is not None  # grips omitted: the first arm grips
    if edit == "fingers and a sensor, locked":  # the description names what it holds fixed (issue 36, item 2)
        assert dict(robot.locked) == lock
        written = tmp_path / "robot.toml"
        written.write_text(robot.toml())
        again = cc.Robot.from_toml(written)
        assert again == robot and "locked = {" in written.read_text()
        shown = again.summary()
        assert "locked (held fixed, merged): finger_a = 0.7, finger_b = 0.03, sensor_pan = 0.5" in shown


def test_robot_import_writes_a_description_that_runs(tmp_path):
    from capture_ctrl.cli import main

    out = tmp_path / "robot.toml"
    extra = URDF.with_name("satellite-dual.extra.toml")
    assert main(["-q", "robot", "import", str(URDF), "--base", "bus", "--hand", "left=left_tool", "--hand",
                 "right=right_tool", "--with", str(extra), "--out", str(out)]) == 0  # fmt: skip
    cfg = cc.load_config(str(out))
    assert isinstance(cfg.robot, SpatialRobot) and cfg.robot.joint_names[0] == "left_shoulder_yaw"
    bare = tmp_path / "bare.toml"  # without --with: a description alone (the first arm grips), by example name
    assert main(["-q", "robot", "import", "satellite-dual-urdf", "--base", "bus", "--hand", "left=left_tool",
                 "--hand", "right=right_tool", "--out", str(bare)]) == 0  # fmt: skip
    assert cc.Robot.from_toml(bare).structure.slug == "s6g-6f" and "satellite-dual.urdf" in bare.read_text()
    r = cc.simulate(cfg.with_changes({"simulation": {"t_end": 0.5}}))
    assert r.success and r.closure.max() < 1e-9


def test_a_joint_on_an_arms_path_that_is_not_revolute_is_refused_unless_locked(tmp_path):
    text = URDF.read_text().replace(
        'name="left_wrist_roll" type="continuous"', 'name="left_wrist_roll" type="prismatic"'
    )
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(
        cc.ConfigError,
        match=r"joint 'left_wrist_roll' on the path of arm 'left' is prismatic; only "
        r"revolute and continuous joints move an arm: lock it with --lock left_wrist_roll=VALUE",
    ):
        cc.Robot.from_urdf(path, "bus", HANDS, grips=GRIPS)
    locked = cc.Robot.from_urdf(path, "bus", HANDS, grips=GRIPS, lock={"left_wrist_roll": 0.02})
    assert "left_wrist_roll" not in locked.joint_names and len(locked.joint_names) == 11
    with pytest.raises(cc.ConfigError, match=r"--lock names no joint of the file: nope"):
        cc.Robot.from_urdf(path, "bus", HANDS, lock={"nope": 0.0})


def test_a_spatial_run_in_netcdf_and_the_commands_that_need_a_controller(tmp_path, capsys):
    """`--out run.nc` holds the same run as `.npz`; `config show` reads back; an identification
    window outside the free motion is a one-line error that writes nothing."""
    from capture_ctrl.cli import main

    for suffix in ("npz", "nc"):
        assert main(["-q", "simulate", "--config", str(EXAMPLE), "--t-end", "0.3", "--out",
                     str(tmp_path / f"r.{suffix}")]) == 0  # fmt: skip
    a, b = cc.SimResult.load(tmp_path / "r.nc"), cc.SimResult.load(tmp_path / "r.npz")
    assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("t", "q", "v", "target_q", "invariants"))
    assert a.to_pandas()[("q", "base_qw")].iloc[0] == pytest.approx(1.0)
    assert main(["config", "show", "--config", str(EXAMPLE)]) == 0
    (tmp_path / "back.toml").write_text(capsys.readouterr().out)
    assert cc.load_config(str(tmp_path / "back.toml")).robot == cc.load_config(str(EXAMPLE)).robot
    assert main(["identify", "--config", str(EXAMPLE), "--window", "1,3", "--out", str(tmp_path / "i.json")]) == 2
    err = capsys.readouterr().err
    assert "--window 1.0,3.0: it must satisfy 0 <= T0 < T1 <= t_on = 2.0 s" in err and err.count("\n") == 1
    assert not (tmp_path / "i.json").exists()


def test_final_errors_name_each_pose_error_in_m_and_rad(example):
    """Issue 27, item 5: the final errors of a spatial run, against SciPy's rotations; a
    planar run's are the six outputs."""
    from scipy.spatial.transform import Rotation

    from capture_ctrl.results import quaternion_angle

    r = cc.simulate(example.with_changes({"simulation": {"t_end": 0.3}}))
    errors = r.final_errors()
    assert list(errors) == ["base_position", "base_attitude", "target_position", "target_attitude"]
    cap = example.capture
    for body, pose, want in (("base", r.q[-1, :7], cap.base), ("target", r.target_q[-1], cap.target)):
        assert errors[f"{body}_position"] == pytest.approx(np.linalg.norm(pose[:3] - np.array(want.xyz)), abs=1e-15)
        angle = (Rotation.from_euler("xyz", want.rpy).inv() * Rotation.from_quat(pose[3:7])).magnitude()
        assert errors[f"{body}_attitude"] == pytest.approx(angle, abs=1e-12)
    assert errors["target_position"] > 0  # the target carried by the motion after the impact
    q = Rotation.random(random_state=3).as_quat()
    assert quaternion_angle(q, -q) == 0.0 and quaternion_angle(q, q) == 0.0
    planar = cc.simulate(cc.Config.preset("corrected").with_changes({"simulation": {"t_end": 2.2}}))
    assert planar.final_errors() == {n: abs(planar.X_d[-1, i] - planar.X[-1, i])
                                     for i, n in enumerate(["x0", "y0", "th0", "x_l", "y_l", "th_l"])}  # fmt: skip


def test_a_spatial_run_in_csv_and_its_typed_errors(example, tmp_path):
    """Issue 34, items 5 and 6: a spatial run saved as CSV reads back bit for bit; its
    failures are the planar ones' types (DivergenceError) with the same kind of message."""
    r = cc.simulate(example.with_changes({"simulation": {"t_end": 0.2}}))
    back = cc.SimResult.load(r.save(tmp_path / "r.csv"))
    assert type(back) is type(r) and back.meta == __import__("json").loads(__import__("json").dumps(r.meta))
    assert all(np.array_equal(a, getattr(back, k)) for k, a in r.arrays().items())
    header = (tmp_path / "r.csv").read_text().splitlines()[1].split(",")
    assert header[0] == "t [s]" and "q.base_qw [1]" in header and "tau.left_1 [N m]" in header
    with pytest.raises(cc.DivergenceError, match=r"t = 0.0\d\d0 s: \|v\[\d+\]\| = [\d.]+ exceeds simulation.max_rate"):
        cc.simulate(example.with_changes({"simulation": {"t_end": 0.2, "max_rate": 1e-6}}))


def test_robot_show_names_structure_joints_and_limits(tmp_path, capsys):
    """``capture-ctrl robot show`` on an example, a written description and a missing file."""
    from capture_ctrl.cli import main

    assert main(["robot", "show", "spatial-dual"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("s6g-6g: dimension 3, nq 19, nv 18, 6 weld equations, 12 degrees of freedom")
    assert "arm left: 6 joints, grips the target" in out and out.count("no limits") == 12
    robot = cc.Robot.from_toml(EXAMPLE)
    arm = robot.arms[0]
    limited = dataclasses.replace(arm.links[0], limits=(("effort", 80.0), ("lower", -1.5), ("upper", 1.5)))
    path = tmp_path / "limited.toml"
    path.write_text(dataclasses.replace(robot, arms=(dataclasses.replace(arm, links=(limited, *arm.links[1:])),
                                                     *robot.arms[1:])).toml())  # fmt: skip
    assert main(["robot", "show", str(path)]) == 0
    assert "effort 80, lower -1.5, upper 1.5" in capsys.readouterr().out
    assert main(["robot", "show", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err
    assert "none.toml" in err and err.count("\n") == 1


@pytest.mark.slow
def test_a_satellite_built_from_example_robot_data_s_ur10_captures_and_is_controlled(tmp_path):
    """Issue 36, item 4: two UR10 as shipped (example-robot-data, the `robots` extra) on a bus,
    composed and imported by the example script: its mass is Pinocchio's for the same file, and
    the capture, the free motion and rfnn-hinf run (momentum kept, welds closed, pose restored)."""
    pytest.importorskip("pinocchio")
    from importlib import metadata

    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip('example-robot-data is not installed (pip install "capture_ctrl[robots]"; make test-all does)')
    import pinocchio as pin

    from capture_ctrl.examples import ur10_satellite

    assert ur10_satellite.main([str(tmp_path)]) == 0
    cfg = cc.load_config(str(tmp_path / "ur10-satellite.toml"))
    pm = pin.buildModelFromUrdf(str(tmp_path / "ur10-satellite.urdf"), pin.JointModelFreeFlyer())
    arms = sum(k.mass for a in cfg.robot.arms for k in a.links)
    assert cfg.robot.base_mass + arms == pytest.approx(pin.computeTotalMass(pm), rel=1e-12)
    assert len(cfg.robot.joint_names) == 12 and cfg.robot.joint_limits()["left_elbow_joint"]["effort"] == 150.0
    meshes = [v.mesh for a in cfg.robot.arms for k in a.links for v in k.visuals]  # the 3D view's: every link's
    assert len(meshes) == 12 and all(m.endswith(".dae") and Path(m).is_file() for m in meshes)
    r = cc.simulate(cfg.with_changes({"simulation": {"t_end": 20.0}}))
    assert r.success
    free = r.t <= cfg.controller.t_on
    drift = np.abs(r.invariants[free, 1:] - r.invariants[0, 1:]).max() / np.abs(r.invariants[0, 1:]).max()
    assert drift < 1e-10 and r.closure.max() < 1e-9
    assert max(r.final_errors().values()) < 1e-6
