"""The joint limits a run crosses (``meta["limits"]``), read off its samples.

A description may give a joint ``lower`` and ``upper`` position limits [rad], a
``velocity`` limit [rad/s] and an ``effort`` limit [N m] (a URDF's ``<limit>``; in TOML a
link's ``limits = {...}``, planar and spatial). A run records, for each limit some sample
crosses, the joint, the kind, the limit, the first sample time it is crossed and the worst
value; with ``simulation.limits = "stop"`` a run stops at the first sample that crosses one
(``LimitError``). Samples are the recorded ones (``simulation.sample_rate``), so a crossing
shorter than a sample period can go unseen. With ``controller.saturate = true`` the
commanded joint torques are clipped to the effort limits before they are held
(:class:`Saturation`; ``meta["saturation"]``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .errors import ConfigError
from .values import check_table, check_value

__all__ = ["LIMIT_UNITS", "Saturation", "check_limits", "crossed", "limit_message"]

#: The limits a joint may have (all optional), with their units.
LIMIT_UNITS = {"lower": "rad", "upper": "rad", "velocity": "rad/s", "effort": "N m"}


def check_limits(data: Any, where: str) -> tuple[tuple[str, float], ...]:
    """A joint's ``limits = {lower, upper, velocity, effort}`` table (each optional; the
    velocity and effort limits > 0, lower <= upper) as sorted ``(kind, value)`` pairs.

    Parameters
    ----------
    data : mapping
    where : str
        For messages.
    """
    t = check_table(data, where, dict.fromkeys(LIMIT_UNITS, False))
    out = {k: check_value(k, t[k], LIMIT_UNITS[k], "positive" if k in ("velocity", "effort") else "finite",
                          f"{where}.") for k in LIMIT_UNITS if k in t}  # fmt: skip
    if "lower" in out and "upper" in out and not out["lower"] <= out["upper"]:
        raise ConfigError(f"{where}: lower = {out['lower']:g} rad must be <= upper = {out['upper']:g} rad")
    return tuple(sorted(out.items()))


def crossed(limits: dict[str, dict[str, float]], joint_names: list[str], t: np.ndarray, q: np.ndarray,
            v: np.ndarray, tau: np.ndarray) -> list[dict]:  # fmt: skip
    """Every limit of ``limits`` that the samples cross.

    Parameters
    ----------
    limits : dict
        ``{joint: {kind: value}}`` (``Robot.joint_limits()``).
    joint_names : list of str
        The joints in column order of ``q``, ``v`` and ``tau`` below.
    t : (N,) array
    q, v, tau : (N, n_joints) arrays
        The joints' angles [rad], rates [rad/s] and torques [N m] at the samples.

    Returns
    -------
    list of dict
        ``{"joint", "kind", "limit", "first_t", "worst"}`` in joint order, then kind order.

    Examples
    --------
    >>> import numpy as np
    >>> t, q = np.array([0.0, 0.1, 0.2]), np.array([[0.0], [0.6], [0.4]])
    >>> crossed({"j1": {"upper": 0.5}}, ["j1"], t, q, 0 * q, 0 * q)
    [{'joint': 'j1', 'kind': 'upper', 'limit': 0.5, 'first_t': 0.1, 'worst': 0.6}]
    """
    out = []
    for j, name in enumerate(joint_names):
        for kind, limit in sorted(limits.get(name, {}).items(), key=lambda kv: ("lower", "upper", "velocity",
                                                                                 "effort").index(kv[0])):  # fmt: skip
            values = {"lower": q, "upper": q, "velocity": np.abs(v), "effort": np.abs(tau)}[kind][:, j]
            over = values < limit if kind == "lower" else values > limit
            if over.any():
                worst = values.min() if kind == "lower" else values.max()
                out.append({"joint": name, "kind": kind, "limit": float(limit), "first_t": float(t[over.argmax()]),
                            "worst": float(worst)})  # fmt: skip
    return out


def limit_message(hit: dict) -> str:
    """The one-line error of ``simulation.limits = "stop"`` for a crossing of :func:`crossed`.

    Parameters
    ----------
    hit : dict
        ``{"joint", "kind", "limit", "first_t", "worst"}``.
    """
    unit = LIMIT_UNITS[hit["kind"]]
    return (
        f"t = {hit['first_t']:.4f} s: joint {hit['joint']} crossed its {hit['kind']} limit {hit['limit']:g} {unit} "
        f'({hit["worst"]:.4g}); simulation.limits = "stop"'
    )


class Saturation:
    """The commanded joint torques clipped to their effort limits (``controller.saturate``),
    and a record of each joint whose command exceeded its limit.

    Parameters
    ----------
    limits : dict
        ``{joint: {kind: value}}`` (``Robot.joint_limits()``).
    joint_names : list of str
        The joints in the order of the last entries of ``tau``.
    nv : int
        Length of ``tau`` (the base's entries first, never clipped).
    """

    def __init__(self, limits: dict[str, dict[str, float]], joint_names: list[str], nv: int):
        self.names = joint_names
        self.bound = np.full(nv, np.inf)
        self.bound[nv - len(joint_names) :] = [limits.get(n, {}).get("effort", np.inf) for n in joint_names]
        self.first_t: dict[int, float] = {}
        self.worst: dict[int, float] = {}

    @property
    def active(self) -> bool:
        """Whether any joint has an effort limit."""
        return bool(np.isfinite(self.bound).any())

    def __call__(self, t: float, tau: np.ndarray) -> np.ndarray:
        """``tau`` clipped to ``[-effort, effort]`` per joint (a new array when it changes).

        Parameters
        ----------
        t : float
            The control period's time [s], for the record.
        tau : (nv,) array
        """
        over = np.abs(tau) > self.bound
        if not over.any():
            return tau
        for i in np.flatnonzero(over):
            self.first_t.setdefault(int(i), float(t))
            self.worst[int(i)] = max(self.worst.get(int(i), 0.0), float(abs(tau[i])))
        return np.clip(tau, -self.bound, self.bound)

    def record(self) -> list[dict]:
        """``{"joint", "limit", "first_t", "worst"}`` (commanded) of each clipped joint, in joint order."""
        off = len(self.bound) - len(self.names)
        return [{"joint": self.names[i - off], "limit": float(self.bound[i]), "first_t": self.first_t[i],
                 "worst": self.worst[i]} for i in sorted(self.first_t)]  # fmt: skip
