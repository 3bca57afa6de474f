"""URDF import of a spatial robot (``cc.Robot.from_urdf``, ``capture-ctrl robot import``).

The file is read with yourdfpy (no meshes). The arms are the chains of movable joints from
``base_link`` to each hand link; every fixed joint is merged into its parent: masses, mass
centres and inertias combined exactly, the frames of later joints composed through it.
The base frame is then the merged base's mass centre with the base link's axes (the
convention of the schema); a link's ``<inertial>`` rotation is turned into its joint
frame. Revolute and continuous joints only (a continuous joint is one unbounded angle);
prismatic, floating and planar joints, mimic joints, a movable joint on no arm, and a
joint shared by two arms are refused, naming the joint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError
from .robot3d import Pose, SpatialArm, SpatialLink, SpatialRobot

__all__ = ["from_urdf"]

_MOVABLE = ("revolute", "continuous")


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy of a rotation (``R = Rz(y) Ry(p) Rx(r)``)."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(R[2, 0]) < 1 - 1e-12:
        return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))
    return 0.0, pitch, float(np.arctan2(-R[0, 1], R[1, 1]))  # gimbal lock: the roll folded into the yaw


def _pose(T: np.ndarray) -> Pose:
    return Pose(tuple(float(x) for x in T[:3, 3]), _rpy(T[:3, :3]))


class _Body:
    """Mass, mass centre and inertia (about the mass centre) accumulated in one frame."""

    def __init__(self) -> None:
        self.m, self.mc, self.parts = 0.0, np.zeros(3), []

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
              grips: dict[str, dict] | None = None) -> SpatialRobot:  # fmt: skip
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

    Raises
    ------
    ConfigError
        The file cannot be read, a link or joint named does not exist, or a joint is not
        supported (naming it).
    """
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False,
                                  load_collision_meshes=False)  # fmt: skip
    except Exception as exc:  # the library raises several types for a bad file
        raise ConfigError(f"{path} is not a readable URDF file: {exc}") from None
    robot = urdf.robot
    links = {link.name: link for link in robot.links}
    parent_joint: dict[str, Any] = {}
    for j in robot.joints:
        if j.child in parent_joint:
            raise ConfigError(f"{path}: link {j.child!r} has two parent joints ({parent_joint[j.child].name}, "
                              f"{j.name}): a closed loop, which URDF import does not support")  # fmt: skip
        parent_joint[j.child] = j
        if j.mimic is not None:
            raise ConfigError(f"{path}: joint {j.name!r} is a mimic joint, which is not supported")
        if j.type not in (*_MOVABLE, "fixed"):
            raise ConfigError(f"{path}: joint {j.name!r} is {j.type}; only revolute, continuous and fixed joints are "
                              "supported")  # fmt: skip
    for name in [base_link, *hands.values()]:
        if name not in links:
            raise ConfigError(f"{path}: no link {name!r} (links: {', '.join(list(links)[:8])}...)")
    if base_link in parent_joint:
        raise ConfigError(f"{path}: base link {base_link!r} has a parent joint ({parent_joint[base_link].name}); the "
                          "base must be the root of the tree")  # fmt: skip

    # each link's body (the nearest ancestor through fixed joints) and its frame in that body's
    def body_of(link: str) -> tuple[str, np.ndarray]:
        T = np.eye(4)
        while link in parent_joint and parent_joint[link].type == "fixed":
            j = parent_joint[link]
            T = (j.origin if j.origin is not None else np.eye(4)) @ T
            link = j.parent
        return link, T

    bodies: dict[str, _Body] = {}
    for name, link in links.items():
        body, T = body_of(name)
        b = bodies.setdefault(body, _Body())
        if link.inertial is not None and link.inertial.mass:
            T_in = T @ (link.inertial.origin if link.inertial.origin is not None else np.eye(4))
            R = T_in[:3, :3]
            b.add(float(link.inertial.mass), T_in[:3, 3], R @ np.asarray(link.inertial.inertia) @ R.T)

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
    for j in robot.joints:
        if j.type in _MOVABLE and j.name not in owner:
            raise ConfigError(f"{path}: joint {j.name!r} is on no arm's chain (hands: {', '.join(hands.values())}); "
                              "every movable joint must lead to a hand")  # fmt: skip

    base = bodies[base_link]
    if not base.m > 0:
        raise ConfigError(f"{path}: the base {base_link!r} (with what is fixed to it) has no mass")
    to_com = np.eye(4)
    to_com[:3, 3] = -base.com  # the base frame at the merged base's mass centre, the base link's axes
    grips = grips if grips is not None else {next(iter(hands)): {}}
    arms = []
    for arm, chain in arms_joints.items():
        out = []
        for i, j in enumerate(chain):
            parent_body, T_parent = body_of(j.parent)
            T = T_parent @ (j.origin if j.origin is not None else np.eye(4))
            if i == 0:
                T = to_com @ T
            b = bodies.get(j.child) or _Body()  # a massless link is valid (URDF links without <inertial>)
            axis = tuple(float(x) for x in (j.axis if j.axis is not None else (1.0, 0.0, 0.0)))
            out.append(SpatialLink(_pose(T), axis, b.m, tuple(float(x) for x in b.com), _six(b.inertia()), j.name))
        _, T_hand = body_of(hands[arm])
        grip = grips.get(arm)
        arms.append(SpatialArm(arm, tuple(out), _pose(T_hand), Pose.from_mapping(grip, f"grips.{arm}")
                               if grip is not None else None))  # fmt: skip
    t = target or {"mass": 1.0, "inertia": [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]}
    return SpatialRobot.from_mapping({"dimension": 3, "base": {"mass": base.m, "inertia": list(_six(base.inertia()))},
                                      "target": t, "arms": [_arm_table(a) for a in arms]}, f"{path}")  # fmt: skip


def _arm_table(a: SpatialArm) -> dict:
    d = {"name": a.name, "hand": a.hand.as_dict(), "links": [k.as_dict() for k in a.links]}
    if a.grip is not None:
        d["grip"] = a.grip.as_dict()
    return d
