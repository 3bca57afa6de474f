"""The compiled model: every term of section II as a fast function of the state.

Shapes and units. ``q`` (9,) = ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7], relative
joint angles (model.md). ``qd`` (9,) its rates. ``qfd`` (6,) the closed chain's
independent rates ``[x0, y0, th0, th1, th2, th3]_dot``. ``tau`` (9,) =
``[tau_B (Fx, Fy [N], torque [N m]); tau_L; tau_R [N m]]``. Functions that need the load
pose use the one implied by the left weld (``q_l(q)``), so they are meaningful on the
weld manifold, where every simulated state lies.
"""

from __future__ import annotations

import logging
import pathlib
from functools import cached_property

import numpy as np

from capture_ctrl_codegen import ensure_built
from capture_ctrl_codegen.layout import PARAM_NAMES

from ._ffi import CompiledFunction, Library
from .errors import CodegenError, SingularConfigurationError
from .params import Params

__all__ = ["Model", "NO_DISTURBANCE", "load_model"]

#: The disturbance vector of a plant without bias or friction (the Coulomb speed is 1 to
#: keep tanh(w / v) defined).
NO_DISTURBANCE = np.concatenate([np.zeros(15), [1.0]])

log = logging.getLogger(__name__)


class Model:
    """Compiled dynamics evaluated at one parameter set.

    Create with :func:`load_model`; :meth:`with_params` gives the same library at other
    parameters without rebuilding (parameters are a runtime input).
    """

    def __init__(self, library: Library, params: Params):
        if list(library.manifest["param_names"]) != list(PARAM_NAMES):
            raise CodegenError(
                f"the library in {library.directory} takes its parameters in another order than this runtime "
                "(param_names); run `capture-ctrl generate --force`"
            )
        self.library = library
        self.params = params
        self.param_names: tuple[str, ...] = PARAM_NAMES  # the runtime's own order, checked against the library's
        self.p = params.vector(self.param_names)
        self._fns: dict[str, CompiledFunction] = {}

    def __repr__(self) -> str:
        return f"Model(hash={self.hash[:12]}, library={self.library.path})"

    @property
    def hash(self) -> str:
        """Build hash of the library (derivation source, settings, tool versions)."""
        return self.library.hash

    def with_params(self, params: Params) -> Model:
        """The same compiled library at other physical parameters."""
        return Model(self.library, params)

    def fn(self, name: str) -> CompiledFunction:
        """The generated function ``name`` (buffers owned by this model)."""
        f = self._fns.get(name)
        if f is None:
            f = self._fns[name] = CompiledFunction(self.library, name)
        return f

    def call(self, name: str, *args):
        """Evaluate the generated function ``name`` at ``args`` and this model's parameters."""
        return self.fn(name)(*args, self.p)

    # --- open chain (eq. 1-4) -------------------------------------------------------
    def M(self, q) -> np.ndarray:
        """Mass matrix M(q), (9, 9), symmetric positive definite (eq. 1)."""
        return self.call("M", q)

    def H(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal matrix H(q, qd), (9, 9), Christoffel form: ``M_dot - 2H``
        is skew and ``H @ qd`` is the velocity term of eq. 1."""
        return self.call("H", q, qd)

    def J(self, q) -> np.ndarray:
        """Jacobian (6, 9) of ``[x, y, angle]`` of b_L and b_R (eq. 2; absolute angles)."""
        return self.call("J", q)

    def J_l(self, q) -> np.ndarray:
        """Touch-point Jacobian (6, 3) of the load at its left-implied pose (eq. 4)."""
        return self.call("J_l", q)

    def J_lL(self, q) -> np.ndarray:
        """Left touch-point Jacobian (3, 3), first rows of J_l (eq. 10)."""
        return self.call("J_lL", q)

    def J_L(self, q) -> np.ndarray:
        """Jacobian (3, 6) of ``[b_L; phi3]`` in q_f (eq. 10)."""
        return self.call("J_L", q)

    def G_L(self, q) -> np.ndarray:
        """G_L (3, 3) of eq. 11, base axes, rows (x, y, angle relative to the base)."""
        return self.call("G_L", q)

    def G_R(self, q) -> np.ndarray:
        """G_R (3, 3) of eq. 11 for the cut point b_L carried through link 6 and the load."""
        return self.call("G_R", q)

    def q_l(self, q) -> np.ndarray:
        """Load pose ``[x_l, y_l, th_l]`` (3,) implied by the left weld [m, m, rad]."""
        return self.call("q_l", q)

    def X(self, q) -> np.ndarray:
        """Output ``[x0, y0, th0, x_l, y_l, th_l]`` (6,) of eq. 28."""
        return self.call("X", q)

    def weld(self, q, ql) -> np.ndarray:
        """The six weld constraints (6,) for robot pose q and load pose ql [m, rad]."""
        return self.call("weld", q, ql)

    def closure(self, q) -> float:
        """Norm of the weld residual at q with the left-implied load pose."""
        return float(np.linalg.norm(self.weld(q, self.q_l(q))))

    def points(self, q) -> np.ndarray:
        """(2, 16) points for drawing: base centre, left joints and b_L, right joints and
        b_R, the six link centres, the load centre."""
        return self.call("points", q)

    # --- closed chain (eq. 12-17) ---------------------------------------------------
    def U(self, q) -> np.ndarray:
        """U (6, 9) of eq. 12, so that ``qd = U.T @ qfd`` (eq. 14)."""
        return self.call("U", q)

    def U_dot(self, q, qfd) -> np.ndarray:
        """Exact time derivative of U (6, 9)."""
        return self.call("U_dot", q, qfd)

    def qd_full(self, q, qfd) -> tuple[np.ndarray, np.ndarray]:
        """All nine robot rates (eq. 14) and the load rates (eq. 10) from qfd."""
        return self.call("qd_full", q, qfd)

    def M_bar(self, q) -> np.ndarray:
        """Closed-chain mass matrix M_bar (6, 6) of eq. 17."""
        return self.call("M_bar", q)

    def H_bar(self, q, qfd) -> np.ndarray:
        """Closed-chain velocity matrix H_bar (6, 6) of eq. 17 (last factor J_L)."""
        return self.call("H_bar", q, qfd)

    def fdyn(self, q, qfd, tau) -> np.ndarray:
        """Forward dynamics ``qf_ddot`` (6,) of eq. 17 driven by ``U tau``."""
        return self.call("fdyn", q, qfd, tau)

    def impact(self, q, qd_pre, ql_dot_pre) -> np.ndarray:
        """Post-impact qfd (6,) of eq. 15 (plastic capture, both welds at once)."""
        return self.call("impact", q, qd_pre, ql_dot_pre)

    def invariants(self, q, qfd) -> np.ndarray:
        """``[T, P_x, P_y, L_z]`` (4,) of robot + load: kinetic energy [J], linear
        momentum [kg m/s], angular momentum about the inertial origin [kg m^2/s]."""
        return self.call("invariants", q, qfd)

    def open_invariants(self, q, qd, ql_dot) -> np.ndarray:
        """As :meth:`invariants` for free robot rates ``qd`` (9,) and load rates
        ``ql_dot`` (3,), the load at its left-implied pose (before an impact)."""
        return self.call("open_invariants", q, qd, ql_dot)

    def project(self, q) -> np.ndarray:
        """q with the right joint angles corrected (Newton) so that the right weld closes."""
        return self.call("project", q)

    def step(self, x, tau, h: float, d=None) -> np.ndarray:
        """One RK4 step of size h of ``x = [q; qfd]`` (15,), then projection onto the welds.

        ``d`` (16,) is the plant-only disturbance of :meth:`disturbance` (default none)."""
        return self.fn("step")(x, tau, self.p, [h], NO_DISTURBANCE if d is None else d)

    def disturbance(self, q, qfd, d) -> np.ndarray:
        """Plant-only generalized forces (9,) added to tau: base thruster bias ``d[0:3]``
        [N, N, N m] and joint friction ``-d[3:9] w - d[9:15] tanh(w / d[15])`` at the
        joint rates w [N m]."""
        return self.fn("disturbance")(q, qfd, self.p, d)

    # --- task space (eq. 29-31) ------------------------------------------------------
    def J_0(self, q) -> np.ndarray:
        """J_0 (6, 6) of eq. 29, ``X_dot = J_0 @ qfd``."""
        return self.call("J_0", q)

    def J_0_dot(self, q, qfd) -> np.ndarray:
        """Exact time derivative of J_0 (6, 6)."""
        return self.call("J_0_dot", q, qfd)

    def M_bar_X(self, q) -> np.ndarray:
        """``M_bar J_0^-1`` (6, 6) of eq. 31."""
        return self.call("M_bar_X", q)

    def H_bar_X(self, q, qfd) -> np.ndarray:
        """``H_bar J_0^-1 - M_bar J_0^-1 J_0_dot J_0^-1`` (6, 6) of eq. 31."""
        return self.call("H_bar_X", q, qfd)

    def Omega(self, q) -> np.ndarray:
        """Omega (3, 6) of eq. 26, ``Omega [tau_L; tau_R] = tau_bar_b``."""
        return self.call("Omega", q)

    @cached_property
    def guard_names(self) -> list[str]:
        return self.library.manifest["guard_names"]

    def guards(self, q, qfd) -> np.ndarray:
        """Upper bounds (4,) of the condition numbers of G_R, J_lL, J_0, M_bar (inf if
        singular); cheap, and the exact value is computed only when a bound is large."""
        return self.call("guards", q, qfd)

    def check_condition(self, t: float, q, max_condition: float) -> None:
        """Raise if G_R, J_lL, J_0 or M_bar at ``q`` has condition number above ``max_condition``.

        Parameters
        ----------
        t : float
            Time [s], for the message.
        q : (9,) array
            Robot pose.
        max_condition : float
            The bound (``simulation.max_condition``).

        Raises
        ------
        SingularConfigurationError
            Naming the time, the matrix and its condition number.
        """
        for name in ("G_R", "J_lL", "J_0", "M_bar"):
            cond = float(np.linalg.cond(getattr(self, name)(q)))
            if not np.isfinite(cond) or cond > max_condition:
                raise SingularConfigurationError(
                    f"t = {t:.4f} s: {name} is singular or ill-conditioned (condition number {cond:.3g} > "
                    f"simulation.max_condition = {max_condition:.3g})"
                )


def load_model(params: Params | None = None, cache_dir: str | pathlib.Path | None = None) -> Model:
    """Load the compiled model, building it first if no valid build exists.

    Parameters
    ----------
    params : Params, optional
        Physical parameters (default :meth:`Params.paper`). They are a runtime input:
        any values use the same build.
    cache_dir : path, optional
        Build cache (default: ``$CAPTURE_CTRL_CACHE``, else ``generated/`` of the source
        checkout, else ``~/.cache/capture_ctrl``).

    Raises
    ------
    CodegenError
        The cached build is not usable and cannot be rebuilt (no C compiler, compiler
        error). A valid cached build is used without a compiler.
    """

    def say(msg: str) -> None:  # a build takes 10-40 s: say so before it starts, not only after
        (log.warning if msg.startswith("building") else log.info)(msg)

    result = ensure_built(cache_dir, log=say)
    return Model(result.library, params or Params.paper())
