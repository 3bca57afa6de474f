"""The plant's integrators: one step ``x -> x_next`` of ``dx/dt = f(x)`` over ``h``, built
from a CasADi function ``f`` of the state (planar ``emit.plant_step`` and spatial
``spatial.build_functions`` both take theirs from here; the weld projection follows).

Another integrator is one entry of :data:`INTEGRATORS`; :data:`INTEGRATOR` names the one the
libraries are built with. This file is a generation source (part of the build key), and each
library names its integrator in its self-description (``manifest["integrator"]``).
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["INTEGRATOR", "INTEGRATORS", "rk4"]


def rk4(f: Callable, x, h):
    """The classical fourth-order Runge-Kutta step (four calls of ``f``).

    Parameters
    ----------
    f : callable
        ``f(x)`` -> ``dx/dt`` (CasADi expressions).
    x : casadi.MX
        The state.
    h : casadi.MX
        The step [s].
    """
    k1 = f(x)
    k2 = f(x + h / 2 * k1)
    k3 = f(x + h / 2 * k2)
    k4 = f(x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


#: The integrators by name: ``step(f, x, h) -> x_next``.
INTEGRATORS: dict[str, Callable] = {"rk4": rk4}
#: The one the libraries are built with (docs/architecture.md).
INTEGRATOR = "rk4"
