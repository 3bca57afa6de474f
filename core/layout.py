"""Layouts of packed vectors shared by the generated code and the runtime (no heavy imports).

The parameter vector ``p`` is ordered by :meth:`Structure.param_names`; the generated
library reports the order it was built with (``cc_describe()``) and the runtime requires
it to be its own.
"""

from __future__ import annotations

__all__ = ["law_settings_layout"]


def law_settings_layout(n_joints: int, redundant: bool = False) -> tuple[dict[str, tuple[int, int]], int]:
    """The ``settings`` vector of the generated ``control_law``: name -> (offset, size),
    matrices column-major, and its length.

    Parameters
    ----------
    n_joints : int
        Joints of the robot (the length of eq. 47's E).
    redundant : bool
        Whether the chain has more than 6 degrees of freedom (adds the null-space gains
        ``K_null = [K_null_p, K_null_v]``).
    """
    layout = {"K_p": (0, 6), "K_v": (6, 6), "scale": (12, 1), "use_mu": (13, 1), "mu_gain": (14, 72),
              "BtP": (86, 72), "E": (158, n_joints)}  # fmt: skip
    end = 158 + n_joints
    if redundant:
        layout["K_null"] = (end, 2)
        end += 2
    return layout, end
