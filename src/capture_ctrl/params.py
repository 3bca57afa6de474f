"""The paper's flat parameters (section IV, model.md): the 29 keys it prints for its robot.

The runtime's one physical description is :class:`~capture_ctrl.robot.Robot`;
``Params`` is how the paper writes that robot down, read by ``Robot.from_params``
(and written back by ``Robot.to_params``), the only conversions."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ConfigError, suggest
from .io import read_toml, write_toml_tables
from .values import check_value

__all__ = ["Params", "PARAM_FIELDS", "ParamField"]


@dataclass(frozen=True)
class ParamField:
    """Metadata of one physical parameter: TOML table, unit, rule, meaning and source."""

    name: str
    table: str
    unit: str
    rule: str  # "positive", "nonnegative", "finite" or "angle" (finite, stored in (-pi, pi])
    doc: str
    source: str


def _fields() -> tuple[ParamField, ...]:
    out = [
        ParamField("m0", "robot", "kg", "positive", "base mass", "section IV"),
        ParamField("I0", "robot", "kg m^2", "positive", "base central inertia", "section IV"),
    ]
    for i in range(1, 7):
        side = "left" if i <= 3 else "right"
        out.append(ParamField(f"m{i}", "robot", "kg", "positive", f"mass of link {i} ({side} arm)", "section IV"))
    for i in range(1, 7):
        out.append(
            ParamField(
                f"I{i}",
                "robot",
                "kg m^2",
                "nonnegative",
                f"central inertia of link {i} (0: a point mass)",
                "section IV",
            )
        )
    for i in range(1, 7):
        out.append(ParamField(f"l{i}", "robot", "m", "positive", f"length of link {i}", "section IV"))
    out += [
        ParamField("d0", "robot", "m", "positive", "distance from the base centre O0 to each shoulder", "section IV"),
        ParamField("psi1", "robot", "rad", "angle", "angle from the base x-axis to O0O1 (left shoulder)", "section IV"),
        ParamField(
            "psi2", "robot", "rad", "angle", "angle from the base x-axis to O0O4 (right shoulder)", "section IV"
        ),
        ParamField("m_l", "load", "kg", "positive", "load (target) mass", "section IV"),
        ParamField("I_l", "load", "kg m^2", "positive", "load central inertia", "section IV"),
        ParamField("d_L", "load", "m", "nonnegative", "load centre to the left touch point, along -x_l", "section IV"),
        ParamField("d_R", "load", "m", "nonnegative", "load centre to the right touch point, along +x_l", "section IV"),
        ParamField(
            "alpha_L",
            "capture",
            "rad",
            "angle",
            "weld angle phi3 - th_l of the left hand",
            "model.md (hands along the load's x-axis)",
        ),  # fmt: skip
        ParamField(
            "alpha_R",
            "capture",
            "rad",
            "angle",
            "weld angle phi6 - th_l of the right hand",
            "model.md (hands along the load's x-axis)",
        ),  # fmt: skip
    ]
    return tuple(out)


PARAM_FIELDS: tuple[ParamField, ...] = _fields()
_BY_NAME = {f.name: f for f in PARAM_FIELDS}


@dataclass(frozen=True)
class Params:
    """Physical parameters; SI units, angles in rad. Validated on construction.

    Build with :meth:`paper`, :meth:`from_toml` or :meth:`replace`; the field list with
    units is :data:`PARAM_FIELDS`.

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> p = cc.Params.paper().replace(m_l=80.0)
    >>> p.m_l, p.m0, p.l1
    (80.0, 200.0, 2.0)
    """

    m0: float
    I0: float
    m1: float
    m2: float
    m3: float
    m4: float
    m5: float
    m6: float
    I1: float
    I2: float
    I3: float
    I4: float
    I5: float
    I6: float
    l1: float
    l2: float
    l3: float
    l4: float
    l5: float
    l6: float
    d0: float
    psi1: float
    psi2: float
    m_l: float
    I_l: float
    d_L: float
    d_R: float
    alpha_L: float
    alpha_R: float

    def __post_init__(self) -> None:
        for f in PARAM_FIELDS:
            object.__setattr__(self, f.name, check_value(f.name, getattr(self, f.name), f.unit, f.rule, f"{f.table}."))
        if self.d_L + self.d_R <= 0:
            raise ConfigError(f"load.d_L + load.d_R must be > 0 [m] (distinct touch points), got {self.d_L + self.d_R}")

    @classmethod
    def paper(cls) -> Params:
        """The values of the paper's section IV and the grip of model.md."""
        return cls(
            m0=200.0, I0=50.0,
            m1=10.0, m2=10.0, m3=2.5, m4=10.0, m5=10.0, m6=2.5,
            I1=5.0, I2=5.0, I3=2.0, I4=5.0, I5=5.0, I6=2.0,
            l1=2.0, l2=2.0, l3=0.5, l4=2.0, l5=2.0, l6=0.5,
            d0=1.062, psi1=2.791, psi2=0.349,
            m_l=50.0, I_l=20.0, d_L=0.5, d_R=0.5,
            alpha_L=0.0, alpha_R=math.pi,
        )  # fmt: skip

    def replace(self, **changes: float) -> Params:
        """A copy with some fields changed (validated; unknown names rejected)."""
        for k in changes:
            if k not in _BY_NAME:
                raise ConfigError(f"unknown parameter {k!r}{suggest(k, _BY_NAME)}")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """``{name: value}`` in field order."""
        return dataclasses.asdict(self)

    def vector(self, names: list[str] | tuple[str, ...]) -> np.ndarray:
        """The parameters in the order ``names`` (the generated library's ``p``).

        Parameters
        ----------
        names : sequence of str
            Parameter names.
        """
        return np.array([getattr(self, n) for n in names], dtype=float)

    @classmethod
    def from_mapping(cls, data: Any, where: str = "config") -> Params:
        """Params from parsed TOML: the ``[robot]`` and ``[load]`` tables and ``alpha_L``,
        ``alpha_R`` of ``[capture]`` (other tables and keys are not read).

        Parameters
        ----------
        data : mapping
            Parsed TOML.
        where : str
            The source, for messages.

        Raises
        ------
        ConfigError
            A missing or unknown key of those tables, or a bad value.
        """
        values = {}
        for table in ("robot", "load", "capture"):
            body = data.get(table) if isinstance(data, dict) else None
            if not isinstance(body, dict):
                raise ConfigError(f"{where}: missing table [{table}]")
            names = [f.name for f in PARAM_FIELDS if f.table == table]
            if table != "capture":
                for key in body:
                    if key not in names:
                        raise ConfigError(f"{where}: unknown key {table}.{key}{suggest(key, names)}")
            for n in names:
                if n not in body:
                    raise ConfigError(f"{where}: missing key {table}.{n}")
                values[n] = body[n]
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path) -> Params:
        """Read the physical parameters from a configuration TOML file (see :meth:`from_mapping`).

        Parameters
        ----------
        path : path
            A configuration TOML file.
        """
        return cls.from_mapping(read_toml(path), str(path))

    def to_toml(self, path: str | Path) -> None:
        """Write the parameters as ``[robot]``, ``[load]`` and ``[capture]`` tables.

        Parameters
        ----------
        path : path
            The file; its folder must exist.
        """
        tables: dict[str, dict[str, float]] = {}
        for f in PARAM_FIELDS:
            tables.setdefault(f.table, {})[f.name] = getattr(self, f.name)
        write_toml_tables(path, tables, comment=lambda t, k: f"[{_BY_NAME[k].unit}] {_BY_NAME[k].doc}")
