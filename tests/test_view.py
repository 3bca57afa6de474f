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
