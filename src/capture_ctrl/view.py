"""A run in 3D in the browser: one self-contained HTML page (``capture-ctrl view``).

The page draws the base and the target as boxes of their equivalent inertia (the uniform
box with the body's mass and principal moments, along its principal axes), each arm as
cylinders through its joints, the hands' frames, and the base's and the target's trails,
with a time slider and a play button. The 3D scene is three.js (``viewer/three-bundle.min.js``:
three 0.187.0 and its OrbitControls, bundled by esbuild from ``viewer/three-entry.js``; MIT,
``viewer/LICENSE.three``), inlined, so the page works offline. A planar robot is drawn in
its plane (z = 0). URDF visual meshes are not drawn (the description keeps no meshes).
"""

from __future__ import annotations

import html
import json
import math
from importlib import resources

import numpy as np

__all__ = ["View", "equivalent_box", "scene", "scene_title", "view", "view_html"]

#: Most frames a page holds (a longer run is sampled evenly; the trails keep every sample).
MAX_FRAMES = 400


def equivalent_box(mass: float, inertia) -> tuple[list[float], list[float]]:
    """The uniform box of ``mass`` and the inertia tensor ``inertia`` (6 entries ``[Ixx,
    Iyy, Izz, Ixy, Ixz, Iyz]``, or a planar ``I_zz``): its side lengths [m] and the
    quaternion ``(x, y, z, w)`` of its principal axes in the body frame.

    Parameters
    ----------
    mass : float
        [kg]; a massless body gets a small cube.
    inertia : float or (6,) array
        [kg m^2].
    """
    J = np.atleast_1d(np.asarray(inertia, dtype=float))
    if not mass > 0:
        return [0.05] * 3, [0.0, 0.0, 0.0, 1.0]
    if J.size == 1:  # a planar body: a square plate of that I_zz, a tenth as thick
        s = math.sqrt(max(6.0 * float(J[0]) / mass, 1e-6))
        return [s, s, 0.1 * s], [0.0, 0.0, 0.0, 1.0]
    T = np.array([[J[0], J[3], J[4]], [J[3], J[1], J[5]], [J[4], J[5], J[2]]])
    moments, axes = np.linalg.eigh(T)
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    total = moments.sum()
    sides = [math.sqrt(max(6.0 * (total - 2 * m) / mass, 1e-6)) for m in moments]  # a^2 = 6 (I_j + I_k - I_i) / m
    from .robot3d import quat_from_matrix

    return sides, quat_from_matrix(axes).tolist()


def _frames(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, MAX_FRAMES)).round().astype(int))


def _quat_z(theta: float) -> list[float]:
    return [0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)]


def _poses(r, model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Base and target positions (N, 3) and quaternions (N, 4) of every sample."""
    if model.dimension == 3:
        return r.q[:, :3], r.q[:, 3:7], r.target_q[:, :3], r.target_q[:, 3:7]
    X, zeros = r.X, np.zeros(len(r.t))
    quats = [np.array([_quat_z(th) for th in X[:, k]]) for k in (2, 5)]
    return np.c_[X[:, 0], X[:, 1], zeros], quats[0], np.c_[X[:, 3], X[:, 4], zeros], quats[1]


def _chains(model, q: np.ndarray) -> list[list[list[float]]]:
    """Each arm's polyline from the base centre through its joints to its hand (3D points)."""
    if model.dimension == 3:
        P = np.asarray(model.fn("points")(q, model.c), dtype=float)
    else:
        p2 = model.points(q)
        P = np.vstack([p2, np.zeros(p2.shape[1])])
    out, at = [], 1
    for arm in model.robot.arms:
        n = len(arm.links) + 1
        out.append(np.column_stack([P[:, 0], P[:, at : at + n]]).T.round(6).tolist())
        at += n
    return out


def _hand_frames(model, q: np.ndarray, target_quat: np.ndarray) -> list[list[float]]:
    """Each gripping arm's hand frame: origin (3) and quaternion (4)."""
    from .robot3d import quat_from_matrix

    out = []
    for k, arm in enumerate(model.robot.arms):
        if not arm.grip:
            continue
        if model.dimension == 3:
            x, R, _ = model.hand(k, q)
            out.append([*np.round(x, 6).tolist(), *quat_from_matrix(R).round(9).tolist()])
        else:
            tip = _chains(model, q)[k][-1]
            theta = 2 * math.atan2(target_quat[2], target_quat[3]) + arm.grip.alpha
            out.append([*tip, *_quat_z(theta)])
    return out


def scene(r, model) -> dict:
    """What the page draws, as JSON data: the bodies, and per frame the chains, hands and poses.

    Parameters
    ----------
    r : SimResult
        A planar or spatial run.
    model : Model
        Its compiled model (for the chain's points and the hands' frames).
    """
    robot = model.robot
    base_p, base_q, target_p, target_q = _poses(r, model)
    frames = _frames(len(r.t))
    t_on = float(r.meta.get("config", {}).get("controller", {}).get("t_on", math.inf))
    if r.meta.get("controller") == "none":
        t_on = math.inf
    links = [[float(link.mass) for link in arm.links] for arm in robot.arms]
    return {
        "title": scene_title(r, model),
        "dimension": model.dimension,
        "t_on": t_on if math.isfinite(t_on) else None,
        "base_box": equivalent_box(robot.base_mass, robot.base_inertia),
        "target_box": equivalent_box(robot.target_mass, robot.target_inertia),
        "link_radius": [[float(np.clip(0.03 + 0.012 * math.sqrt(max(m, 0.0)), 0.03, 0.15)) for m in a] for a in links],
        "arm_names": [a.name for a in robot.arms],
        "trail_base": base_p.round(6).tolist(),
        "trail_target": target_p.round(6).tolist(),
        "frames": [
            {
                "t": float(r.t[k]),
                "base": [*base_p[k].round(6).tolist(), *base_q[k].round(9).tolist()],
                "target": [*target_p[k].round(6).tolist(), *target_q[k].round(9).tolist()],
                "chains": _chains(model, r.q[k]),
                "hands": _hand_frames(model, r.q[k], target_q[k]),
            }
            for k in frames
        ],  # fmt: skip
    }


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
 body {{ margin: 0; font: 14px sans-serif; background: #f4f4f4; }}
 #bar {{ position: fixed; left: 0; right: 0; bottom: 0; padding: 8px 12px; background: rgba(255,255,255,.92);
         display: flex; gap: 12px; align-items: center; }}
 #slider {{ flex: 1; }} #info {{ position: fixed; top: 8px; left: 12px; }}
</style></head>
<body>
<div id="info"><b>{title}</b><br><span id="phase"></span></div>
<div id="bar"><button id="play">play</button><input id="slider" type="range" min="0" value="0" step="1">
<span id="time"></span></div>
<script>{three}</script>
<script id="scene-data" type="application/json">{data}</script>
<script>{app}</script>
</body></html>
"""

_APP = r"""
(function () {
  const D = JSON.parse(document.getElementById('scene-data').textContent);
  const T = THREE;
  const scene = new T.Scene();
  scene.background = new T.Color(0xf4f4f4);
  const camera = new T.PerspectiveCamera(45, innerWidth / innerHeight, 0.01, 1000);
  camera.up.set(0, 0, 1);
  const renderer = new T.WebGLRenderer({antialias: true, preserveDrawingBuffer: true});
  renderer.setSize(innerWidth, innerHeight);
  document.body.appendChild(renderer.domElement);
  scene.add(new T.AmbientLight(0xffffff, 0.6));
  const sun = new T.DirectionalLight(0xffffff, 1.2); sun.position.set(5, -8, 10); scene.add(sun);

  function box(spec, color) {
    const [sides, q] = spec;
    const mesh = new T.Mesh(new T.BoxGeometry(sides[0], sides[1], sides[2]),
                            new T.MeshStandardMaterial({color: color, transparent: true, opacity: 0.55}));
    mesh.quaternion.set(q[0], q[1], q[2], q[3]);
    const body = new T.Group(); body.add(mesh); body.add(new T.AxesHelper(0.6 * Math.max(...sides)));
    scene.add(body); return body;
  }
  const base = box(D.base_box, 0x8899aa), target = box(D.target_box, 0xcc4433);
  const palette = [0x1f77b4, 0x2ca02c, 0x9467bd, 0xff7f0e];
  const links = D.frames[0].chains.map((chain, a) => chain.slice(1).map((_, i) => {
    const r = i === 0 ? 0.02 : D.link_radius[a][i - 1];
    const m = new T.Mesh(new T.CylinderGeometry(r, r, 1, 16), new T.MeshStandardMaterial({color: palette[a % 4]}));
    scene.add(m); return m;
  }));
  const hands = D.frames[0].hands.map(() => { const h = new T.AxesHelper(0.3); scene.add(h); return h; });
  function trail(points, color) {
    const g = new T.BufferGeometry();
    g.setAttribute('position', new T.Float32BufferAttribute(points.flat(), 3));
    scene.add(new T.Line(g, new T.LineBasicMaterial({color: color})));
  }
  trail(D.trail_base, 0x556677); trail(D.trail_target, 0xcc4433);

  const up = new T.Vector3(0, 1, 0);
  function segment(mesh, a, b) {
    const pa = new T.Vector3(...a), pb = new T.Vector3(...b), d = pb.clone().sub(pa);
    const len = Math.max(d.length(), 1e-6);
    mesh.position.copy(pa.add(pb).multiplyScalar(0.5));
    mesh.quaternion.setFromUnitVectors(up, d.multiplyScalar(1 / len));
    mesh.scale.set(1, len, 1);
  }
  function pose(obj, p) { obj.position.set(p[0], p[1], p[2]); obj.quaternion.set(p[3], p[4], p[5], p[6]); }

  const slider = document.getElementById('slider'), label = document.getElementById('time');
  const phase = document.getElementById('phase');
  slider.max = D.frames.length - 1;
  let current = 0;
  function show(k) {
    current = k; const F = D.frames[k];
    pose(base, F.base); pose(target, F.target);
    F.chains.forEach((chain, a) => chain.slice(1).forEach((p, i) => segment(links[a][i], chain[i], p)));
    F.hands.forEach((h, i) => pose(hands[i], F.hands[i]));
    label.textContent = 't = ' + F.t.toFixed(3) + ' s';
    phase.textContent = D.t_on === null || F.t < D.t_on ? 'free motion (no control)'
                                                        : 'control (from t_on = ' + D.t_on + ' s)';
    slider.value = k;
    renderer.render(scene, camera);
  }
  // the camera sees every point of the run
  const all = [...D.trail_base, ...D.trail_target, ...D.frames.flatMap(F => F.chains.flat())];
  const lo = [0, 1, 2].map(i => Math.min(...all.map(p => p[i])));
  const hi = [0, 1, 2].map(i => Math.max(...all.map(p => p[i])));
  const centre = new T.Vector3(...lo.map((v, i) => (v + hi[i]) / 2));
  const size = Math.max(...hi.map((v, i) => v - lo[i]), 1);
  camera.position.set(centre.x + 1.2 * size, centre.y - 1.6 * size, centre.z + 1.1 * size);
  const controls = new T.OrbitControls(camera, renderer.domElement);
  controls.target.copy(centre); controls.update();
  controls.addEventListener('change', () => renderer.render(scene, camera));
  slider.addEventListener('input', () => show(Number(slider.value)));
  let timer = null;
  document.getElementById('play').addEventListener('click', (e) => {
    if (timer) { clearInterval(timer); timer = null; e.target.textContent = 'play'; return; }
    e.target.textContent = 'pause';
    timer = setInterval(() => show((current + 1) % D.frames.length), 50);
  });
  addEventListener('resize', () => {
    camera.aspect = innerWidth / innerHeight; camera.updateProjectionMatrix();
    renderer.setSize(innerWidth, innerHeight); renderer.render(scene, camera);
  });
  // for tests and scripts: the frame shown and the bodies' positions
  window.viewer = {frames: D.frames.length, show: show, frame: () => current,
                   basePosition: () => base.position.toArray(), targetPosition: () => target.position.toArray()};
  show(0);
})();
"""


def view_html(r, model) -> str:
    """The page of a run (module docstring).

    Parameters
    ----------
    r : SimResult
    model : Model
        Its compiled model.
    """
    data = json.dumps(scene(r, model), separators=(",", ":")).replace("</", "<\\/")
    three = resources.files("capture_ctrl").joinpath("viewer", "three-bundle.min.js").read_text()
    title = html.escape(scene_title(r, model))
    return _PAGE.format(title=title, three=three, data=data, app=_APP)


def scene_title(r, model) -> str:
    """The page's title: scenario, controller and structure.

    Parameters
    ----------
    r : SimResult
    model : Model
    """
    return f"{r.meta.get('scenario', '')}: {r.meta.get('controller', '')} ({model.structure.slug})"


class View:
    """A run's page, shown inline in a notebook (``_repr_html_``) or saved (:meth:`save`).

    Parameters
    ----------
    page : str
        The page's HTML.
    """

    def __init__(self, page: str):
        self.html = page

    def _repr_html_(self) -> str:
        return f'<iframe srcdoc="{html.escape(self.html)}" style="width:100%;height:600px;border:0"></iframe>'

    def save(self, path) -> None:
        """Write the page to ``path`` (atomically).

        Parameters
        ----------
        path : str or Path
        """
        from .io import atomic_write

        atomic_write(path, self.html)


def view(r, model=None) -> View:
    """The page of a run as a :class:`View` (``SimResult.view()``).

    Parameters
    ----------
    r : SimResult
    model : Model, optional
        Its compiled model (loaded from the run's robot if omitted; never built for a page
        if it is not there: the build is the usual cached one).

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> r = cc.simulate(cc.load_config().with_changes({"simulation": {"t_end": 2.1}}))
    >>> page = r.view()
    >>> page.html.startswith("<!DOCTYPE html>"), "OrbitControls" in page.html
    (True, True)
    """
    if model is None:
        from .model import load_model
        from .robot import Robot

        model = load_model(Robot.from_mapping(r.meta["robot"]))
    return View(view_html(r, model))
