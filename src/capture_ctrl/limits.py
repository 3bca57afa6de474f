"""The joint limits a run crosses (``meta["limits"]``), read off its samples.

A description may give a joint ``lower`` and ``upper`` position limits [rad], a
``velocity`` limit [rad/s] and an ``effort`` limit [N m] (a URDF's ``<limit>``; in TOML a
link's ``limits = {...}``). A run records, for each limit some sample crosses, the joint, the
kind, the limit, the first sample time it is crossed and the worst value; with
``simulation.limits = "stop"`` a spatial run stops at the first sample that crosses one
(``LimitError``). Samples are the recorded ones (``simulation.sample_rate``), so a crossing
shorter than a sample period can go unseen.
"""

from __future__ import annotations

import numpy as np

__all__ = ["crossed"]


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
