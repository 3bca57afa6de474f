"""Robot descriptions: any planar space robot of arms of revolute links, some gripping the target.

A description is the ``[robot]`` table of a config file (or a file of its own), read by
:meth:`Robot.from_toml`; :meth:`Robot.paper` is the paper's robot. The schema::

    [robot]
    base = { mass = 200.0, inertia = 50.0 }        # kg, kg m^2 (central)
    target = { mass = 50.0, inertia = 20.0 }

    [[robot.arms]]
    name = "left"
    mount = { d = 1.062, psi = 2.791 }             # first joint at d (cos psi, sin psi) in the base frame
    grip = { x = -0.5, y = 0.0, alpha = 0.0 }      # weld: tip at (x, y) in the target frame, last link at
                                                   # angle alpha to the target's x-axis; no grip = free arm
    links = [                                      # proximal to distal, revolute, relative angles
      { length = 2.0, mass = 10.0, inertia = 5.0, com = 0.5 },   # com: fraction of length from the joint
      ...
    ]
    rest = [2.0, -1.0, -1.0]                       # optional: joint angles of a free arm at capture [rad]

Coordinates ``q = [x0, y0, th0, then each arm's joint angles in file order]`` (the first
angle of an arm from the base x-axis, the others relative). The *structure* (arms,
links, which grip: :class:`capture_ctrl_core.structure.Structure`) decides the
generated code; every number is a runtime input.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from capture_ctrl_core.structure import PAPER, ArmStructure, Structure

from ._plugins import registered
from .errors import ConfigError
from .io import read_toml, toml_value
from .limits import check_limits
from .params import Params
from .values import check_table, check_value

__all__ = ["Arm", "Grip", "Link", "PlanarRobot", "Robot", "MAX_ARMS", "MAX_LINKS"]

MAX_ARMS, MAX_LINKS = 4, 8


@dataclass(frozen=True)
class Link:
    """A straight link: length [m], mass [kg], central inertia [kg m^2], mass centre at
    ``com`` x length from its joint.

    Examples
    --------
    >>> from capture_ctrl import Link
    >>> Link(2.0, 10.0, 5.0).com
    0.5
    """

    length: float
    mass: float
    inertia: float
    com: float = 0.5
    limits: tuple[tuple[str, float], ...] = ()  # its joint's, sorted (kind, value) (capture_ctrl.limits)

    def __post_init__(self) -> None:
        for f, rule in (("length", "positive"), ("mass", "positive"), ("inertia", "nonnegative"), ("com", "finite")):
            object.__setattr__(self, f, check_value(f, getattr(self, f), _UNITS[f], rule, "link."))
        if not 0.0 <= self.com <= 1.0:
            raise ConfigError(f"link.com must be in [0, 1] (a fraction of the length), got {self.com}")


_UNITS = {"length": "m", "mass": "kg", "inertia": "kg m^2", "com": "-", "d": "m", "psi": "rad", "x": "m", "y": "m",
          "alpha": "rad"}  # fmt: skip


@dataclass(frozen=True)
class Grip:
    """A weld on the target: tip at ``(x, y)`` of the target frame [m], last link at angle
    ``alpha`` to the target's x-axis [rad] (stored in (-pi, pi]).

    Examples
    --------
    >>> import math
    >>> from capture_ctrl import Grip
    >>> round(Grip(0.5, 0.0, 3 * math.pi).alpha, 12) == round(math.pi, 12)
    True
    """

    x: float
    y: float
    alpha: float

    def __post_init__(self) -> None:
        for f, rule in (("x", "finite"), ("y", "finite"), ("alpha", "angle")):
            object.__setattr__(self, f, check_value(f, getattr(self, f), _UNITS[f], rule, "grip."))


@dataclass(frozen=True)
class Arm:
    """An arm: a name, its mount on the base, its links (proximal first), its grip or
    None for a free arm, and optionally its joint angles at capture (``rest``).

    Examples
    --------
    >>> from capture_ctrl import Arm, Grip, Link
    >>> arm = Arm("left", 1.0, 2.8, (Link(2.0, 10.0, 5.0), Link(2.0, 10.0, 5.0)), Grip(-0.5, 0.0, 0.0))
    >>> len(arm.links), arm.grip is not None
    (2, True)
    """

    name: str
    d: float
    psi: float
    links: tuple[Link, ...]
    grip: Grip | None = None
    rest: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or not self.name.replace("_", "").replace("-", "").isalnum():
            raise ConfigError(f"arm name must be a word (letters, digits, _ or -), got {self.name!r}")
        object.__setattr__(self, "d", check_value("d", self.d, "m", "nonnegative", f"arm {self.name}: mount."))
        object.__setattr__(self, "psi", check_value("psi", self.psi, "rad", "angle", f"arm {self.name}: mount."))
        if not 1 <= len(self.links) <= MAX_LINKS:
            raise ConfigError(f"arm {self.name} has {len(self.links)} links; 1 to {MAX_LINKS} are supported")
        if self.rest is not None:
            if len(self.rest) != len(self.links):
                raise ConfigError(
                    f"arm {self.name}: rest must give {len(self.links)} joint angles, got {len(self.rest)}"
                )
            object.__setattr__(self, "rest", tuple(check_value(f"rest[{i}]", v, "rad", "finite", f"arm {self.name}: ")
                                                   for i, v in enumerate(self.rest)))  # fmt: skip


class Robot:
    """A space robot and its target: the one description type of both dimensions.

    ``dimension`` is carried by the base joint: 2 for a planar base (:class:`PlanarRobot`,
    the schema of the module docstring), 3 for a free-flyer (:class:`capture_ctrl.robot3d.
    SpatialRobot`, docs/robots.md). Read one with :meth:`from_toml`, :meth:`from_mapping` or
    :meth:`from_urdf`; the kind follows the description. Every robot has a
    :attr:`structure` (what selects the generated library), ``nq`` and ``nv``,
    :attr:`joint_names`, its numbers (:meth:`values`, :meth:`vector`) and its table
    (:meth:`as_dict`, :meth:`toml`).

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> robot = cc.Robot.paper()
    >>> robot.dimension, robot.structure.slug, robot.nq, robot.joint_names[:2]
    (2, '3g-3g', 9, ['left_1', 'left_2'])
    >>> cc.Robot.from_mapping(robot.as_dict()) == robot
    True
    """

    dimension: ClassVar[int]
    base_mass: float
    target_mass: float
    arms: tuple

    #: The kinds by dimension, filled as each kind's class is made (``__init_subclass__``);
    #: ``capture_ctrl`` imports both, so a description never needs to name its class.
    kinds: ClassVar[dict[int, type[Robot]]] = {}
    #: Readers of other formats by name (``"urdf"``: :func:`capture_ctrl.urdf.from_urdf`,
    #: which registers itself).
    readers: ClassVar[dict[str, Callable[..., Robot]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        Robot.kinds[cls.dimension] = cls

    def __new__(cls, *args: Any, **kwargs: Any):
        if cls is Robot:  # ``Robot(base_mass, ...)`` as in 0.5: the planar kind's fields
            return PlanarRobot(*args, **kwargs)
        return super().__new__(cls)

    @property
    def structure(self) -> Structure:
        """The structure (arms, links, grips) that decides the generated code."""
        raise NotImplementedError

    @property
    def nq(self) -> int:
        """Length of ``q``."""
        return self.structure.nq

    @property
    def nv(self) -> int:
        """Length of the rates ``v``."""
        return self.structure.nv

    @property
    def joint_names(self) -> list[str]:
        """The joints' names in ``q`` order."""
        raise NotImplementedError

    def joint_limits(self) -> dict[str, dict[str, float]]:
        """``{joint: {kind: value}}`` of the joints that have limits (``lower``, ``upper``
        [rad], ``velocity`` [rad/s], ``effort`` [N m]); none by default."""
        return {}

    def values(self) -> dict[str, float]:
        """Every number by its name in :meth:`Structure.param_names`."""
        raise NotImplementedError

    def vector(self, names=None) -> np.ndarray:
        """The parameter vector ``p`` in the order ``names`` (default: the structure's).

        Parameters
        ----------
        names : sequence of str, optional
            Parameter names.
        """
        v = self.values()
        return np.array([v[k] for k in (names or self.structure.param_names())], dtype=float)

    def as_dict(self) -> dict:
        """The ``[robot]`` table (parsed TOML) of this robot."""
        raise NotImplementedError

    @property
    def grip_point(self) -> np.ndarray:
        """The primary (first) grip's point in the target frame [m] (2 or 3 entries)."""
        raise NotImplementedError

    def summary(self) -> str:
        """A few lines on this robot (``capture-ctrl robot show``): its structure, bodies,
        arms and joints with their limits, and the source's joints held fixed."""
        st = self.structure
        lines = [f"{st.slug}: dimension {self.dimension}, nq {self.nq}, nv {self.nv}, "
                 f"{st.n_constraints} weld equations, {st.n_f} degrees of freedom after the capture",
                 f"base {self.base_mass:g} kg, target {self.target_mass:g} kg"]  # fmt: skip
        limits, names, at = self.joint_limits(), self.joint_names, 0
        for arm in self.arms:
            joints = names[at : at + len(arm.links)]
            at += len(arm.links)
            lines.append(f"arm {arm.name}: {len(joints)} joints, {'grips the target' if arm.grip else 'free'}")
            for j, link in zip(joints, arm.links):
                lim = ", ".join(f"{k} {v:g}" for k, v in limits.get(j, {}).items()) or "no limits"
                lines.append(f"  {j:24s} {link.mass:9.4g} kg   {lim}")
        locked = getattr(self, "locked", ())
        if locked:
            lines.append("locked (held fixed, merged): " + ", ".join(f"{n} = {v:g}" for n, v in locked))
        return "\n".join(lines)

    def with_target_at(self, mass: float, com, inertia) -> Robot:
        """This robot with another target: its mass, central inertia, and mass centre at
        ``com`` of the current target frame, which becomes the new frame's origin (the
        grips move by ``-com``; the axes stay).

        Parameters
        ----------
        mass : float
            [kg].
        com : (2,) or (3,) array
            [m], target frame.
        inertia : float or (6,) array
            [kg m^2]: planar ``I_l``; spatial ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``, target axes.
        """
        raise NotImplementedError

    def toml(self) -> str:
        """The ``[robot]`` table as TOML text."""
        raise NotImplementedError

    # --- the paper's robot ---------------------------------------------------------------
    @classmethod
    def paper(cls) -> PlanarRobot:
        """The robot of the paper's section IV with the grip of model.md."""
        return cls.from_params(Params.paper())

    @classmethod
    def from_params(cls, P: Params) -> PlanarRobot:
        """The two-arm robot of the flat parameters (``m0``, ``l1``, ... of model.md).

        Parameters
        ----------
        P : Params
        """

        def arm(name, i0, psi, x, alpha):
            links = tuple(Link(getattr(P, f"l{i}"), getattr(P, f"m{i}"), getattr(P, f"I{i}"), 0.5)
                          for i in range(i0, i0 + 3))  # fmt: skip
            return Arm(name, P.d0, psi, links, Grip(x, 0.0, alpha))

        return PlanarRobot(P.m0, P.I0, P.m_l, P.I_l, (arm("left", 1, P.psi1, -P.d_L, P.alpha_L),
                                                       arm("right", 4, P.psi2, P.d_R, P.alpha_R)))  # fmt: skip

    @classmethod
    def of(cls, robot: Robot | Params | None) -> Robot:
        """``robot`` as a Robot: itself, the robot of the paper's flat parameters, or the
        paper's robot (None). Every entry point that takes either calls this.

        Parameters
        ----------
        robot : Robot, Params or None
        """
        if robot is None:
            return cls.paper()
        if isinstance(robot, Robot):
            return robot
        return cls.from_params(robot)

    # --- TOML and URDF -------------------------------------------------------------------
    @classmethod
    def from_mapping(cls, data: Any, where: str = "robot") -> Robot:
        """A robot from the parsed ``[robot]`` table: planar, or with ``dimension = 3`` spatial
        (docs/robots.md).

        Parameters
        ----------
        data : mapping
            The table.
        where : str
            For messages.

        Raises
        ------
        ConfigError
            An unknown or missing key, a bad value, or a structure that is not supported.
        """
        dim = data.get("dimension", 2) if isinstance(data, Mapping) else 2
        if dim not in (2, 3) or isinstance(dim, bool):
            raise ConfigError(f"{where}.dimension must be 2 (planar) or 3 (spatial), got {dim!r}")
        return registered(Robot.kinds, dim).from_mapping(data, where)

    @classmethod
    def from_urdf(cls, path: str | Path, base_link: str, hands: dict[str, str], target: dict | None = None,
                  grips: dict[str, dict] | None = None, lock: dict[str, float] | None = None,
                  bus: dict | None = None) -> Robot:  # fmt: skip
        """A spatial robot from a URDF file (:func:`capture_ctrl.urdf.from_urdf`).

        Parameters
        ----------
        path : path
            The URDF file.
        base_link : str
            The free-flying base's link.
        hands : dict of str to str
            Arm name -> hand link.
        target : dict, optional
            ``{"mass", "inertia"}`` of the target.
        grips : dict of str to dict, optional
            Arm name -> ``{"xyz", "rpy"}``: the hand frame in the target frame, welded.
        lock : dict of str to float, optional
            Joint name -> the value it is fixed at (joints on no arm's path are locked at 0
            anyway: fingers, sensors).
        bus : dict, optional
            ``{"mass", "inertia"}`` of a body added to the base link (a lone arm's bus).

        Returns
        -------
        Robot
            Of dimension 3.
        """
        return registered(Robot.readers, "urdf")(path, base_link, hands, target, grips, lock, bus)

    @classmethod
    def from_toml(cls, path: str | Path) -> Robot:
        """The robot of the ``[robot]`` table of a TOML file (a config or a description).

        Parameters
        ----------
        path : path

        Raises
        ------
        ConfigError


        Examples
        --------
        >>> import capture_ctrl as cc
        >>> from capture_ctrl.examples import example_path
        >>> robot = cc.Robot.from_toml(example_path("spatial-dual"))
        >>> robot.dimension, robot.structure.slug, robot.nv
        (3, 's6g-6g', 18)
        """
        data = read_toml(path)
        if "robot" not in data:
            raise ConfigError(f"{path}: no [robot] table")
        if not {"arms", "base", "target"} & set(data["robot"]):
            params = Params.from_mapping(data, str(path))  # the flat keys of the paper's robot
            return cls.from_params(params)
        return cls.from_mapping(data["robot"], f"{path}: robot")


@dataclass(frozen=True)
class PlanarRobot(Robot):
    """A planar space robot and its target (see the module docstring for the TOML schema).

    Parameters
    ----------
    base_mass, base_inertia : float
        Base mass [kg] and central inertia [kg m^2].
    target_mass, target_inertia : float
        Target mass [kg] and central inertia [kg m^2].
    arms : tuple of Arm
        In file order; at least one grips.
    """

    base_mass: float
    base_inertia: float
    target_mass: float
    target_inertia: float
    arms: tuple[Arm, ...] = field(default_factory=tuple)

    dimension = 2  # a planar base: x0, y0, th0

    def __post_init__(self) -> None:
        for f, unit in (("base_mass", "kg"), ("base_inertia", "kg m^2"), ("target_mass", "kg"),
                        ("target_inertia", "kg m^2")):  # fmt: skip
            label = f.replace("_", ".", 1)
            object.__setattr__(self, f, check_value(label, getattr(self, f), unit, "positive", "robot."))
        object.__setattr__(self, "arms", tuple(self.arms))
        if not 1 <= len(self.arms) <= MAX_ARMS:
            raise ConfigError(f"robot has {len(self.arms)} arms; 1 to {MAX_ARMS} are supported")
        names = [a.name for a in self.arms]
        if len(set(names)) != len(names):
            raise ConfigError(f"robot arm names must differ, got {names}")
        if not any(a.grip for a in self.arms):
            raise ConfigError("no arm of the robot grips the target (give at least one arm a grip = {x, y, alpha})")
        grips = [(a.grip.x, a.grip.y) for a in self.arms if a.grip]
        if len(set(grips)) != len(grips):
            raise ConfigError(f"two arms grip the target at the same point {grips}; grip points must differ")
        st = self.structure
        if st.n_constraints > st.weld_joints:
            raise ConfigError(str(st.over_constrained_error()))

    # --- structure and parameter vector ------------------------------------------------
    @property
    def structure(self) -> Structure:
        """The structure (arms, links, grips) that decides the generated code."""
        return Structure(tuple(ArmStructure(len(a.links), a.grip is not None) for a in self.arms))

    @property
    def n(self) -> int:
        """Number of robot coordinates."""
        return self.structure.n

    def values(self) -> dict[str, float]:
        """Every number by its name in :meth:`Structure.param_names`."""
        out = {"base.mass": self.base_mass, "base.inertia": self.base_inertia, "target.mass": self.target_mass,
               "target.inertia": self.target_inertia}  # fmt: skip
        for k, arm in enumerate(self.arms):
            out[f"arm{k}.mount.d"], out[f"arm{k}.mount.psi"] = arm.d, arm.psi
            if arm.grip:
                out.update({f"arm{k}.grip.x": arm.grip.x, f"arm{k}.grip.y": arm.grip.y,
                            f"arm{k}.grip.alpha": arm.grip.alpha})  # fmt: skip
            for j, link in enumerate(arm.links):
                for f in ("length", "mass", "inertia", "com"):
                    out[f"arm{k}.link{j}.{f}"] = getattr(link, f)
        return out

    @classmethod
    def from_mapping(cls, data: Any, where: str = "robot") -> PlanarRobot:
        """A planar robot from its parsed ``[robot]`` description (module docstring).

        Parameters
        ----------
        data : mapping
            The table (``dimension = 2`` may stand in it).
        where : str
            For messages.
        """
        if isinstance(data, Mapping):
            data = {k: v for k, v in data.items() if k != "dimension"}
        return _planar_from_mapping(data, where)

    def q_labels(self) -> list[str]:
        """Names of the coordinates: ``x0, y0, th0`` and ``th1, th2, ...`` over the joints."""
        return ["x0", "y0", "th0"] + [f"th{i}" for i in range(1, self.n - 2)]

    @property
    def joint_names(self) -> list[str]:
        """The joints in ``q`` order after the base's ``x0, y0, th0``: ``<arm>_<i>``."""
        return [f"{a.name}_{i + 1}" for a in self.arms for i in range(len(a.links))]

    def joint_limits(self) -> dict[str, dict[str, float]]:
        """``{joint: {kind: value}}`` of the joints that have limits (:data:`capture_ctrl.limits.LIMIT_UNITS`)."""
        links = [k for a in self.arms for k in a.links]
        return {n: dict(k.limits) for n, k in zip(self.joint_names, links) if k.limits}

    def to_params(self) -> Params | None:
        """The flat parameters of this robot if it is the paper's kind (two gripping
        three-link arms on one mount radius, mass centres at the midpoints, grips on the
        target's x-axis, left of centre then right, named left and right), else None."""
        if self.structure != PAPER or [a.name for a in self.arms] != ["left", "right"]:
            return None
        L, R = self.arms
        if L.grip is None or R.grip is None:
            return None
        if (L.d != R.d or L.grip.y != 0 or R.grip.y != 0 or L.grip.x > 0 or R.grip.x < 0
                or any(k.com != 0.5 for k in L.links + R.links) or L.rest or R.rest):  # fmt: skip
            return None
        v = {"m0": self.base_mass, "I0": self.base_inertia, "m_l": self.target_mass, "I_l": self.target_inertia,
             "d0": L.d, "psi1": L.psi, "psi2": R.psi, "d_L": -L.grip.x, "d_R": R.grip.x, "alpha_L": L.grip.alpha,
             "alpha_R": R.grip.alpha}  # fmt: skip
        for i, link in enumerate(L.links + R.links, start=1):
            v[f"l{i}"], v[f"m{i}"], v[f"I{i}"] = link.length, link.mass, link.inertia
        if v["d_L"] + v["d_R"] <= 0:
            return None
        return Params(**v)

    def as_dict(self) -> dict:
        """The description as nested JSON data (the schema of the module docstring)."""
        arms = []
        for a in self.arms:
            links = [{"length": k.length, "mass": k.mass, "inertia": k.inertia, "com": k.com,
                      **({"limits": dict(k.limits)} if k.limits else {})} for k in a.links]  # fmt: skip
            d: dict[str, Any] = {"name": a.name, "mount": {"d": a.d, "psi": a.psi}, "links": links}
            if a.grip:
                d["grip"] = {"x": a.grip.x, "y": a.grip.y, "alpha": a.grip.alpha}
            if a.rest is not None:
                d["rest"] = list(a.rest)
            arms.append(d)
        return {"base": {"mass": self.base_mass, "inertia": self.base_inertia},
                "target": {"mass": self.target_mass, "inertia": self.target_inertia}, "arms": arms}  # fmt: skip

    def toml(self) -> str:
        """The ``[robot]`` table as TOML text (inline tables, one ``[[robot.arms]]`` per arm)."""

        def inline(d: dict) -> str:
            return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in d.items()) + " }"

        lines = ["[robot]", f"base = {inline({'mass': self.base_mass, 'inertia': self.base_inertia})}  # kg, kg m^2",
                 f"target = {inline({'mass': self.target_mass, 'inertia': self.target_inertia})}", ""]  # fmt: skip
        for arm in self.arms:
            lines += [
                "[[robot.arms]]",
                f"name = {toml_value(arm.name)}",
                f"mount = {inline({'d': arm.d, 'psi': arm.psi})}",
            ]
            if arm.grip:
                lines.append(f"grip = {inline({'x': arm.grip.x, 'y': arm.grip.y, 'alpha': arm.grip.alpha})}")
            lines.append("links = [")
            for link in arm.links:
                vals = {"length": link.length, "mass": link.mass, "inertia": link.inertia, "com": link.com,
                        **({"limits": dict(link.limits)} if link.limits else {})}  # fmt: skip
                lines.append(f"  {inline(vals)},")
            lines.append("]")
            if arm.rest is not None:
                lines.append(f"rest = {toml_value(list(arm.rest))}")
            lines.append("")
        return "\n".join(lines)

    # --- variations ------------------------------------------------------------------------
    @property
    def grip_point(self) -> np.ndarray:
        """The primary (first) grip's tip ``(x, y)`` in the target frame [m]."""
        g = next(a.grip for a in self.arms if a.grip)
        return np.array([g.x, g.y])

    def with_target_at(self, mass: float, com, inertia) -> PlanarRobot:
        """This robot with the target's mass, inertia and mass centre at ``com`` (:meth:`Robot.with_target_at`).

        Parameters
        ----------
        mass : float
        com : (2,) array
        inertia : float or (1,) array
        """
        cx, cy = (float(x) for x in com)
        arms = tuple(a if a.grip is None else dataclasses.replace(a, grip=Grip(a.grip.x - cx, a.grip.y - cy,
                     a.grip.alpha)) for a in self.arms)  # fmt: skip
        return PlanarRobot(self.base_mass, self.base_inertia, float(mass), float(np.ravel(inertia)[0]), arms)

    def with_target(self, mass: float | None = None, inertia: float | None = None, grip_scale=None) -> PlanarRobot:
        """This robot with another target: mass, inertia, and grip points scaled per arm.

        Parameters
        ----------
        mass, inertia : float, optional
            The target's mass [kg] and inertia [kg m^2] (default: unchanged).
        grip_scale : dict of str to float, optional
            Arm name -> factor on its grip point ``(x, y)``.

        Raises
        ------
        ConfigError
            A name that is not a gripping arm of this robot.
        """
        grips = {a.name: k for k, a in enumerate(self.arms) if a.grip is not None}
        arms = list(self.arms)
        for name, f in (grip_scale or {}).items():
            if name not in grips:
                raise ConfigError(f"grip scale of arm {name!r}: not a gripping arm (gripping: {', '.join(grips)})")
            a = arms[grips[name]]
            g = a.grip
            assert g is not None  # a gripping arm
            arms[grips[name]] = Arm(a.name, a.d, a.psi, a.links, Grip(g.x * f, g.y * f, g.alpha), a.rest)
        return PlanarRobot(self.base_mass, self.base_inertia, self.target_mass if mass is None else mass,
                     self.target_inertia if inertia is None else inertia, tuple(arms))  # fmt: skip


def _planar_from_mapping(data: Any, where: str) -> PlanarRobot:
    """The planar robot of a parsed ``[robot]`` description (module docstring)."""
    if isinstance(data, dict) and not data.get("arms"):
        raise ConfigError(f"{where}: a robot description needs 1 to {MAX_ARMS} arms ([[robot.arms]] tables), "
                          "got none")  # fmt: skip
    t = check_table(data, where, {"base": True, "target": True, "arms": True})
    base = check_table(t["base"], f"{where}.base", {"mass": True, "inertia": True})
    target = check_table(t["target"], f"{where}.target", {"mass": True, "inertia": True})
    arms_data = t["arms"]
    if not isinstance(arms_data, list) or not arms_data:
        raise ConfigError(f"{where}.arms must be a list of [[robot.arms]] tables, got {arms_data!r}")
    arms = []
    for k, a in enumerate(arms_data):
        w = f"{where}.arms[{k}]"
        a = check_table(a, w, {"name": True, "mount": True, "grip": False, "links": True, "rest": False})
        mount = check_table(a["mount"], f"{w}.mount", {"d": True, "psi": True})
        grip = None
        if "grip" in a:
            g = check_table(a["grip"], f"{w}.grip", {"x": True, "y": True, "alpha": True})
            grip = Grip(g["x"], g["y"], g["alpha"])
        links = a["links"]
        if not isinstance(links, list):
            raise ConfigError(f"{w}.links must be a list of {{length, mass, inertia, com}} tables")
        links = tuple(_link(x, f"{w}.links[{j}]") for j, x in enumerate(links))
        rest = a.get("rest")
        if rest is not None and not isinstance(rest, list):
            raise ConfigError(f"{w}.rest must be a list of joint angles [rad], got {rest!r}")
        arms.append(Arm(a["name"], mount["d"], mount["psi"], links, grip, None if rest is None else tuple(rest)))
    return PlanarRobot(base["mass"], base["inertia"], target["mass"], target["inertia"], tuple(arms))


def _link(data, where: str) -> Link:
    """A link of a description; its errors name the arm and the link (``robot.arms[0].links[2].mass``)."""
    t = dict(check_table(data, where, {"length": True, "mass": True, "inertia": True, "com": False, "limits": False}))
    if "limits" in t:
        t["limits"] = check_limits(t["limits"], f"{where}.limits")
    try:
        return Link(**t)
    except ConfigError as exc:
        raise ConfigError(str(exc).replace("link.", f"{where}.", 1)) from None
