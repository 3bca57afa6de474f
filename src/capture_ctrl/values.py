"""Validation of one configured scalar: type, finiteness, rule, unit in the message."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .errors import ConfigError, suggest

__all__ = ["MAX_ANGLE", "check_table", "check_value", "wrap_angle"]


def wrap_angle(a: float) -> float:
    """The representative of angle ``a`` in (-pi, pi] (exact for every finite double).

    Parameters
    ----------
    a : float
        An angle [rad].
    """
    r = math.remainder(a, 2 * math.pi)
    return math.pi if r <= -math.pi else r


#: Largest accepted angle [rad]: a float's spacing there is 1/8 rad, so the direction is lost.
MAX_ANGLE = 1e15


def check_value(name: str, value: Any, unit: str, rule: str, where: str = "") -> float:
    """Validate one scalar: a real number, finite, and satisfying ``rule``.

    Parameters
    ----------
    name, unit, where : str
        For the message: ``where + name`` and the unit.
    value : object
        The value to check.
    rule : str
        ``"positive"``, ``"nonnegative"``, ``"fraction"`` (0 < v < 1), ``"finite"``, or ``"angle"`` (any finite
        angle, returned wrapped to (-pi, pi], so that equivalent angles give one model).

    Returns
    -------
    float

    Raises
    ------
    ConfigError
        Naming the field, the value, the unit and the rule broken.
    """
    label = f"{where}{name}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ConfigError(f"{label} must be a number [{unit}], got {type(value).__name__} {value!r}")
    try:
        v = float(value)
    except OverflowError:
        digits = len(str(value))
        raise ConfigError(f"{label} must be a finite number [{unit}], got an integer of {digits} digits") from None
    if not math.isfinite(v):
        raise ConfigError(f"{label} must be finite [{unit}], got {v}")
    if rule == "positive" and not v > 0:
        raise ConfigError(f"{label} must be > 0 [{unit}], got {v}")
    if rule == "fraction" and not 0 < v < 1:
        raise ConfigError(f"{label} must be > 0 and < 1 [{unit}], got {v}")
    if rule == "nonnegative" and not v >= 0:
        raise ConfigError(f"{label} must be >= 0 [{unit}], got {v}")
    if rule == "angle":
        if abs(v) > MAX_ANGLE:
            raise ConfigError(f"{label} = {v:g} [{unit}] is not a usable angle: above {MAX_ANGLE:g} rad a float keeps "
                              "no digit of its direction (give it in (-pi, pi])")  # fmt: skip
        return wrap_angle(v)
    return v


def check_table(data: Any, where: str, keys: dict[str, bool]) -> dict:
    """``data`` as a table whose keys are those of ``keys`` (value: required).

    Parameters
    ----------
    data : object
        Parsed TOML.
    where : str
        Its path, for messages (``robot.arms[0]``).
    keys : dict of str to bool
        The known keys, each with whether it is required.

    Raises
    ------
    ConfigError
        Not a table, an unknown key (the closest known one suggested) or a missing one.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where} must be a table ({{...}}), got {type(data).__name__} {data!r}")
    for k in data:
        if k not in keys:
            raise ConfigError(f"unknown key {where}.{k}{suggest(k, keys)}; {where} takes {', '.join(keys)}")
    for k, required in keys.items():
        if required and k not in data:
            raise ConfigError(f"missing key {where}.{k}")
    return dict(data)
