"""URDF import of a spatial robot (``cc.Robot.from_urdf``, ``capture-ctrl robot import``).

The file must be well-formed XML (refused with its line and column otherwise) and is then
read with yourdfpy (meshes are not read; the 3D view reads their files). It must be one tree
(one root, no cycle, unique joint names), and every ``<inertial>`` a mass >= 0 with a
positive semi-definite tensor, checked per link before any merging; a zero mass keeps its
tensor, as in Pinocchio. The arms are the chains of movable joints from ``base_link`` to
each hand link; every fixed joint is merged into its parent: masses, mass centres and
inertias combined exactly, the frames of later joints composed through it (each link visited
once). The base frame is then the merged base's mass centre with the base link's axes (the
convention of the schema); a link's ``<inertial>`` rotation is turned into its joint frame.
An arm's joints are revolute or continuous (a continuous joint is one unbounded angle).
Every joint on no arm's path (fingers, sensors: of any type, mimic joints too) is locked at
0 or at its ``lock`` value and merged like a fixed one, as Pinocchio's ``buildReducedModel``
does; a joint on a path of another type, and a joint shared by two arms, are refused unless
locked, naming the joint. Each link's ``<visual>`` elements (boxes, cylinders, spheres,
meshes) are kept on the body it is merged into, in that body's frame, for the 3D view: a
mesh's ``package://PKG/...`` is found in a folder ``PKG`` above the file or on
``$ROS_PACKAGE_PATH``, and a mesh that is not found (or of a format the view cannot read) is
left out with a warning naming it.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .limits import check_limits
from .robot import Robot
from .robot3d import MESH_FORMATS, Pose, SpatialArm, SpatialLink, SpatialRobot, rpy_matrix

log = logging.getLogger(__name__)

__all__ = ["from_urdf", "mesh_file"]

_MOVABLE = ("revolute", "continuous")


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy of a rotation (``R = Rz(y) Ry(p) Rx(r)``), with no gimbal-lock cut-off.

    The pitch and roll are read from the last row; the yaw from what is left of ``R`` once
    they are taken off, a rotation about z to rounding, so that ``rpy_matrix`` of the angles
    gives back ``R`` to rounding at any pitch, at and near +-pi/2 too (where the roll and
    yaw alone are ill-conditioned but their effect on ``R`` is not).
    """
    pitch = math.atan2(-R[2, 0], math.hypot(R[2, 1], R[2, 2]))
    roll = math.atan2(R[2, 1], R[2, 2])  # any roll at exact lock: the yaw below makes up for it
    Z = R @ (rpy_matrix((roll, pitch, 0.0)).T)  # Rz(yaw)
    return roll, pitch, math.atan2(Z[1, 0] - Z[0, 1], Z[0, 0] + Z[1, 1])


def _pose(T: np.ndarray) -> Pose:
    return Pose(tuple(float(x) for x in T[:3, 3]), _rpy(T[:3, :3]))


class _Body:
    """Mass, mass centre and inertia (about the mass centre) accumulated in one frame."""

    def __init__(self) -> None:
        self.m, self.mc = 0.0, np.zeros(3)
        self.parts: list[tuple[float, np.ndarray, np.ndarray]] = []

    def add(self, m: float, c: np.ndarray, I_c: np.ndarray) -> None:
        self.m += m
        self.mc += m * c
        self.parts.append((m, c, I_c))

    @property
    def com(self) -> np.ndarray:
        return self.mc / self.m if self.m > 0 else np.zeros(3)

    def inertia(self) -> np.ndarray:
        """About the combined mass centre (parallel-axis theorem)."""
        c, out = self.com, np.zeros((3, 3))
        for m, ci, I_c in self.parts:
            d = ci - c
            out += I_c + m * (d @ d * np.eye(3) - np.outer(d, d))
        return out


def _six(T: np.ndarray) -> tuple[float, ...]:
    """``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` of a tensor."""
    return (float(T[0, 0]), float(T[1, 1]), float(T[2, 2]), float(T[0, 1]), float(T[0, 2]), float(T[1, 2]))


def from_urdf(path: str | Path, base_link: str, hands: dict[str, str], target: dict[str, Any] | None = None,
              grips: dict[str, dict] | None = None, lock: dict[str, float] | None = None,
              bus: dict[str, Any] | None = None) -> SpatialRobot:  # fmt: skip
    """The spatial robot of a URDF file (module docstring).

    Parameters
    ----------
    path : path
        The URDF file.
    base_link : str
        The link of the free-flying base.
    hands : dict of str to str
        Arm name -> its hand link (the chain from the base to it is the arm).
    target : dict, optional
        ``{"mass": ..., "inertia": [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]}`` (the target is not in
        the URDF); default 1 kg, unit inertia.
    grips : dict of str to dict, optional
        Arm name -> ``{"xyz": ..., "rpy": ...}``, the hand frame in the target frame when
        welded; an arm without one is free. Default: the first arm grips the target at its
        hand frame (identity grip), which is enough for the robot's own M and bias.
    lock : dict of str to float, optional
        Joint name -> the value it is fixed at [rad or m]. Joints on no arm's path are
        locked anyway (at 0 unless given); a joint on a path that is not revolute or
        continuous must be.
    bus : dict, optional
        ``{"mass": ..., "inertia": [Ixx, Iyy, Izz, Ixy, Ixz, Iyz]}``: a body added to the base
        link, its mass centre at the link's origin, inertia in its axes (a lone arm's
        description has no bus).

    Raises
    ------
    ConfigError
        The file cannot be read, a link or joint named does not exist, or a joint is not
        supported (naming it).
    """
    robot = _read(path)
    links = {link.name: link for link in robot.links}
    joints = _drop_empty_parents(path, list(robot.joints), links, base_link)
    parent_joint = _tree(path, joints, links)
    for name in [base_link, *hands.values()]:
        if name not in links:
            raise ConfigError(f"{path}: no link {name!r} (links: {', '.join(list(links)[:8])}...)")
    if base_link in parent_joint:
        raise ConfigError(f"{path}: base link {base_link!r} has a parent joint ({parent_joint[base_link].name}); the "
                          "base must be the root of the tree")  # fmt: skip
    for name, link in links.items():
        _check_inertial(path, name, link.inertial)
    locked = _lock_off_path(path, parent_joint, base_link, hands, lock or {})
    frames = _fixed_frames(links, parent_joint)  # link -> the body it is merged into, its frame there
    bodies: dict[str, _Body] = {}
    for name, link in links.items():
        body, T = frames[name]
        b = bodies.setdefault(body, _Body())
        if link.inertial is not None:  # a zero mass keeps its rotational inertia (as Pinocchio)
            T_in = T @ _origin(link.inertial)
            R = T_in[:3, :3]
            b.add(float(link.inertial.mass or 0.0), T_in[:3, 3], R @ _tensor(link.inertial) @ R.T)
    moving = sorted(j.child for j in parent_joint.values() if j.type in _MOVABLE
                    and _massless_body(bodies.get(j.child)))  # fmt: skip
    if moving:  # URDF allows it, Pinocchio takes it so: said, not refused
        log.warning("%s: the bodies of links %s have no mass and no inertia (no <inertial>): massless, as in "
                    "Pinocchio", path, ", ".join(map(repr, moving)))  # fmt: skip

    # the arms: movable joints from the base to each hand
    arms_joints: dict[str, list] = {}
    owner: dict[str, str] = {}
    for arm, hand in hands.items():
        chain, link = [], hand
        while link != base_link:
            if link not in parent_joint:
                raise ConfigError(f"{path}: hand link {hand!r} of arm {arm!r} is not below base link {base_link!r}")
            j = parent_joint[link]
            if j.type in _MOVABLE:
                if j.name in owner:
                    raise ConfigError(f"{path}: joint {j.name!r} is on the chains of arms {owner[j.name]!r} and "
                                      f"{arm!r}; arms that share joints are not supported")  # fmt: skip
                owner[j.name] = arm
                chain.append(j)
            link = j.parent
        if not chain:
            raise ConfigError(f"{path}: arm {arm!r} has no revolute joint between {base_link!r} and {hand!r}")
        arms_joints[arm] = chain[::-1]

    base = bodies[base_link]
    if bus is not None:
        from .robot3d import _inertia
        from .values import check_table, check_value

        given = check_table(bus, "base", {"mass": True, "inertia": True})
        I_b = list(_inertia(given["inertia"], "base.inertia"))
        T_b = np.array([[I_b[0], I_b[3], I_b[4]], [I_b[3], I_b[1], I_b[5]], [I_b[4], I_b[5], I_b[2]]])
        base.add(check_value("mass", given["mass"], "kg", "positive", "base."), np.zeros(3), T_b)
    if not base.m > 0:
        raise ConfigError(f"{path}: the base {base_link!r} (with what is fixed to it) has no mass: a lone arm needs a "
                          "bus: give --base-mass KG and --base-inertia IXX,IYY,IZZ[,IXY,IXZ,IYZ] (or [base] mass, "
                          "inertia in the --with file; bus={...} in Python)")  # fmt: skip
    to_com = np.eye(4)
    to_com[:3, 3] = -base.com  # the base frame at the merged base's mass centre, the base link's axes
    visuals = _body_visuals(path, links, frames)
    grips = grips if grips is not None else {next(iter(hands)): {}}
    arms = []
    for arm, chain in arms_joints.items():
        out = []
        for i, j in enumerate(chain):
            parent_body, T_parent = frames[j.parent]
            T = T_parent @ _origin(j)
            if i == 0:
                T = to_com @ T
            b = bodies.get(j.child) or _Body()  # a massless link is valid (URDF links without <inertial>)
            axis = tuple(float(x) for x in (j.axis if j.axis is not None else (1.0, 0.0, 0.0)))
            shapes = tuple(_visual(v, np.eye(4)) for v in visuals.get(j.child, ()))
            out.append(SpatialLink(_pose(T), axis, b.m, tuple(float(x) for x in b.com), _six(b.inertia()), j.name,
                                   _limits(path, j), shapes))  # fmt: skip
        _, T_hand = frames[hands[arm]]
        grip = grips.get(arm)
        arms.append(SpatialArm(arm, tuple(out), _pose(T_hand), Pose.from_mapping(grip, f"grips.{arm}")
                               if grip is not None else None))  # fmt: skip
    t = target or {"mass": 1.0, "inertia": [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]}
    base_table = {"mass": base.m, "inertia": list(_six(base.inertia()))}
    if visuals.get(base_link):
        base_table["visuals"] = [_visual(v, to_com).as_dict() for v in visuals[base_link]]
    return SpatialRobot.from_mapping({"dimension": 3, "base": base_table, "target": t,
                                      "arms": [_arm_table(a) for a in arms], "locked": dict(locked)},
                                     f"{path}")  # fmt: skip


@dataclass(frozen=True)
class _Shape:
    """A ``<visual>`` in its body's frame ``T``: geometry, size, mesh file, colour."""

    geometry: str
    size: tuple[float, ...]
    T: np.ndarray
    mesh: str = ""
    color: tuple[float, ...] = ()


def _visual(shape: _Shape, T_body: np.ndarray):
    from .robot3d import Visual

    return Visual(shape.geometry, shape.size, _pose(T_body @ shape.T), shape.mesh, shape.color)


def _body_visuals(path, links: dict, frames: dict) -> dict[str, list[_Shape]]:
    """Body -> the ``<visual>`` elements of the links merged into it, in its frame (module docstring)."""
    out: dict[str, list[_Shape]] = {}
    for name, link in links.items():
        body, T = frames[name]
        for v in link.visuals or ():
            g = v.geometry
            color = tuple(float(c) for c in v.material.color.rgba) if v.material is not None and \
                v.material.color is not None else ()  # fmt: skip
            T_v = T @ _origin(v)
            if g is None:
                continue
            if g.box is not None:
                out.setdefault(body, []).append(_Shape("box", tuple(float(x) for x in g.box.size), T_v, "", color))
            elif g.cylinder is not None:
                out.setdefault(body, []).append(_Shape("cylinder", (float(g.cylinder.radius), float(g.cylinder.length)),
                                                       T_v, "", color))  # fmt: skip
            elif g.sphere is not None:
                out.setdefault(body, []).append(_Shape("sphere", (float(g.sphere.radius),), T_v, "", color))
            elif g.mesh is not None:
                found = mesh_file(path, g.mesh.filename)
                if found is None:
                    log.warning("%s: link %r: mesh %r not found (looked beside the file, in a folder of its package "
                                "above it and on $ROS_PACKAGE_PATH); the view draws the body without it", path, name,
                                g.mesh.filename)  # fmt: skip
                elif not found.lower().endswith(MESH_FORMATS):
                    log.warning("%s: link %r: mesh %s is not %s; the view draws the body without it", path, name,
                                found, "/".join(MESH_FORMATS))  # fmt: skip
                else:
                    scale = g.mesh.scale if g.mesh.scale is not None else (1.0, 1.0, 1.0)
                    scale = tuple(float(x) for x in np.broadcast_to(np.asarray(scale, dtype=float), (3,)))
                    out.setdefault(body, []).append(_Shape("mesh", scale, T_v, found, color))
    return out


def mesh_file(path: str | Path, name: str) -> str | None:
    """The mesh file a URDF names (``package://PKG/REST``, ``file://``, absolute or relative
    to the URDF file), as an absolute path, or None when there is no such file.

    Parameters
    ----------
    path : path
        The URDF file.
    name : str
        A ``<mesh filename>``.
    """
    import os

    urdf = Path(path).resolve()
    candidates: list[Path] = []
    if name.startswith("package://"):
        pkg, _, rest = name[len("package://") :].partition("/")
        above = [d / rest for d in urdf.parents if d.name == pkg] + [d / pkg / rest for d in urdf.parents]
        roots = [Path(r) for r in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if r]
        candidates = above + [r / pkg / rest for r in roots]
    else:
        local = Path(name[len("file://") :] if name.startswith("file://") else name)
        candidates = [local if local.is_absolute() else urdf.parent / local]
    return next((str(c.resolve()) for c in candidates if c.is_file()), None)


def _origin(element) -> np.ndarray:
    """The ``<origin>`` of a joint or an inertial (identity when absent)."""
    return element.origin if element.origin is not None else np.eye(4)


def _tensor(inertial) -> np.ndarray:
    return np.asarray(inertial.inertia if inertial.inertia is not None else np.zeros((3, 3)), dtype=float)


def _read(path: str | Path):
    """The robot of a URDF file: well-formed XML first (with its line and column when not),
    then yourdfpy, whose own fallback to a recovering parser would silently drop what follows
    a broken tag."""
    import yourdfpy
    from lxml import etree

    try:
        etree.parse(str(path), etree.XMLParser(resolve_entities=False, no_network=True))
    except etree.XMLSyntaxError as exc:
        line, col = exc.position
        why = re.sub(r", line \d+, column \d+$", "", str(exc.msg))
        raise ConfigError(f"{path}: not well-formed XML at line {line}, column {col}: {why}") from None
    except OSError as exc:
        raise ConfigError(f"{path} is not a readable URDF file: {exc}") from None
    quiet = logging.getLogger("yourdfpy")
    level, quiet.level = quiet.level, logging.CRITICAL  # its ERROR lines would stand beside our one-line error
    try:
        return yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  load_collision_meshes=False).robot  # fmt: skip
    except Exception as exc:  # the library raises several types for a bad file
        raise ConfigError(f"{path} is not a readable URDF file: {exc}") from None
    finally:
        quiet.level = level


def _limits(path, joint) -> tuple[tuple[str, float], ...]:
    """A joint's ``<limit>`` (a continuous joint has no position limits)."""
    lim = joint.limit
    if lim is None:
        return ()
    kinds = ("velocity", "effort") if joint.type == "continuous" else ("lower", "upper", "velocity", "effort")
    table = {k: float(getattr(lim, k)) for k in kinds if getattr(lim, k, None) is not None}
    if table.get("lower") == table.get("upper") == 0.0 and joint.type == "revolute":
        table.pop("lower"), table.pop("upper")  # URDF's defaults for a limit that names none
    return check_limits({k: v for k, v in table.items() if k in ("lower", "upper") or v > 0},
                        f"{path}: joint {joint.name!r} <limit>")  # fmt: skip


@dataclass(frozen=True)
class _Locked:
    """A joint fixed at a value: a fixed joint whose origin includes the joint's motion."""

    name: str
    parent: str
    child: str
    origin: np.ndarray
    type: str = "fixed"


def _motion(joint, value: float) -> np.ndarray:
    """The transform of ``joint`` at ``value`` (a rotation about its axis, or a translation along it)."""
    from scipy.spatial.transform import Rotation

    axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
    axis = axis / np.linalg.norm(axis)
    T = np.eye(4)
    if joint.type in _MOVABLE:
        T[:3, :3] = Rotation.from_rotvec(axis * value).as_matrix()
    elif joint.type == "prismatic":
        T[:3, 3] = axis * value
    return T


def _lock_off_path(path, parent_joint: dict, base_link: str, hands: dict[str, str],
                   lock: dict[str, float]) -> list[tuple[str, float]]:  # fmt: skip
    """Lock, in ``parent_joint``, every joint the arms do not need, and those of ``lock``.

    A joint on no path from the base to a hand (fingers, sensors, a panel's drive) is fixed
    at ``lock[name]`` (default 0, the reference value of a revolute or prismatic joint; a
    mimic joint at 0 too, unless locked explicitly), its bodies merged exactly. A joint on an
    arm's path must be revolute or continuous (and not a mimic joint) unless it is locked
    explicitly. The locked joints are named in a warning.
    """
    known = {j.name for j in parent_joint.values()}
    unknown = sorted(set(lock) - known)
    if unknown:
        raise ConfigError(f"{path}: --lock names no joint of the file: {', '.join(unknown)}")
    on_path: dict[str, str] = {}
    for arm, hand in hands.items():
        link = hand
        while link != base_link and link in parent_joint:
            on_path.setdefault(parent_joint[link].name, arm)
            link = parent_joint[link].parent
    locked = []
    for child, j in list(parent_joint.items()):
        if j.type == "fixed":
            continue
        movable = j.type in _MOVABLE and j.mimic is None
        if j.name in on_path and j.name not in lock and not movable:
            what = "a mimic joint" if j.mimic is not None else j.type
            raise ConfigError(
                f"{path}: joint {j.name!r} on the path of arm {on_path[j.name]!r} is {what}; only "
                f"revolute and continuous joints move an arm: lock it with --lock {j.name}=VALUE"
            )
        if j.name in lock or j.name not in on_path:
            value = float(lock.get(j.name, 0.0))
            origin = j.origin if j.origin is not None else np.eye(4)
            parent_joint[child] = _Locked(j.name, j.parent, j.child, origin @ _motion(j, value))
            locked.append((j.name, value))
    if locked:
        log.warning("%s: joints locked (on no arm's path, or --lock): %s", path,
                    ", ".join(f"{n}={v:g}" for n, v in locked))  # fmt: skip
    return locked


def _massless_body(b: _Body | None) -> bool:
    return b is None or (b.m == 0.0 and not any(np.any(I_c) for _, _, I_c in b.parts))


def _massless(link) -> bool:
    inertial = link.inertial
    return inertial is None or (not inertial.mass and not np.any(_tensor(inertial)))


def _drop_empty_parents(path, joints: list, links: dict, base_link: str) -> list:
    """The joints without the massless links above the base (a ``world`` link, as UR files
    have), each hung by a fixed joint and holding nothing else; dropped from ``links`` too,
    with a note. Any other parent of the base stays (and is refused by the caller)."""
    children: dict[str, list] = {}
    for j in joints:
        children.setdefault(j.parent, []).append(j)
    link = base_link
    while True:
        above = [j for j in joints if j.child == link]
        if len(above) != 1 or above[0].type != "fixed" or above[0].parent not in links:
            return joints
        j = above[0]
        parent = links[j.parent]
        if not _massless(parent) or len(children.get(j.parent, [])) != 1:
            return joints
        log.warning("%s: link %r above the base %r is massless and holds nothing else: dropped with its joint %r",
                    path, j.parent, base_link, j.name)  # fmt: skip
        joints = [k for k in joints if k is not j]
        del links[j.parent]
        link = j.parent


def _tree(path, joints: list, links: dict) -> dict:
    """``{child link: its joint}`` of a URDF that is one tree of the supported joints:
    unique joint names, one parent per link, no cycle, one root; refused otherwise."""
    parent_joint: dict[str, Any] = {}
    names: set[str] = set()
    for j in joints:
        if j.name in names:
            raise ConfigError(f"{path}: two joints are named {j.name!r}; joint names must be unique")
        names.add(j.name)
        if j.parent == j.child:
            raise ConfigError(f"{path}: joint {j.name!r} connects link {j.child!r} to itself (a cycle)")
        if j.child in parent_joint:
            raise ConfigError(f"{path}: link {j.child!r} has two parent joints ({parent_joint[j.child].name}, "
                              f"{j.name}): a closed loop, which URDF import does not support")  # fmt: skip
        parent_joint[j.child] = j
    rooted: set[str] = set()  # links known to lead to a root
    for name in links:
        walk, link = [], name
        while link in parent_joint and link not in rooted:
            walk.append(link)
            link = parent_joint[link].parent
            if link in walk:
                cycle = walk[walk.index(link) :] + [link]
                raise ConfigError(f"{path}: the joints {' -> '.join(parent_joint[k].name for k in cycle[:-1])} "
                                  f"form a cycle (links {' -> '.join(cycle)}); a URDF robot is a tree")  # fmt: skip
        rooted.update(walk)
    roots = [name for name in links if name not in parent_joint]
    if len(roots) > 1:
        raise ConfigError(
            f"{path}: {len(roots)} links have no parent joint ({', '.join(map(repr, roots[:6]))}): "
            "the file holds more than one tree; a robot is one tree (connect or remove the others)"
        )
    return parent_joint


def _fixed_frames(links: dict, parent_joint: dict) -> dict[str, tuple[str, np.ndarray]]:
    """Each link's body (its nearest ancestor through fixed joints) and its frame in that
    body, each link visited once."""
    frames: dict[str, tuple[str, np.ndarray]] = {}
    for name in links:
        walk, link = [], name
        while link not in frames and link in parent_joint and parent_joint[link].type == "fixed":
            walk.append(link)
            link = parent_joint[link].parent
        body, T = frames.setdefault(link, (link, np.eye(4)))
        for child in reversed(walk):
            T = T @ _origin(parent_joint[child])
            frames[child] = (body, T)
    return frames


def _check_inertial(path, name: str, inertial) -> None:
    """A link's ``<inertial>``: a finite mass >= 0 and a finite, symmetric positive
    semi-definite tensor, refused naming the link before any body is merged."""
    if inertial is None:
        return
    m = float(inertial.mass or 0.0)
    if not (math.isfinite(m) and m >= 0.0):
        raise ConfigError(f"{path}: link {name!r}: <inertial> mass = {m:g} kg; it must be finite and >= 0")
    tensor = _tensor(inertial)
    if not np.all(np.isfinite(tensor)):
        raise ConfigError(f"{path}: link {name!r}: <inertia> has a value that is not finite")
    eig = np.linalg.eigvalsh((tensor + tensor.T) / 2)
    if eig.min() < -1e-12 * max(1.0, float(np.abs(tensor).max())):
        moments = ", ".join(f"{tensor[i, i]:g}" for i in range(3))
        raise ConfigError(
            f"{path}: link {name!r}: <inertia> (ixx, iyy, izz = {moments} kg m^2) has a principal "
            f"moment {eig.min():.4g} < 0; an inertia tensor is positive semi-definite"
        )


Robot.readers["urdf"] = from_urdf


def _arm_table(a: SpatialArm) -> dict:
    d = {"name": a.name, "hand": a.hand.as_dict(), "links": [k.as_dict() for k in a.links]}
    if a.grip is not None:
        d["grip"] = a.grip.as_dict()
    return d
