"""The plant's integrators, built from a CasADi function ``f`` of the state (planar
``emit.plant_step`` and spatial ``spatial.build_functions`` both take theirs from here, with
their weld projection).

Two kinds:

- a fixed step ``x -> x_next`` over ``h`` (:data:`INTEGRATORS`; :data:`INTEGRATOR`, RK4,
  is the generated ``step``, which runs under sample and hold);
- an embedded pair with error control (:data:`ADAPTIVE`; :data:`ADAPTIVE_INTEGRATOR`,
  Dormand and Prince's 8(5,3), Hairer's DOP853 as SciPy implements it): the generated
  ``free_step(x, tau, p, h, d, tol) -> (x_next, error, F)`` gives the step's end
  (projected), its error norm in the tolerances ``tol = [rtol, atol]`` (accept when <= 1)
  and the coefficients ``F`` of its dense output, which ``dense(x, F, theta)`` evaluates
  at ``t + theta h`` (the interpolant itself: a sample is off the welds by its
  interpolation error, about the tolerance). The runtime's driver (capture_ctrl.loop,
  core/kernels/loop.c) chooses the steps in free phases.

Another integrator is one entry of a table. This file is a generation source (part of the
build key), and each library names its integrators in its self-description
(``manifest["integrator"]``, ``manifest["free_integrator"]``).
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["ADAPTIVE", "ADAPTIVE_INTEGRATOR", "INTEGRATOR", "INTEGRATORS", "dop853", "dop853_dense", "plant_steps",
           "rk4"]  # fmt: skip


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


def _combination(weights, K):
    """``sum_j w_j K_j`` over the nonzero weights (MX)."""
    terms = [float(w) * K[j] for j, w in enumerate(weights) if w != 0.0]
    out = terms[0]
    for t in terms[1:]:
        out = out + t
    return out


def dop853(f: Callable, x, h, tol):
    """One step of DOP853 (12 stages, the 13th at the end for the error, 3 more for the
    dense output; SciPy's coefficients and error norm).

    Parameters
    ----------
    f : callable
        ``f(x)`` -> ``dx/dt``.
    x : casadi.MX
        The state at the step's start.
    h : casadi.MX
        The step [s].
    tol : casadi.MX
        ``[rtol, atol]``.

    Returns
    -------
    y_new, error, F
        The 8th-order end (not projected), the error norm (SciPy's ``_estimate_error_norm``:
        <= 1 accepts), the (n, 7) dense-output coefficients.
    """
    import casadi as ca
    from scipy.integrate._ivp import dop853_coefficients as dc

    n = x.numel()
    K = [f(x)]
    for s in range(1, dc.N_STAGES):
        K.append(f(x + h * _combination(dc.A[s, :s], K)))
    y_new = x + h * _combination(dc.B, K)
    K.append(f(y_new))
    scale = tol[1] + tol[0] * ca.fmax(ca.fabs(x), ca.fabs(y_new))
    e5, e3 = ca.sumsqr(_combination(dc.E5, K) / scale), ca.sumsqr(_combination(dc.E3, K) / scale)
    denom = e5 + 0.01 * e3
    error = ca.if_else(denom == 0, 0, ca.fabs(h) * e5 / ca.sqrt(denom * n))  # NaN stays NaN: rejected
    for s in range(dc.N_STAGES + 1, dc.N_STAGES_EXTENDED):
        K.append(f(x + h * _combination(dc.A[s, :s], K)))
    dy = y_new - x
    F = [dy, h * K[0] - dy, 2 * dy - h * (K[dc.N_STAGES] + K[0])]
    F += [h * _combination(dc.D[i], K) for i in range(dc.D.shape[0])]
    return y_new, error, ca.horzcat(*F)


def dop853_dense(x, F, theta):
    """The dense output of a DOP853 step at ``t + theta h`` (SciPy's ``Dop853DenseOutput``).

    Parameters
    ----------
    x : casadi.SX
        The step's start.
    F : casadi.SX
        (n, 7) coefficients of :func:`dop853`.
    theta : casadi.SX
        In [0, 1].
    """
    import casadi as ca

    y = ca.SX.zeros(x.numel())
    for i, k in enumerate(reversed(range(F.shape[1]))):
        y = (y + F[:, k]) * (theta if i % 2 == 0 else 1 - theta)
    return y + x


#: The fixed-step integrators by name: ``step(f, x, h) -> x_next``.
INTEGRATORS: dict[str, Callable] = {"rk4": rk4}
#: The one the libraries' ``step`` is built with (docs/architecture.md).
INTEGRATOR = "rk4"
#: The embedded pairs by name: ``(step(f, x, h, tol) -> (y, error, F), dense(x, F, theta) -> y)``.
ADAPTIVE: dict[str, tuple[Callable, Callable]] = {"dop853": (dop853, dop853_dense)}
#: The one the libraries' ``free_step`` and ``dense`` are built with.
ADAPTIVE_INTEGRATOR = "dop853"


def plant_steps(prefix: str, f: Callable, project: Callable, inputs: list, names: list[str]) -> list:
    """The plant's ``step`` (RK4 + projection), ``free_step`` and ``dense`` (module
    docstring), from ``f(y)`` and ``project(y)`` of the state ``y = inputs[0]``.

    Parameters
    ----------
    prefix : str
        The symbol prefix.
    f, project : callable
        ``dx/dt`` and the weld projection of a state (MX; the other inputs are closed over).
    inputs : list of casadi.MX
        ``[x, tau, p, h, d]``.
    names : list of str
        Their names.

    Returns
    -------
    list of casadi.Function
    """
    import casadi as ca  # the pipeline imports this module for its names (no CasADi at --version)

    x, h = inputs[0], inputs[3]
    step = ca.Function(prefix + "step", inputs, [project(INTEGRATORS[INTEGRATOR](f, x, h))], names, ["x_next"])
    tol = ca.MX.sym("tol", 2)
    pair, dense = ADAPTIVE[ADAPTIVE_INTEGRATOR]
    y, error, F = pair(f, x, h, tol)
    free = ca.Function(prefix + "free_step", [*inputs, tol], [project(y), error, F], [*names, "tol"],
                       ["x_next", "error", "F"])  # fmt: skip
    xs, Fs, theta = ca.SX.sym("x", x.numel()), ca.SX.sym("F", x.numel(), F.shape[1]), ca.SX.sym("theta")
    out = ca.Function(prefix + "dense", [xs, Fs, theta], [dense(xs, Fs, theta)], [names[0], "F", "theta"], ["x_t"])
    return [step, free, out]
