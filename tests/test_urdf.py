"""URDF import: what a file that is not one well-formed tree of valid bodies gets (issue 35,
items 1, 4-6, 8, 15, 16, 20). Each edit is a small change of the shipped example; each
refusal is one ConfigError naming the element and the rule, and ``robot import`` leaves an
existing output untouched."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib

import numpy as np
import pytest
from conftest import assert_close
from scipy.spatial.transform import Rotation

import capture_ctrl as cc
from capture_ctrl.cli import main
from capture_ctrl.io import toml_value
from capture_ctrl.robot3d import rpy_matrix
from capture_ctrl.urdf import _rpy

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
URDF = ROOT / "src" / "capture_ctrl" / "examples" / "robots" / "urdf" / "satellite-dual.urdf"
HANDS = {"left": "left_tool", "right": "right_tool"}
INERTIA = '<inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>'


def link(name: str, mass: float = 1.0, inertia: str = INERTIA) -> str:
    return f'<link name="{name}"><inertial><mass value="{mass}"/>{inertia}</inertial></link>'


def fixed(name: str, parent: str, child: str) -> str:
    return f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/></joint>'


def edited(tmp_path, extra: str = "", replace: tuple[str, str] | None = None):
    text = URDF.read_text()
    if replace:
        assert replace[0] in text
        text = text.replace(*replace, 1)
    path = tmp_path / "edited.urdf"
    path.write_text(text.replace("</robot>", extra + "</robot>"))
    return path


@pytest.mark.parametrize("extra,replace,match", [
    ("", ('<mass value="20.0"/>', '<mass value="-10"/>'),
     r"link 'camera': <inertial> mass = -10 kg; it must be finite and >= 0"),
    ("", ('<mass value="20.0"/><inertia ixx="0.1" iyy="0.1" izz="0.1"', '<mass value="20.0"/><inertia ixx="-50" '
          'iyy="-50" izz="-50"'), r"link 'camera': <inertia> .* principal moment -50 < 0"),
    ("", ('<mass value="0.2"/><inertia ixx="0.0005"', '<mass value="0.2"/><inertia ixx="nan"'),
     r"link 'left_flange': <inertia> has a value that is not finite"),
    (link("payload", 1000.0), None, r"2 links have no parent joint \('bus', 'payload'\).*more than one tree"),
    (link("a") + link("b") + fixed("ab", "a", "b") + fixed("ba", "b", "a"), None,
     r"the joints (ab -> ba|ba -> ab) form a cycle"),
    (link("a") + fixed("aa", "a", "a"), None, r"joint 'aa' connects link 'a' to itself"),
    (link("a") + fixed("camera_mount", "bus", "a"), None, r"two joints are named 'camera_mount'"),
])  # fmt: skip
def test_a_urdf_that_is_not_one_tree_of_valid_bodies_is_refused_naming_what(tmp_path, extra, replace, match):
    with pytest.raises(cc.ConfigError, match=match):
        cc.Robot.from_urdf(edited(tmp_path, extra, replace), "bus", HANDS)


def test_xml_that_is_not_well_formed_is_refused_with_its_line_and_column(tmp_path):
    """yourdfpy would fall back to a recovering parser that drops what follows the broken tag
    (a 300 kg payload here) and import a lighter base."""
    text = URDF.read_text().replace("</robot>", link("payload", 300.0) + fixed("p", "bus", "payload") + "</robot>")
    lines = text.splitlines()
    row = next(i for i, s in enumerate(lines) if '<link name="camera">' in s)
    lines[row] = lines[row].replace('<link name="camera">', '<link name="camera"')  # a broken tag
    path = tmp_path / "broken.urdf"
    path.write_text("\n".join(lines))
    with pytest.raises(cc.ConfigError, match=rf"not well-formed XML at line ({row + 1}|{row + 2}), column \d+: \w"):
        cc.Robot.from_urdf(path, "bus", HANDS)
    assert cc.Robot.from_urdf(edited(tmp_path, link("payload", 300.0) + fixed("p", "bus", "payload")), "bus",
                              HANDS).base_mass == pytest.approx(800.0)  # fmt: skip


def test_a_long_chain_of_fixed_links_imports_once_each(tmp_path):
    """4000 fixed links in a row on the bus: each merged once (the walk is linear), masses summed."""
    n = 4000
    chain = "".join(link(f"f{i}", 0.01) + fixed(f"j{i}", "bus" if i == 0 else f"f{i - 1}", f"f{i}") for i in range(n))
    robot = cc.Robot.from_urdf(edited(tmp_path, chain), "bus", HANDS)
    assert robot.base_mass == pytest.approx(500.0 + 0.01 * n)


def test_robot_import_replaces_an_existing_file_only_by_a_valid_one(tmp_path, capsys):
    keep = tmp_path / "keep.toml"
    keep.write_text("# mine\n")
    bad = tmp_path / "bad.toml"
    bad.write_text("[capture]\nno_such_key = 1.0\n")
    args = ["-q", "robot", "import", str(URDF), "--base", "bus", "--hand", "left=left_tool", "--hand",
            "right=right_tool", "--out", str(keep), "--force"]  # fmt: skip
    assert main([*args, "--with", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no_such_key" in err and str(keep) in err
    assert keep.read_text() == "# mine\n" and [p.name for p in tmp_path.iterdir()] == sorted(["bad.toml", "keep.toml"])
    assert main(args) == 0 and cc.Robot.from_toml(keep).structure.slug == "s6g-6f"


def test_robot_import_refuses_an_arm_named_twice(tmp_path, capsys):
    out = tmp_path / "r.toml"
    assert main(["robot", "import", str(URDF), "--base", "bus", "--hand", "left=left_tool", "--hand",
                 "left=right_tool", "--out", str(out)]) == 2  # fmt: skip
    assert "--hand: arm 'left' is named twice" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize("text", ["a\rb", "tab\there", "\x01\x1f\x7f", "quote \" back \\ slash", "line\nbreak",
                                  "unicode ä € 😀"])  # fmt: skip
def test_toml_strings_read_back_as_written(text):
    assert tomllib.loads(f"v = {toml_value(text)}")["v"] == text


def test_rpy_gives_back_the_rotation_at_and_near_gimbal_lock():
    """``rpy_matrix(_rpy(R)) == R`` to rounding: at random rotations, at pitch +-pi/2 and within
    1e-16..1e-2 of it, and UR's 1.570796325 (the old cut-off lost up to 1.6e-6 rad)."""
    rng = np.random.default_rng(3)
    worst = 0.0
    for i in range(300):
        r, y = rng.uniform(-math.pi, math.pi, 2)
        near = math.pi / 2 - 10 ** rng.uniform(-16, -2)
        for p in (rng.uniform(-1.5, 1.5), math.pi / 2, -math.pi / 2, near, -near, 1.570796325):
            R = rpy_matrix((r, p, y))
            worst = max(worst, np.abs(rpy_matrix(_rpy(R)) - R).max())
        R = Rotation.random(random_state=i).as_matrix()
        worst = max(worst, np.abs(rpy_matrix(_rpy(R)) - R).max())
    assert worst < 2e-15, worst
    assert _rpy(rpy_matrix((0.1, -0.2, 0.3))) == pytest.approx((0.1, -0.2, 0.3), abs=1e-15)


def test_a_joint_name_with_control_characters_imports_and_reads_back(tmp_path):
    text = URDF.read_text().replace('name="left_elbow"', 'name="left&#13;elbow"')
    path = tmp_path / "cr.urdf"
    path.write_text(text)
    out = tmp_path / "cr.toml"
    assert main(["-q", "robot", "import", str(path), "--base", "bus", "--hand", "left=left_tool", "--hand",
                 "right=right_tool", "--out", str(out)]) == 0  # fmt: skip
    assert "left\relbow" in cc.Robot.from_toml(out).joint_names
    assert not re.search(r"[\x00-\x08\x0b-\x1f]", out.read_text().split("\n", 1)[0])


@pytest.mark.parametrize("names,match", [
    (("j-1", "j_1"), r"joint names 'j-1' and 'j_1' are both 'j_1' as netCDF"),
    (("base_x", "b"), r"joint name 'base_x' is the name of a column of the base's pose"),
    (("same", "same"), r"two joints are named 'same'"),
])  # fmt: skip
def test_joint_names_that_would_collide_in_a_result_file_are_refused_when_read(tmp_path, names, match):
    """Issue 35, B9: refused with the description, not after the whole run at save time."""
    text = URDF.read_text().replace('name="left_elbow"', f'name="{names[0]}"').replace(
        'name="left_wrist_pitch"', f'name="{names[1]}"')  # fmt: skip
    path = tmp_path / "names.urdf"
    path.write_text(text)
    with pytest.raises(cc.ConfigError, match=match):
        cc.Robot.from_urdf(path, "bus", HANDS)


def test_a_urdf_example_where_a_config_is_asked_says_how_to_import_it(tmp_path, capsys):
    """Issue 35, C17: not 'did you mean' the same name, nor 'does not exist'."""
    for argv in (["simulate", "--config", "satellite-dual-urdf", "--out", str(tmp_path / "r.npz")],
                 ["config", "init", str(tmp_path / "c.toml"), "--robot", "satellite-dual-urdf"]):  # fmt: skip
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "'satellite-dual-urdf' is the URDF example satellite-dual.urdf" in err and "robot import" in err, err
        assert "did you mean" not in err and "does not exist" not in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


def test_a_massless_world_above_the_base_is_dropped_and_massless_bodies_are_named(tmp_path, caplog):
    """Issue 36, item 1: UR files hang the arm under a massless ``world`` link (--base was refused);
    a link without <inertial> on an arm is massless, as in Pinocchio, and named."""
    world = (
        '<link name="world"/><joint name="world_joint" type="fixed"><parent link="world"/><child link="bus"/></joint>'
    )
    with caplog.at_level("WARNING", logger="capture_ctrl.urdf"):
        robot = cc.Robot.from_urdf(edited(tmp_path, world), "bus", HANDS)
    assert robot == cc.Robot.from_urdf(URDF, "bus", HANDS)
    assert "link 'world' above the base 'bus' is massless and holds nothing else: dropped" in caplog.text
    heavy = '<link name="world"><inertial><mass value="5"/>' + INERTIA + '</inertial></link><joint name="wj" ' \
            'type="fixed"><parent link="world"/><child link="bus"/></joint>'  # fmt: skip
    with pytest.raises(cc.ConfigError, match=r"base link 'bus' has a parent joint \(wj\)"):
        cc.Robot.from_urdf(edited(tmp_path, heavy), "bus", HANDS)
    caplog.clear()
    text = URDF.read_text()
    i = text.index('<link name="left_wrist_roll_link">')
    (tmp_path / "m.urdf").write_text(
        text[:i] + '<link name="left_wrist_roll_link">\n' + text[text.index("</link>", i) :]
    )
    with caplog.at_level("WARNING", logger="capture_ctrl.urdf"):
        cc.Robot.from_urdf(tmp_path / "m.urdf", "bus", HANDS)
    assert "the bodies of links 'left_wrist_roll_link' have no mass and no inertia" in caplog.text


def test_joint_limits_are_read_as_pinocchio_reads_them_and_a_run_names_each_one_it_crosses(tmp_path, capsys):
    """Issue 36, item 3 (recording): the <limit>s of the URDF as Pinocchio's buildModelFromUrdf
    reads them (position limits of revolute joints; velocity and effort of all), kept through
    the written description; a free motion names the limits it crosses in meta["limits"]
    (joint, kind, limit, first time, worst) and `show` says so."""
    import pinocchio as pin

    text = URDF.read_text().replace(  # the elbow: a range of 2 mrad around 0 (its capture angle is 1.2 rad)
        '<axis xyz="0 1 0"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>\n  <link '
        'name="left_wrist_roll_link">', '<axis xyz="0 1 0"/><limit lower="-0.001" upper="0.001" effort="100" '
        'velocity="1e-4"/></joint>\n  <link name="left_wrist_roll_link">', 1)  # fmt: skip
    path = tmp_path / "limits.urdf"
    path.write_text(text)
    out = tmp_path / "r.toml"
    assert main(["-q", "robot", "import", str(path), "--base", "bus", "--hand", "left=left_tool", "--hand",
                 "right=right_tool", "--with", str(URDF.with_name("satellite-dual.extra.toml")), "--out",
                 str(out)]) == 0  # fmt: skip
    cfg = cc.load_config(str(out))
    limits = cfg.robot.joint_limits()
    pm = pin.buildModelFromUrdf(str(path))
    for name in cfg.robot.joint_names:
        j, got = pm.getJointId(name), limits.get(name, {})
        qi, vi = pm.idx_qs[j], pm.idx_vs[j]
        for kind, pin_value in (("velocity", pm.velocityLimit[vi]), ("effort", pm.effortLimit[vi])):
            assert got.get(kind, np.inf) == pin_value, (name, kind)  # no <limit>: none (Pinocchio: inf)
        if pm.nqs[j] == 1:  # revolute: position limits; continuous (cos, sin): none
            assert (got["lower"], got["upper"]) == (pm.lowerPositionLimit[qi], pm.upperPositionLimit[qi])
        else:
            assert "lower" not in got and "upper" not in got
    run = tmp_path / "run.npz"
    assert main(["-q", "simulate", "--config", str(out), "--no-control", "--t-end", "1", "--out", str(run)]) == 0
    r = cc.SimResult.load(run)
    crossed = {(c["joint"], c["kind"]): c for c in r.meta["limits"]}
    assert set(crossed) == {("left_elbow", "upper"), ("left_elbow", "velocity")}, crossed
    up, vel = crossed[("left_elbow", "upper")], crossed[("left_elbow", "velocity")]
    j = 7 + cfg.robot.joint_names.index("left_elbow")
    assert up["first_t"] == 0.0 and up["worst"] == r.q[:, j].max() and up["limit"] == 0.001
    moving = np.abs(r.v[:, j - 1]) > 1e-4
    assert vel["first_t"] == r.t[moving.argmax()] and vel["worst"] == np.abs(r.v[:, j - 1]).max()
    capsys.readouterr()
    assert main(["show", str(run)]) == 0
    assert "limits      CROSSED: left_elbow upper 0.001 rad (from t = 0 s" in capsys.readouterr().out
    stopped = tmp_path / "stopped.npz"  # simulation.limits = "stop": a LimitError at the first sample, kept
    assert main(["-q", "simulate", "--config", str(out), "--no-control", "--t-end", "1", "--set",
                 "simulation.limits=stop", "--out", str(stopped)]) == 1  # fmt: skip
    err = capsys.readouterr().err
    assert re.search(r"t = 0.0000 s: joint left_elbow crossed its upper limit 0.001 rad \([\d.]+\); simulation.limits"
                     r' = "stop"', err), err  # fmt: skip
    s = cc.SimResult.load(stopped)
    assert s.status == "incomplete" and s.t[-1] == 0.0 and s.meta["limits"][0]["kind"] == "upper"
    with pytest.raises(cc.LimitError):
        cc.simulate(cfg.with_changes({"simulation": {"limits": "stop", "t_end": 1.0}}))


@pytest.mark.parametrize("limits,match", [
    ({"velocity": 0.0}, r"limits.velocity must be > 0 \[rad/s\]"),
    ({"lower": 1.0, "upper": -1.0}, r"lower = 1 rad must be <= upper = -1 rad"),
    ({"speed": 1.0}, r"unknown key .*speed"),
])  # fmt: skip
def test_bad_joint_limits_are_refused_naming_the_key(limits, match):
    from capture_ctrl.robot3d import SpatialRobot

    data = cc.Robot.from_urdf(URDF, "bus", HANDS).as_dict()
    data["arms"][0]["links"][1]["limits"] = limits
    with pytest.raises(cc.ConfigError, match=match):
        SpatialRobot.from_mapping(data)


# --- planar limits and torque saturation (issue 36, item 3) ------------------------------------
def _with_limits(robot, arm_index: int, link_index: int, **limits):
    arm = robot.arms[arm_index]
    links = list(arm.links)
    links[link_index] = dataclasses.replace(links[link_index], limits=tuple(sorted(limits.items())))
    arms = list(robot.arms)
    arms[arm_index] = dataclasses.replace(arm, links=tuple(links))
    return dataclasses.replace(robot, arms=tuple(arms))


def test_a_planar_description_holds_joint_limits_and_a_run_names_and_stops_at_them(tmp_path):
    """The planar TOML takes the same per-joint ``limits``; a free motion names each limit it
    crosses and ``simulation.limits = "stop"`` stops at the first (the Python loop records it)."""
    base = cc.load_config().with_changes({"controller": {"name": "none"}, "simulation": {"t_end": 2.0}})
    free = cc.simulate(base)
    j = 3 + base.robot.joint_names.index("left_2")
    q_hi = float(free.q[:, j].max())
    robot = _with_limits(base.robot, 0, 1, upper=q_hi - 1e-4, lower=-3.0, velocity=10.0)
    path = tmp_path / "robot.toml"
    path.write_text(robot.toml())
    assert cc.Robot.from_toml(path) == robot and robot.joint_limits() == {"left_2": {"lower": -3.0,
                                                                                    "upper": q_hi - 1e-4,
                                                                                    "velocity": 10.0}}  # fmt: skip
    cfg = dataclasses.replace(base, robot=robot)
    r = cc.simulate(cfg)
    hits = r.meta["limits"]
    first = int(np.argmax(r.q[:, j] > q_hi - 1e-4))
    assert [(h["joint"], h["kind"]) for h in hits] == [("left_2", "upper")] and hits[0]["first_t"] == r.t[first]
    assert hits[0]["worst"] == q_hi and r.success
    with pytest.raises(cc.LimitError, match=rf"t = {r.t[first]:.4f} s: joint left_2 crossed its upper limit"):
        cc.simulate(cfg.with_changes({"simulation": {"limits": "stop"}}))
    stopped = cc.simulate(cfg.with_changes({"simulation": {"limits": "stop"}}), check=False)
    assert stopped.status == "incomplete" and stopped.t[-1] == r.t[first]
    assert np.array_equal(stopped.q, r.q[: first + 1])  # the same run up to the sample that crossed
    data = robot.as_dict()
    data["arms"][0]["links"][1]["limits"] = {"lower": 1.0, "upper": -1.0}
    with pytest.raises(cc.ConfigError, match=r"robot.arms\[0\].links\[1\].limits: lower = 1 rad must be <= upper"):
        cc.Robot.from_mapping(data)


@pytest.mark.parametrize("dimension", [2, 3])
def test_saturation_clips_the_commanded_torques_to_the_effort_limits(dimension):
    """``controller.saturate``: no held joint torque exceeds its effort limit, and
    meta["saturation"] names each joint clipped, its first time and its worst command; without
    effort limits it changes nothing."""
    cfg = (cc.load_config() if dimension == 2 else cc.load_config("spatial-dual")).with_changes(
        {"simulation": {"t_end": 2.6}})  # fmt: skip
    nb = 3 if dimension == 2 else 6
    free = cc.simulate(cfg)
    peak = np.abs(free.tau[:, nb:]).max(axis=0)
    k = int(np.argmax(peak))  # the joint with the largest torque: limited to half of it
    arm, link = divmod(k, len(cfg.robot.arms[0].links))
    effort = 0.5 * float(peak[k])
    robot = _with_limits(cfg.robot, arm, link, effort=effort)
    name = robot.joint_names[k]
    limited = dataclasses.replace(cfg, robot=robot)
    r = cc.simulate(limited.with_changes({"controller": {"saturate": True}}))
    assert np.abs(r.tau[:, nb + k]).max() == pytest.approx(effort, rel=1e-12)
    assert np.abs(np.delete(r.tau[:, nb:], k, axis=1)).max() > 0  # the others act
    (sat,) = r.meta["saturation"]
    assert sat["joint"] == name and sat["limit"] == effort and sat["worst"] > effort
    assert sat["first_t"] >= cfg.controller.t_on and r.meta["loop"]["compiled"] == 0
    unsaturated = cc.simulate(limited)
    assert any(h["joint"] == name and h["kind"] == "effort" for h in unsaturated.meta["limits"])
    from capture_ctrl.report import limit_findings  # show and the report name both

    assert f"saturated   {name} at {effort:.4g} N m" in r.summary()
    (said,) = limit_findings({"rfnn-hinf": r})
    assert said.startswith(f"- **rfnn-hinf saturated** its torques (controller.saturate): {name} at")
    assert f"{name} effort {effort:.4g} N m" in limit_findings({"rfnn-hinf": unsaturated})[0]
    same = cc.simulate(cfg.with_changes({"controller": {"saturate": True}}))  # no effort limit anywhere
    assert same.meta["saturation"] == [] and np.abs(same.tau - free.tau).max() <= 1e-9 * np.abs(free.tau).max()


def test_a_lone_arm_asks_for_a_bus_and_gets_one_from_the_flags_or_the_with_file(tmp_path, capsys):
    """Issue 36, item 2: a base link with no mass is refused with the flags that give it a bus;
    --base-mass/--base-inertia (or [base] in --with) add the same body as an <inertial> would."""
    text = URDF.read_text()
    bus = '<inertial><origin xyz="0.02 -0.01 0.05" rpy="0 0 0.1"/><mass value="480.0"/><inertia ixx="80.0" iyy="85.0" izz="78.0" ixy="0.5" ixz="-0.3" iyz="0.2"/></inertial>'  # noqa: E501
    camera = '<mass value="20.0"/>'
    assert bus in text and camera in text
    at_origin = text.replace(bus, bus.replace('xyz="0.02 -0.01 0.05" rpy="0 0 0.1"', 'xyz="0 0 0" rpy="0 0 0"'))
    lone = text.replace(bus, "").replace(camera, '<mass value="0.0"/>')
    (tmp_path / "origin.urdf").write_text(at_origin.replace(camera, '<mass value="0.0"/>'))
    (tmp_path / "lone.urdf").write_text(lone)
    args = ["robot", "import", str(tmp_path / "lone.urdf"), "--base", "bus", "--hand", "left=left_tool", "--hand",
            "right=right_tool"]  # fmt: skip
    assert main([*args, "--out", str(tmp_path / "r.toml")]) == 2
    err = capsys.readouterr().err
    assert "has no mass: a lone arm needs a bus: give --base-mass KG and --base-inertia" in err and err.count("\n") == 1
    assert main([*args, "--base-mass", "480", "--base-inertia", "80,85,78,0.5,-0.3,0.2", "--out",
                 str(tmp_path / "r.toml")]) == 0  # fmt: skip
    (tmp_path / "with.toml").write_text("[base]\nmass = 480.0\ninertia = [80.0, 85.0, 78.0, 0.5, -0.3, 0.2]\n")
    assert main([*args, "--with", str(tmp_path / "with.toml"), "--out", str(tmp_path / "w.toml")]) == 0
    reference = cc.Robot.from_urdf(tmp_path / "origin.urdf", "bus", HANDS)
    for out in ("r.toml", "w.toml"):
        got = cc.Robot.from_toml(tmp_path / out)
        assert got.base_mass == reference.base_mass
        assert_close(got.base_inertia, reference.base_inertia, rtol=0, atol=1e-12, what="bus inertia")
        assert_close(got.vector(), reference.vector(), rtol=0, atol=1e-12, what="every number")
    assert main([*args, "--base-mass", "480", "--out", str(tmp_path / "x.toml")]) == 2
    assert "--base-mass and --base-inertia go together" in capsys.readouterr().err
