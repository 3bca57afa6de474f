"""A run in 3D in the browser: one self-contained HTML page (``capture-ctrl view``).

The page draws the base and the target as boxes of their equivalent inertia (the uniform
box with the body's mass and principal moments, along its principal axes), each arm as
cylinders through its joints, the hands' frames, and the base's and the target's trails,
with a time slider and a play button. The 3D scene is three.js (``viewer/three-bundle.min.js``:
three 0.187.0 and its OrbitControls, bundled by esbuild from ``viewer/three-entry.js``; MIT,
``viewer/LICENSE.three``), inlined, so the page works offline. A planar robot is drawn in
its plane (z = 0). A spatial description's visuals (a URDF's ``<visual>`` boxes, cylinders,
spheres and STL, COLLADA or OBJ meshes, which ``robot import`` keeps) are drawn on their bodies
instead of the inertia boxes and cylinders, each mesh file embedded once; a mesh file that is
gone when the page is made is left out with a warning naming it.
"""

from __future__ import annotations

import base64
import html
import json
import logging
import math
import re
from importlib import resources
from pathlib import Path

import numpy as np

__all__ = ["View", "equivalent_box", "scene", "scene_title", "view", "view_html", "visuals"]

log = logging.getLogger(__name__)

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


def _mesh_data(path: str) -> dict | None:
    """A mesh file for the page: its format and its bytes in base64 (a COLLADA file without
    its images, which a page cannot load offline)."""
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        log.warning("the mesh %s cannot be read (%s); the view draws its body without it", path, exc.strerror)
        return None
    kind = Path(path).suffix.lower().lstrip(".")
    if kind == "dae":
        raw = re.sub(rb"<library_images>.*?</library_images>", b"", raw, flags=re.S)
    return {"format": kind, "data": base64.b64encode(raw).decode("ascii")}


def visuals(robot) -> tuple[list[dict], list[dict]]:
    """The page's visuals of a spatial description: per visual its body (0 the base, then the
    links in ``q`` order), geometry, size, pose in the body ``[x, y, z, qx, qy, qz, qw]``,
    colour and mesh (an index into the second list, the mesh files, each once).

    Parameters
    ----------
    robot : Robot
        A planar robot has none.
    """
    from .robot3d import quat_from_matrix

    if robot.dimension != 3:
        return [], []
    bodies = [robot.base_visuals] + [link.visuals for arm in robot.arms for link in arm.links]
    out: list[dict] = []
    meshes: list[dict] = []
    index: dict[str, int | None] = {}
    for k, shapes in enumerate(bodies):
        for v in shapes:
            item = {"body": k, "geometry": v.geometry, "size": list(v.size), "color": list(v.color) or None,
                    "pose": [*v.origin.xyz, *quat_from_matrix(v.origin.matrix()[:3, :3]).tolist()]}  # fmt: skip
            if v.geometry == "mesh":
                if v.mesh not in index:
                    data = _mesh_data(v.mesh)
                    index[v.mesh] = len(meshes) if data is not None else None
                    if data is not None:
                        meshes.append(data)
                if index[v.mesh] is None:
                    continue
                item["mesh"] = index[v.mesh]
            out.append(item)
    return out, meshes


def _body_poses(robot, q: np.ndarray) -> list[list[float]]:
    from .robot3d import quat_from_matrix

    return [[*np.round(T[:3, 3], 6).tolist(), *quat_from_matrix(T[:3, :3]).round(9).tolist()]
            for T in robot.body_frames(q)]  # fmt: skip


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
    shapes, meshes = visuals(robot)
    drawn = sorted({v["body"] for v in shapes})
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
        "visuals": shapes,
        "meshes": meshes,
        "drawn_bodies": drawn,  # the bodies drawn by their visuals, not by a box or a cylinder
        "frames": [
            {
                "t": float(r.t[k]),
                "base": [*base_p[k].round(6).tolist(), *base_q[k].round(9).tolist()],
                "target": [*target_p[k].round(6).tolist(), *target_q[k].round(9).tolist()],
                "chains": _chains(model, r.q[k]),
                "hands": _hand_frames(model, r.q[k], target_q[k]),
                "bodies": _body_poses(robot, r.q[k]) if shapes else [],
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
  const drawn = new Set(D.drawn_bodies);
  if (drawn.has(0)) base.children[0].visible = false;  // the base's own visuals instead of its box
  const palette = [0x1f77b4, 0x2ca02c, 0x9467bd, 0xff7f0e];
  let first = 1;  // the body index of each arm's first link (0 is the base)
  const links = D.frames[0].chains.map((chain, a) => {
    const start = first; first += chain.length - 2;
    return chain.slice(1).map((_, i) => {
      const r = i === 0 ? 0.02 : D.link_radius[a][i - 1];
      const m = new T.Mesh(new T.CylinderGeometry(r, r, 1, 16), new T.MeshStandardMaterial({color: palette[a % 4]}));
      m.visible = !(i === 0 ? drawn.has(0) : drawn.has(start + i - 1));  // segment i >= 1 is link i - 1
      scene.add(m); return m;
    });
  });
  // the visuals (URDF <visual>): a group per body, posed each frame
  function bytes(b64) { const s = atob(b64), a = new Uint8Array(s.length);
                        for (let i = 0; i < s.length; ++i) a[i] = s.charCodeAt(i); return a; }
  const meshCache = D.meshes.map(() => null);
  function meshObject(k, material) {
    const M = D.meshes[k];
    if (M.format === 'stl') return new T.Mesh(new T.STLLoader().parse(bytes(M.data).buffer), material);
    const text = new TextDecoder().decode(bytes(M.data));
    if (M.format === 'obj') return new T.OBJLoader().parse(text);
    const dae = new T.ColladaLoader().parse(text, '').scene;
    dae.rotation.set(0, 0, 0);  // the file's own axes, as URDF tools draw it (the loader turns Z_UP to Y_UP)
    return dae;
  }
  const groups = D.drawn_bodies.length ? (D.frames[0].bodies || []).map(() => null) : [];
  D.visuals.forEach(v => {
    const c = v.color ? new T.Color(v.color[0], v.color[1], v.color[2]) : new T.Color(0xb8bcc4);
    const material = new T.MeshStandardMaterial({color: c, transparent: !!v.color && v.color[3] < 1,
                                                 opacity: v.color ? v.color[3] : 1});
    let obj;
    if (v.geometry === 'box') obj = new T.Mesh(new T.BoxGeometry(v.size[0], v.size[1], v.size[2]), material);
    else if (v.geometry === 'sphere') obj = new T.Mesh(new T.SphereGeometry(v.size[0], 24, 16), material);
    else if (v.geometry === 'cylinder') {  // three's cylinders are along y, URDF's along z
      obj = new T.Group();
      const m = new T.Mesh(new T.CylinderGeometry(v.size[0], v.size[0], v.size[1], 24), material);
      m.rotation.x = Math.PI / 2; obj.add(m);
    } else {
      if (meshCache[v.mesh] === null) meshCache[v.mesh] = meshObject(v.mesh, material);
      obj = new T.Group(); obj.add(meshCache[v.mesh].clone());
      obj.scale.set(v.size[0], v.size[1], v.size[2]);
    }
    const holder = new T.Group(); holder.add(obj);
    holder.position.set(v.pose[0], v.pose[1], v.pose[2]);
    holder.quaternion.set(v.pose[3], v.pose[4], v.pose[5], v.pose[6]);
    if (!groups[v.body]) { groups[v.body] = new T.Group(); scene.add(groups[v.body]); }
    groups[v.body].add(holder);
  });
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
    groups.forEach((g, b) => { if (g) pose(g, F.bodies[b]); });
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
                   basePosition: () => base.position.toArray(), targetPosition: () => target.position.toArray(),
                   visuals: () => groups.filter(g => g).reduce((n, g) => n + g.children.length, 0),
                   bodyPosition: (b) => groups[b] ? groups[b].position.toArray() : null};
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
