"""Layouts of packed vectors shared by the generated code and the runtime (no heavy imports).

The parameter vector ``p`` is ordered by :meth:`Structure.param_names`; the generated
library reports the order it was built with (``cc_describe()``) and the runtime requires
it to be its own.
"""

from __future__ import annotations

__all__ = ["N_TASK", "law_settings_fields", "law_settings_layout"]

#: Outputs of the planar task X = [base pose; target pose] (eq. 28).
N_TASK = 6


def law_settings_fields(n_joints: int, redundant: bool = False, n_task: int = N_TASK,
                        spatial: bool = False) -> list[tuple[str, int, str]]:  # fmt: skip
    """The fields of the generated ``control_law``'s ``settings`` vector, in order:
    ``(name, size, meaning)``; matrices column-major.

    Parameters
    ----------
    n_joints : int
        Joints of the robot (the length of eq. 47's E).
    redundant : bool
        Whether the chain has more degrees of freedom than the task (adds the null-space
        gains ``K_null = [K_null_p, K_null_v]``).
    n_task : int
        Outputs of the task X.
    spatial : bool
        The law of a spatial robot (adds ``frozen``: pd's gains frozen at the capture pose).
    """
    n_y = 2 * n_task  # Y = [e; e_dot] (eq. 36)
    out = [
        ("K_p", n_task, "diagonal of K_p (eq. 34) [1/s^2]"),
        ("K_v", n_task, "diagonal of K_v (eq. 34) [1/s]"),
        ("scale", 1, "nominal model factor: M_X_hat = scale M_X"),
        ("use_mu", 1, "1: the H-infinity term mu of eq. 38"),
        ("mu_gain", n_task * n_y, "Gamma^-1 B^T P of eq. 38, column-major"),
        ("BtP", n_task * n_y, "B^T P of eq. 40, column-major"),
        ("E", n_joints, "diagonal of eq. 47's weight E"),
    ]
    if redundant:
        out.append(("K_null", 2, "null-space stiffness [1/s^2] and damping [1/s]"))
    if spatial:
        out.append(("frozen", 1, "1: pd's law, M_X_frozen (K_p e + K_v e_dot) for the model term"))
    return out


def law_settings_layout(
    n_joints: int, redundant: bool = False, n_task: int = N_TASK, spatial: bool = False
) -> tuple[dict[str, tuple[int, int]], int]:
    """The ``settings`` vector of the generated ``control_law``: name -> (offset, size),
    and its length (the fields of :func:`law_settings_fields`, packed in order).

    Parameters
    ----------
    n_joints : int
        Joints of the robot (the length of eq. 47's E).
    redundant : bool
        Whether the chain has more degrees of freedom than the task.
    n_task : int
        Outputs of the task X.
    spatial : bool
        The law of a spatial robot.
    """
    layout, end = {}, 0
    for name, size, _ in law_settings_fields(n_joints, redundant, n_task, spatial):
        layout[name] = (end, size)
        end += size
    return layout, end
