"""The 3D view in the browser (issue 36, item 5): `capture-ctrl view RUN --out run.html`."""

from __future__ import annotations

import json
import re
import shutil

import numpy as np
import pytest
from conftest import assert_close

import capture_ctrl as cc
from capture_ctrl.cli import main
from capture_ctrl.view import MAX_FRAMES, equivalent_box, view


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A short planar and a short spatial run, saved."""
    folder = tmp_path_factory.mktemp("view")
    out = {}
    for name, config in (("planar", cc.load_config()), ("spatial", cc.load_config("spatial-dual"))):
        r = cc.simulate(config.with_changes({"simulation": {"t_end": 2.5}}))
        r.save(folder / f"{name}.npz")
        out[name] = folder / f"{name}.npz"
    return out


def test_the_equivalent_box_has_the_body_s_mass_and_inertia():
    """A uniform box of sides (a, b, c), turned: its tensor gives back its sides and axes."""
    from scipy.spatial.transform import Rotation

    m, sides = 12.0, np.array([0.5, 1.0, 2.0])
    I_box = (
        m / 12 * np.diag([sides[1] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[2] ** 2, sides[0] ** 2 + sides[1] ** 2])
    )
    R = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    T = R @ I_box @ R.T
    got, quat = equivalent_box(m, [T[0, 0], T[1, 1], T[2, 2], T[0, 1], T[0, 2], T[1, 2]])
    axes = Rotation.from_quat(quat).as_matrix()
    assert_close(sorted(got), sorted(sides), rtol=1e-12, atol=0, what="sides")
    for k, side in enumerate(got):  # each side lies along the box's own axis of that length
        j = int(np.argmin(np.abs(sides - side)))
        assert abs(abs(axes[:, k] @ R[:, j]) - 1) < 1e-12
    assert equivalent_box(0.0, [1, 1, 1, 0, 0, 0])[0] == [0.05] * 3  # massless: a marker


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_the_page_is_self_contained_and_holds_the_run(runs, kind):
    r = cc.SimResult.load(runs[kind])
    page = view(r)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page.html)  # nothing fetched: offline
    assert "THREE" in page.html and "OrbitControls" in page.html
    data = json.loads(re.search(r'<script id="scene-data" type="application/json">(.*?)</script>', page.html,
                                re.S).group(1))  # fmt: skip
    frames = data["frames"]
    assert len(frames) == min(len(r.t), MAX_FRAMES) and frames[0]["t"] == r.t[0] and frames[-1]["t"] == r.t[-1]
    k = len(r.t) - 1
    if kind == "spatial":  # the poses are the run's own samples
        assert_close(frames[-1]["base"][:3], r.q[k, :3], rtol=0, atol=1e-6, what="base")
        assert_close(frames[-1]["target"][:3], r.target_q[k, :3], rtol=0, atol=1e-6, what="target")
        model = cc.load_model(cc.Robot.from_mapping(r.meta["robot"]))
        hand = model.hand(0, r.q[k])[0]
        assert_close(frames[-1]["chains"][0][-1], hand, rtol=0, atol=1e-6, what="hand")
    else:
        assert_close(frames[-1]["target"][:2], r.X[k, 3:5], rtol=0, atol=1e-6, what="target")
    assert len(data["trail_base"]) == len(r.t)
    assert "<iframe srcdoc=" in page._repr_html_()


def test_the_command_refuses_a_page_it_cannot_write(runs, tmp_path, capsys):
    assert main(["view", str(runs["planar"]), "--out", str(tmp_path / "run.png")]) == 2
    err = capsys.readouterr().err
    assert "the page is HTML; give a file name ending in .html" in err and err.count("\n") == 1
    out = tmp_path / "run.html"
    out.write_text("mine")
    assert main(["view", str(runs["planar"]), "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_text() == "mine"
    assert main(["-q", "view", str(runs["planar"]), "--out", str(out), "--force"]) == 0
    assert out.read_text().startswith("<!DOCTYPE html>")


def _browser() -> str | None:
    names = ("chromium", "chromium-browser", "chromium-headless-shell", "google-chrome", "headless_shell")
    return next((shutil.which(n) for n in names if shutil.which(n)), None)


@pytest.mark.parametrize("kind", ["planar", "spatial"])
def test_the_page_draws_and_its_slider_moves_the_scene_in_headless_chromium(runs, kind, tmp_path):
    """In a real browser: no console error, a drawn canvas, and the slider changes the scene."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is a test extra")
    browser_path = _browser()
    if browser_path is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium; .ci/run installs it)")
    page_file = tmp_path / "run.html"
    assert main(["-q", "view", str(runs[kind]), "--out", str(page_file)]) == 0
    with sync_api.sync_playwright() as p:
        flags = ["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"]  # WebGL without a GPU
        browser = p.chromium.launch(executable_path=browser_path, args=flags)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 600})
            errors: list[str] = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(page_file.as_uri())
            page.wait_for_function("window.viewer !== undefined", timeout=60_000)
            first = page.locator("canvas").screenshot()
            pixels = page.evaluate("""() => { const c = document.querySelector('canvas');
                const g = c.getContext('webgl2') || c.getContext('webgl'); const px = new Uint8Array(4 * 64 * 64);
                g.readPixels(c.width / 2 - 32, c.height / 2 - 32, 64, 64, g.RGBA, g.UNSIGNED_BYTE, px);
                return Array.from(new Set(px)).length; }""")  # fmt: skip
            before = page.evaluate("window.viewer.targetPosition()")
            last = page.evaluate("window.viewer.frames") - 1
            page.locator("#slider").fill(str(last))
            assert page.evaluate("window.viewer.frame()") == last
            after = page.evaluate("window.viewer.targetPosition()")
            moved = page.locator("canvas").screenshot()
            assert "t = 2.500 s" in page.locator("#time").inner_text()
        finally:
            browser.close()
    assert not errors, errors
    assert pixels > 8  # the scene is drawn at the centre, not a blank background
    assert np.linalg.norm(np.subtract(after, before)) > 1e-3 and first != moved


def test_the_figures_draw_the_target_as_its_box_and_crop_the_idle_tail(runs):
    """Issue 36, item 6: the snapshots' target box has the equivalent box's edges around the
    target's centre; the torque plot's crop starts where every input has died out."""
    from capture_ctrl.plotting import _idle_from
    from capture_ctrl.plotting3d import _segments, _target_box

    r = cc.SimResult.load(runs["spatial"])
    model = cc.load_model(cc.Robot.from_mapping(r.meta["robot"]))
    segs = _segments(model, r.q[-1])
    edges = _target_box(model, segs).T.reshape(12, 3, 3)[:, :2]  # 12 edges of 2 corners (and a NaN break)
    lengths = np.sort(np.linalg.norm(edges[:, 1] - edges[:, 0], axis=1))
    sides = np.sort(equivalent_box(model.robot.target_mass, model.robot.target_inertia)[0])
    assert_close(lengths, np.repeat(sides, 4), rtol=1e-12, atol=0, what="edges")
    assert_close(edges.reshape(-1, 3).mean(axis=0), r.target_q[-1, :3], rtol=0, atol=1e-9, what="centre")
    t = np.linspace(0, 10, 1001)
    tau = np.c_[np.exp(-t), -2 * np.exp(-t)]
    assert _idle_from(t, tau) == pytest.approx(-np.log(1e-3), abs=0.02)  # |tau| < 1e-3 of the peak from there
    assert _idle_from(t, np.c_[np.cos(t)]) is None  # active to the end: nothing to crop


@pytest.mark.parametrize("kind", ["planar", pytest.param("spatial", marks=pytest.mark.slow)])
def test_the_gif_says_how_far_it_is(runs, kind, tmp_path):
    """Issue 37, item 4: the animation (the longest part of ``plot``) reports each quarter."""
    from capture_ctrl.plotting import plot_run

    lines: list[str] = []
    written = plot_run(runs[kind], tmp_path / "figures", gif=True, say=lines.append)
    assert (tmp_path / "figures" / "capture.gif") in written
    assert len(lines) >= 4 and all(line.startswith("plot: capture.gif frame ") for line in lines)
    assert re.fullmatch(r"plot: capture.gif frame (\d+)/\1 in \d+ s", lines[-1]), lines[-1]


# ---- URDF visuals (issue 36, item 5: "URDF visual meshes where present") ----


def _stl(path, triangles) -> None:
    """A binary STL file of ``triangles`` (each three 3D points)."""
    import struct

    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(triangles)))
        for tri in triangles:
            f.write(struct.pack("<12fH", 0.0, 0.0, 0.0, *np.ravel(tri), 0))


#: Visuals added to the shipped satellite-dual.urdf: link -> (origin xyz, rpy, geometry XML).
VISUALS = {
    "bus": ("0 0 0", "0 0 0", '<box size="1.2 1.0 0.8"/>'),
    "camera": ("0.05 0 0", "0 0.2 0", '<sphere radius="0.05"/>'),  # fixed to the bus: drawn on the base
    "left_shoulder_yaw_link": ("0 0 0.1", "0.3 0 0.1",
                               '<mesh filename="package://mypkg/meshes/tet.stl" scale="2 2 2"/>'),
    "left_elbow_link": ("0.2 0 0", "0 1.5707963 0", '<cylinder radius="0.04" length="0.4"/>'),
    "left_flange": ("0 0 0.02", "0 0 0", '<mesh filename="package://mypkg/meshes/missing.stl"/>'),  # not there
}  # fmt: skip


@pytest.fixture(scope="module")
def visual_robot(tmp_path_factory):
    """The satellite-dual URDF with visuals (a box, a sphere on a merged link, a cylinder, an
    STL mesh found through package://, a missing mesh), imported with its capture."""
    from lxml import etree

    from capture_ctrl.examples import example_path

    root = tmp_path_factory.mktemp("visuals") / "mypkg"
    (root / "urdf").mkdir(parents=True)
    (root / "meshes").mkdir()
    _stl(root / "meshes" / "tet.stl", [[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], [[0, 0, 0], [0, 0.1, 0], [0, 0, 0.1]]])
    source = example_path("satellite-dual-urdf")
    tree = etree.parse(str(source))
    for link in tree.getroot().iter("link"):
        if link.get("name") in VISUALS:
            xyz, rpy, geometry = VISUALS[link.get("name")]
            color = '<material name="m"><color rgba="0.2 0.4 0.6 1"/></material>'
            link.append(etree.fromstring(f'<visual><origin xyz="{xyz}" rpy="{rpy}"/><geometry>{geometry}</geometry>'
                                         f"{color}</visual>"))  # fmt: skip
    urdf = root / "urdf" / "sat.urdf"
    tree.write(str(urdf))
    out = root / "robot.toml"
    extra = source.with_name("satellite-dual.extra.toml")
    argv = ["-q", "robot", "import", str(urdf), "--base", "bus", "--hand", "left=left_tool", "--hand",
            "right=right_tool", "--with", str(extra), "--out", str(out)]  # fmt: skip
    return urdf, out, argv


def test_urdf_visuals_are_kept_in_their_bodies_frames(visual_robot, caplog):
    """Every visual found, on the body it is merged into, where yourdfpy's own forward
    kinematics puts it (relative to the bus link, at a random posture); a missing mesh is
    named in a warning and left out."""
    import yourdfpy

    urdf, out, argv = visual_robot
    with caplog.at_level("WARNING"):
        assert main(argv) == 0
    assert "missing.stl" in caplog.text and "not found" in caplog.text
    robot = cc.load_config(str(out)).robot
    base = robot.base_visuals
    assert [v.geometry for v in base] == ["box", "sphere"] and base[0].color == (0.2, 0.4, 0.6, 1.0)
    left = robot.arms[0].links
    assert [v.geometry for v in left[0].visuals] == ["mesh"] and left[0].visuals[0].size == (2.0, 2.0, 2.0)
    assert left[0].visuals[0].mesh == str((urdf.parent.parent / "meshes" / "tet.stl").resolve())
    assert sum(len(link.visuals) for arm in robot.arms for link in arm.links) == 2  # the flange's mesh left out
    rng = np.random.default_rng(3)
    q = np.r_[rng.normal(size=3), (lambda u: u / np.linalg.norm(u))(rng.normal(size=4)), rng.normal(size=robot.nq - 7)]
    frames = robot.body_frames(q)
    ours = {"bus": frames[0] @ base[0].origin.matrix(), "camera": frames[0] @ base[1].origin.matrix(),
            "left_shoulder_yaw_link": frames[1] @ left[0].visuals[0].origin.matrix(),
            "left_elbow_link": frames[3] @ left[2].visuals[0].origin.matrix()}  # fmt: skip
    theirs = yourdfpy.URDF.load(str(urdf), build_scene_graph=True, load_meshes=False)
    names = [link.name for arm in robot.arms for link in arm.links]
    theirs.update_cfg({n: q[7 + i] for i, n in enumerate(names)})
    visual = {link.name: link.visuals[0].origin for link in theirs.robot.links if link.visuals}
    bus = ours["bus"]  # the box sits at the bus link's origin, unrotated
    for name, T in ours.items():
        expected = theirs.get_transform(name, "bus") @ visual[name]
        assert_close(np.linalg.solve(bus, T), expected, rtol=0, atol=1e-9, what=name)


def test_the_body_frames_are_the_generated_kinematics():
    """robot.body_frames (numpy, the schema's convention) against the generated ``points``
    (CasADi's tree) at random postures of every spatial example: the joint origins agree."""
    for name in ("spatial-dual", "spatial-7-6"):
        config = cc.load_config(name)
        model = cc.load_model(config.robot)
        rng = np.random.default_rng(7)
        for _ in range(5):
            u = rng.normal(size=4)
            q = np.r_[rng.normal(size=3), u / np.linalg.norm(u), rng.uniform(-3, 3, model.nq - 7)]
            F, P = config.robot.body_frames(q), np.asarray(model.fn("points")(q, model.c))
            at, k = 1, 1
            for arm in config.robot.arms:
                n = len(arm.links)
                assert_close(F[k : k + n, :3, 3], P[:, at : at + n].T, rtol=0, atol=1e-12, what=f"{name} {arm.name}")
                at, k = at + n + 1, k + n


def test_the_page_draws_the_urdf_visuals_in_headless_chromium(visual_robot, tmp_path):
    """The visuals on the page (the STL mesh embedded), posed where the run's samples put
    their bodies, with no console error."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is a test extra")
    browser_path = _browser()
    if browser_path is None:
        pytest.skip("no Chromium on this machine (apt-get install chromium; .ci/run installs it)")
    urdf, out, argv = visual_robot
    if not out.exists():
        assert main(argv) == 0
    run, page_file = tmp_path / "run.npz", tmp_path / "run.html"
    assert main(["-q", "simulate", "--config", str(out), "--t-end", "0.5", "--no-control", "--out", str(run)]) == 0
    assert main(["-q", "view", str(run), "--out", str(page_file)]) == 0
    r = cc.SimResult.load(run)
    expected = cc.Robot.from_mapping(r.meta["robot"]).body_frames(r.q[-1])[1, :3, 3]  # the shoulder's body
    with sync_api.sync_playwright() as p:
        flags = ["--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"]
        browser = p.chromium.launch(executable_path=browser_path, args=flags)
        try:
            page = browser.new_page(viewport={"width": 800, "height": 600})
            errors: list[str] = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(page_file.as_uri())
            page.wait_for_function("window.viewer !== undefined", timeout=60_000)
            shown = page.evaluate("window.viewer.visuals()")
            page.locator("#slider").fill(str(page.evaluate("window.viewer.frames") - 1))
            at = page.evaluate("window.viewer.bodyPosition(1)")
        finally:
            browser.close()
    assert not errors, errors
    assert shown == 4  # box and sphere on the base, the mesh, the cylinder
    assert_close(at, expected, rtol=0, atol=1e-5, what="the shoulder's body on the page")
