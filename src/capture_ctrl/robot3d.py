"""Spatial robot descriptions (``[robot] dimension = 3``): the TOML schema of docs/robots.md.

::

    [robot]
    dimension = 3
    base   = { mass = 500.0, inertia = [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] }   # about the mass centre, body axes
    target = { mass = 100.0, inertia = [...] }

    [[robot.arms]]
    name = "left"
    grip = { xyz = [...], rpy = [...] }   # the hand frame in the target frame when welded (omit: free arm)
    hand = { xyz = [...], rpy = [...] }   # the hand frame in the last link's joint frame
    links = [ { origin = { xyz = [...], rpy = [...] }, axis = [0, 0, 1], mass = 10.0,
                com = [0.5, 0, 0], inertia = [...] }, ... ]

Joint frame of link i = (frame of link i-1, the base frame for i = 1) * T(origin_i) *
Rot(axis_i, q_i) (URDF's joint convention, rpy = Rz(yaw) Ry(pitch) Rx(roll)); a link's
``com`` and ``inertia`` are in its joint frame. Units SI, angles rad.

What a body looks like (the 3D view only; a URDF's ``<visual>`` elements, which ``robot
import`` keeps) is an optional list ``visuals`` of the base's table and of a link's::

    visuals = [ { geometry = "mesh", mesh = "/abs/path/shoulder.dae", size = [1, 1, 1],   # size: the scale
                  origin = { xyz = [...], rpy = [...] }, color = [0.7, 0.7, 0.7, 1.0] },
                { geometry = "box", size = [0.2, 0.1, 0.1] } ]   # cylinder: [radius, length]; sphere: [radius]
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from capture_ctrl_core.structure import ArmStructure, Structure

from .errors import ConfigError
from .formats import netcdf_safe
from .limits import check_limits
from .robot import Robot
from .values import check_table, check_value

__all__ = ["Pose", "SpatialArm", "SpatialLink", "SpatialRobot", "Visual"]


def _vector(value: Any, n: int, label: str, unit: str, rule: str = "finite") -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ConfigError(f"{label} must be a list of {n} numbers [{unit}], got {value!r}")
    return tuple(check_value(f"[{i}]", x, unit, rule, label) for i, x in enumerate(value))


def _inertia(value: Any, label: str) -> tuple[float, ...]:
    """``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``: a symmetric tensor, positive semidefinite (a
    point mass has zeros) and satisfying the triangle inequality of principal moments."""
    v = _vector(value, 6, label, "kg m^2")
    tensor = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    ev = np.linalg.eigvalsh(tensor)
    scale = max(abs(ev).max(), 1e-300)
    if ev.min() < -1e-12 * scale or 2 * ev.max() > ev.sum() + 1e-9 * scale:
        raise ConfigError(f"{label} = {list(v)} is not the inertia tensor of a body: its principal moments "
                          f"{', '.join(f'{e:.4g}' for e in ev)} must be >= 0 and each at most the sum of the "
                          "other two")  # fmt: skip
    return v


@dataclass(frozen=True)
class Pose:
    """A frame: position ``xyz`` [m] and URDF ``rpy`` [rad]."""

    xyz: tuple[float, ...] = (0.0, 0.0, 0.0)  # 3 entries
    rpy: tuple[float, ...] = (0.0, 0.0, 0.0)  # 3 entries

    @classmethod
    def from_mapping(cls, data: Any, where: str) -> Pose:
        """A pose from ``{xyz = [...], rpy = [...]}`` (each optional, zeros by default).

        Parameters
        ----------
        data : mapping
        where : str
            For messages.
        """
        t = check_table(data, where, {"xyz": False, "rpy": False})
        return cls(_vector(t.get("xyz", [0.0] * 3), 3, f"{where}.xyz", "m"),
                   _vector(t.get("rpy", [0.0] * 3), 3, f"{where}.rpy", "rad"))  # fmt: skip

    def as_dict(self) -> dict:
        """``{"xyz": [...], "rpy": [...]}``."""
        return {"xyz": list(self.xyz), "rpy": list(self.rpy)}

    def matrix(self) -> np.ndarray:
        """The homogeneous transform (4, 4)."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = rpy_matrix(self.rpy), self.xyz
        return T


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """The unit quaternion ``(x, y, z, w)`` of a rotation matrix (Shepperd), ``w >= 0``.

    Parameters
    ----------
    R : (3, 3) array
    """
    t = np.trace(R)
    k = int(np.argmax([t, R[0, 0], R[1, 1], R[2, 2]]))
    if k == 0:
        w = 0.5 * math.sqrt(1 + t)
        x, y, z = (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)
    else:
        i, j, m = [(0, 1, 2), (1, 2, 0), (2, 0, 1)][k - 1]
        s = 2 * math.sqrt(1 + R[i, i] - R[j, j] - R[m, m])
        v = np.zeros(3)
        v[i] = s / 4
        v[j] = (R[j, i] + R[i, j]) / s
        v[m] = (R[m, i] + R[i, m]) / s
        w = (R[m, j] - R[j, m]) / s
        x, y, z = v
    out = np.array([x, y, z, w])
    return out if w >= 0 else -out


def quat_matrix(qt) -> np.ndarray:
    """The rotation matrix of a unit quaternion ``(x, y, z, w)``.

    Parameters
    ----------
    qt : (4,) array
    """
    x, y, z, w = qt
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])  # fmt: skip


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's ``Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    Rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    Ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    Rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


#: A visual's geometries and the length of each one's ``size``.
GEOMETRIES = {"box": 3, "cylinder": 2, "sphere": 1, "mesh": 3}
#: The mesh formats the 3D view reads (three.js's loaders), by suffix.
MESH_FORMATS = (".stl", ".dae", ".obj")


@dataclass(frozen=True)
class Visual:
    """What a body looks like, in its frame (a URDF ``<visual>``; the 3D view only).

    ``size`` is a box's sides, a cylinder's radius and length (along its z), a sphere's
    radius or a mesh's scale; ``mesh`` the mesh file (STL, COLLADA or OBJ), ``color`` RGBA
    in [0, 1] (empty: the view's colour)."""

    geometry: str
    size: tuple[float, ...]
    origin: Pose = Pose()
    mesh: str = ""
    color: tuple[float, ...] = ()

    @classmethod
    def from_mapping(cls, data: Any, where: str) -> Visual:
        """A visual from its table (module docstring).

        Parameters
        ----------
        data : mapping
        where : str
            For messages.
        """
        t = check_table(data, where, {"geometry": True, "size": False, "origin": False, "mesh": False, "color": False})
        kind = t["geometry"]
        if kind not in GEOMETRIES:
            raise ConfigError(f"{where}.geometry = {kind!r} must be one of {', '.join(GEOMETRIES)}")
        n = GEOMETRIES[kind]
        size = _vector(t.get("size", [1.0] * n if kind == "mesh" else None), n, f"{where}.size", "m or -", "positive")
        mesh = t.get("mesh", "")
        if kind == "mesh" and not (isinstance(mesh, str) and mesh.lower().endswith(MESH_FORMATS)):
            raise ConfigError(f"{where}.mesh = {mesh!r} must be a mesh file ({', '.join(MESH_FORMATS)})")
        color = t.get("color", [])
        if color:
            color = _vector(color, 4, f"{where}.color", "-", "finite")
            if not all(0.0 <= c <= 1.0 for c in color):
                raise ConfigError(f"{where}.color = {list(color)}: RGBA entries are in [0, 1]")
        return cls(kind, size, Pose.from_mapping(t.get("origin", {}), f"{where}.origin"), mesh, tuple(color))

    def as_dict(self) -> dict:
        """The visual's table."""
        out: dict[str, Any] = {"geometry": self.geometry, "size": list(self.size), "origin": self.origin.as_dict()}
        if self.mesh:
            out["mesh"] = self.mesh
        if self.color:
            out["color"] = list(self.color)
        return out


def _visuals(data: Any, where: str) -> tuple[Visual, ...]:
    if not isinstance(data, list):
        raise ConfigError(f"{where} must be a list of visual tables ({{geometry = ..., size = [...]}})")
    return tuple(Visual.from_mapping(v, f"{where}[{i}]") for i, v in enumerate(data))


def axis_rotation(axis, angle: float) -> np.ndarray:
    """The rotation by ``angle`` about the unit vector of ``axis`` (Rodrigues).

    Parameters
    ----------
    axis : (3,) array
    angle : float
        [rad]
    """
    u = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


@dataclass(frozen=True)
class SpatialLink:
    """A revolute joint (``origin`` in the parent's frame, ``axis`` in the joint frame) and
    the rigid link after it (``mass``, ``com`` and ``inertia`` in the joint frame); the
    joint's optional ``limits`` (position [rad], velocity [rad/s], effort [N m]), which a run
    records when crossed (``meta["limits"]``)."""

    origin: Pose
    axis: tuple[float, ...]  # 3 entries
    mass: float
    com: tuple[float, ...]  # 3 entries
    inertia: tuple[float, ...]
    name: str = ""
    limits: tuple[tuple[str, float], ...] = ()
    visuals: tuple[Visual, ...] = ()

    @classmethod
    def from_mapping(cls, data: Any, where: str) -> SpatialLink:
        """A link from its table.

        Parameters
        ----------
        data : mapping
        where : str
            For messages.
        """
        t = check_table(data, where, {"origin": False, "axis": True, "mass": True, "com": False, "inertia": True,
                                 "name": False, "limits": False, "visuals": False})  # fmt: skip
        axis = _vector(t["axis"], 3, f"{where}.axis", "-")
        if not np.linalg.norm(axis) > 1e-9:
            raise ConfigError(f"{where}.axis = {list(axis)} must be a nonzero vector (it is normalised)")
        name = t.get("name", "")
        if not isinstance(name, str):
            raise ConfigError(f"{where}.name must be a string, got {name!r}")
        return cls(Pose.from_mapping(t.get("origin", {}), f"{where}.origin"), axis,
                   check_value("mass", t["mass"], "kg", "nonnegative", f"{where}."),
                   _vector(t.get("com", [0.0] * 3), 3, f"{where}.com", "m"), _inertia(t["inertia"], f"{where}.inertia"),
                   name, check_limits(t.get("limits", {}), f"{where}.limits"),
                   _visuals(t.get("visuals", []), f"{where}.visuals"))  # fmt: skip

    def as_dict(self) -> dict:
        """The link's table."""
        out = {"origin": self.origin.as_dict(), "axis": list(self.axis), "mass": self.mass, "com": list(self.com),
               "inertia": list(self.inertia)}  # fmt: skip
        if self.name:
            out["name"] = self.name
        if self.limits:
            out["limits"] = dict(self.limits)
        if self.visuals:
            out["visuals"] = [v.as_dict() for v in self.visuals]
        return out


@dataclass(frozen=True)
class SpatialArm:
    """An arm: its links (proximal first), its hand frame and, if it grips, the grip."""

    name: str
    links: tuple[SpatialLink, ...]
    hand: Pose = Pose()
    grip: Pose | None = None

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z][\w-]*", self.name):
            raise ConfigError(f"arm name must be a word (letters, digits, _ or -), got {self.name!r}")
        if not 1 <= len(self.links) <= 8:
            raise ConfigError(f"arm {self.name}: 1 to 8 links, got {len(self.links)}")


def _check_joint_names(names: list[str]) -> None:
    """Joint names name the columns of every result file: distinct, also as netCDF names,
    and none of the base's columns of ``q``."""
    base = {f"base_{c}" for c in ("x", "y", "z", "qx", "qy", "qz", "qw")}
    seen: dict[str, str] = {}
    for n in names:
        if netcdf_safe(n) in base:
            raise ConfigError(f"joint name {n!r} is the name of a column of the base's pose ({', '.join(sorted(base))}"
                              "); rename the joint")  # fmt: skip
        if n in seen.values():
            raise ConfigError(f"two joints are named {n!r}; joint names must differ")
        safe = netcdf_safe(n)
        if safe in seen:
            raise ConfigError(f"joint names {seen[safe]!r} and {n!r} are both {safe!r} as netCDF names (each character "
                              "other than A-Z, a-z, 0-9 and _ becomes _); rename one")  # fmt: skip
        seen[safe] = n


@dataclass(frozen=True)
class SpatialRobot(Robot):
    """A spatial floating-base robot: base and target bodies, arms (module docstring); the
    :class:`capture_ctrl.robot.Robot` of dimension 3."""

    base_mass: float
    base_inertia: tuple[float, ...]
    target_mass: float
    target_inertia: tuple[float, ...]
    arms: tuple[SpatialArm, ...]
    #: Joints of the source (a URDF file) held fixed and merged into their bodies: ``(name,
    #: value [rad or m])``. A record of how the description was made; the model has no such joint.
    locked: tuple[tuple[str, float], ...] = ()
    #: What the base looks like, in the base frame (the 3D view only).
    base_visuals: tuple[Visual, ...] = ()

    def __post_init__(self) -> None:
        names = [a.name for a in self.arms]
        if not 1 <= len(self.arms) <= 4:
            raise ConfigError(f"a robot has 1 to 4 arms, got {len(self.arms)}")
        if len(set(names)) != len(names):
            raise ConfigError(f"robot arm names must differ, got {names}")
        if not any(a.grip for a in self.arms):
            raise ConfigError("no arm grips the target: give at least one arm a grip = {xyz, rpy}")
        _check_joint_names(self.joint_names)
        st = self.structure
        if st.n_constraints > st.weld_joints:
            raise ConfigError(str(st.over_constrained_error()))

    dimension = 3

    @property
    def structure(self) -> Structure:
        """What selects the library: the arms' link counts and grips, in 3D."""
        return Structure(tuple(ArmStructure(len(a.links), a.grip is not None) for a in self.arms), 3)

    @property
    def joint_names(self) -> list[str]:
        """Joint names in q order: the link's ``name`` (a URDF joint's) or ``<arm>_<i>``."""
        return [k.name or f"{a.name}_{i + 1}" for a in self.arms for i, k in enumerate(a.links)]

    def joint_limits(self) -> dict[str, dict[str, float]]:
        """``{joint: {kind: value}}`` of the joints that have limits (:data:`capture_ctrl.limits.LIMIT_UNITS`)."""
        links = [k for a in self.arms for k in a.links]
        return {n: dict(k.limits) for n, k in zip(self.joint_names, links) if k.limits}

    def values(self) -> dict[str, float]:
        """Every number by its name in :meth:`Structure.param_names`."""
        out: dict[str, float] = {"base.mass": self.base_mass, "target.mass": self.target_mass}

        def put(name: str, values) -> None:
            out.update({f"{name}[{i}]": float(x) for i, x in enumerate(values)})

        put("base.inertia", self.base_inertia)
        put("target.inertia", self.target_inertia)
        for k, arm in enumerate(self.arms):
            if arm.grip:
                put(f"arm{k}.grip.xyz", arm.grip.xyz)
                put(f"arm{k}.grip.rpy", arm.grip.rpy)
            put(f"arm{k}.hand.xyz", arm.hand.xyz)
            put(f"arm{k}.hand.rpy", arm.hand.rpy)
            for j, link in enumerate(arm.links):
                pre = f"arm{k}.link{j}"
                put(f"{pre}.origin.xyz", link.origin.xyz)
                put(f"{pre}.origin.rpy", link.origin.rpy)
                put(f"{pre}.axis", link.axis)
                out[f"{pre}.mass"] = link.mass
                put(f"{pre}.com", link.com)
                put(f"{pre}.inertia", link.inertia)
        return out

    def vector(self, names=None) -> np.ndarray:
        """The parameter vector ``p`` in the order ``names`` (default: the structure's).

        Parameters
        ----------
        names : sequence of str, optional
        """
        v = self.values()
        return np.array([v[k] for k in (names or self.structure.param_names())], dtype=float)

    @classmethod
    def from_mapping(cls, data: Any, where: str = "robot") -> SpatialRobot:
        """A spatial robot from its parsed ``[robot]`` table.

        Parameters
        ----------
        data : mapping
        where : str
            For messages.

        Raises
        ------
        ConfigError
            An unknown or missing key, or a bad value, named with its path.
        """
        t = check_table(data, where, {"dimension": True, "base": True, "target": True, "arms": True, "locked": False})
        bodies = {}
        for body in ("base", "target"):
            b = check_table(
                t[body],
                f"{where}.{body}",
                {"mass": True, "inertia": True, **({"visuals": False} if body == "base" else {})},
            )
            bodies[body] = (check_value("mass", b["mass"], "kg", "positive", f"{where}.{body}."),
                            _inertia(b["inertia"], f"{where}.{body}.inertia"))  # fmt: skip
        if not isinstance(t["arms"], list) or not t["arms"]:
            raise ConfigError(f"{where}.arms must be a non-empty list of [[robot.arms]] tables")
        arms = []
        for i, a in enumerate(t["arms"]):
            at = f"{where}.arms[{i}]"
            a = check_table(a, at, {"name": True, "links": True, "hand": False, "grip": False})
            if not isinstance(a["links"], list):
                raise ConfigError(f"{at}.links must be a list of link tables")
            links = tuple(SpatialLink.from_mapping(k, f"{at}.links[{j}]") for j, k in enumerate(a["links"]))
            grip = Pose.from_mapping(a["grip"], f"{at}.grip") if "grip" in a else None
            arms.append(SpatialArm(a["name"], links, Pose.from_mapping(a.get("hand", {}), f"{at}.hand"), grip))
        locked = t.get("locked", {})
        if not isinstance(locked, dict):
            raise ConfigError(f"{where}.locked must be a table of joint = value (the source's joints held fixed)")
        held = tuple((str(k), check_value(k, v, "rad or m", "finite", f"{where}.locked.")) for k, v in locked.items())
        visuals = _visuals(t["base"].get("visuals", []), f"{where}.base.visuals")
        return cls(*bodies["base"], *bodies["target"], tuple(arms), held, visuals)

    def toml(self) -> str:
        """The ``[robot]`` description as TOML text (a link per line)."""
        from .io import toml_value

        base = toml_value(self._base_table())
        target = toml_value({"mass": self.target_mass, "inertia": list(self.target_inertia)})
        lines = ["[robot]", "dimension = 3",
                 f"base = {base}  # inertia [Ixx, Iyy, Izz, Ixy, Ixz, Iyz] kg m^2 about the mass centre, body axes",
                 f"target = {target}"]  # fmt: skip
        if self.locked:
            lines.append(f"locked = {toml_value(dict(self.locked))}  # the source's joints held fixed [rad, m]")
        lines.append("")
        for a in self.arms:
            lines += ["[[robot.arms]]", f"name = {toml_value(a.name)}"]
            if a.grip:
                lines.append(f"grip = {toml_value(a.grip.as_dict())}  # the hand frame in the target frame, welded")
            lines += [f"hand = {toml_value(a.hand.as_dict())}  # the hand frame in the last joint's frame", "links = ["]
            lines += [f"  {toml_value(k.as_dict())}," for k in a.links]
            lines += ["]", ""]
        return "\n".join(lines)

    @property
    def grip_point(self) -> np.ndarray:
        """The primary (first) grip's hand origin in the target frame [m] (3,)."""
        return np.array(next(a.grip for a in self.arms if a.grip).xyz)

    def with_target_at(self, mass: float, com, inertia) -> SpatialRobot:
        """This robot with the target's mass, inertia and mass centre at ``com`` (:meth:`Robot.with_target_at`).

        Parameters
        ----------
        mass : float
        com : (3,) array
        inertia : (6,) array
        """
        c = np.asarray(com, dtype=float)

        def moved(g: Pose) -> Pose:
            return Pose(tuple((np.array(g.xyz) - c).tolist()), g.rpy)

        arms = tuple(a if a.grip is None else dataclasses.replace(a, grip=moved(a.grip)) for a in self.arms)
        return dataclasses.replace(
            self, target_mass=float(mass), arms=arms, target_inertia=_inertia(list(np.ravel(inertia)), "target.inertia")
        )

    def _base_table(self) -> dict:
        out: dict[str, Any] = {"mass": self.base_mass, "inertia": list(self.base_inertia)}
        if self.base_visuals:
            out["visuals"] = [v.as_dict() for v in self.base_visuals]
        return out

    def body_frames(self, q) -> np.ndarray:
        """The world frames (n + 1, 4, 4) of the base and of every link (joint frames, in
        ``q`` order) at ``q``: the schema's ``T(origin_i) Rot(axis_i, q_i)`` composed in
        Python, for drawing (the generated ``points`` are these frames' origins).

        Parameters
        ----------
        q : (nq,) array
            ``[base position (3), base quaternion (x, y, z, w), joint angles]``.
        """
        q = np.asarray(q, dtype=float)
        base = np.eye(4)
        base[:3, :3], base[:3, 3] = quat_matrix(q[3:7] / np.linalg.norm(q[3:7])), q[:3]
        out, i = [base], 7
        for arm in self.arms:
            T = base
            for link in arm.links:
                J = np.eye(4)
                J[:3, :3] = axis_rotation(link.axis, q[i])
                T = T @ link.origin.matrix() @ J
                out.append(T)
                i += 1
        return np.array(out)

    def as_dict(self) -> dict:
        """The description as nested JSON data (the schema of the module docstring)."""
        arms = []
        for a in self.arms:
            d = {"name": a.name, "hand": a.hand.as_dict(), "links": [k.as_dict() for k in a.links]}
            if a.grip:
                d["grip"] = a.grip.as_dict()
            arms.append(d)
        out = {"dimension": 3, "base": self._base_table(),
               "target": {"mass": self.target_mass, "inertia": list(self.target_inertia)}, "arms": arms}  # fmt: skip
        if self.locked:
            out["locked"] = dict(self.locked)
        return out
