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

    Parameters
    ----------
    library : Library
        A loaded, verified library (:func:`capture_ctrl_codegen.load`).
    params : Params
        Physical parameters, passed to every generated function as ``p`` in the order
        the library was generated with (checked).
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
        """Build key of the library (derivation source, settings, tool versions)."""
        return self.library.hash

    def with_params(self, params: Params) -> Model:
        """The same compiled library at other physical parameters.

        Parameters
        ----------
        params : Params

        Returns
        -------
        Model
        """
        return Model(self.library, params)

    def fn(self, name: str) -> CompiledFunction:
        """The generated function ``name`` (buffers owned by this model).

        Parameters
        ----------
        name : str
            Function name (a key of the manifest's ``functions``).

        Returns
        -------
        CompiledFunction
        """
        f = self._fns.get(name)
        if f is None:
            f = self._fns[name] = CompiledFunction(self.library, name)
        return f

    def call(self, name: str, *args):
        """Evaluate the generated function ``name`` at ``args`` and this model's parameters.

        Parameters
        ----------
        name : str
            Function name.
        *args : arrays
            Its inputs before ``p``.

        Returns
        -------
        ndarray or tuple of ndarray
        """
        return self.fn(name)(*args, self.p)

    # --- open chain (eq. 1-4) -------------------------------------------------------
    def M(self, q) -> np.ndarray:
        """Mass matrix M(q) of eq. 1, symmetric positive definite.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (9, 9)
        """
        return self.call("M", q)

    def H(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal matrix H(q, qd) of eq. 1, Christoffel form: ``M_dot - 2H`` is
        skew and ``H @ qd`` is the velocity term.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qd : (9,) array
            Robot rates [m/s, rad/s].

        Returns
        -------
        ndarray, shape (9, 9)
        """
        return self.call("H", q, qd)

    def J(self, q) -> np.ndarray:
        """Jacobian of ``[x, y, angle]`` of b_L and b_R (eq. 2; absolute angles).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (6, 9)
        """
        return self.call("J", q)

    def J_l(self, q) -> np.ndarray:
        """Touch-point Jacobian of the load at its left-implied pose (eq. 4).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (6, 3)
        """
        return self.call("J_l", q)

    def J_lL(self, q) -> np.ndarray:
        """Left touch-point Jacobian, the first rows of J_l (eq. 10).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (3, 3)
        """
        return self.call("J_lL", q)

    def J_L(self, q) -> np.ndarray:
        """Jacobian of ``[b_L; phi3]`` in q_f (eq. 10).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (3, 6)
        """
        return self.call("J_L", q)

    def G_L(self, q) -> np.ndarray:
        """G_L of eq. 11 in base axes, rows (x, y, angle relative to the base).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (3, 3)
        """
        return self.call("G_L", q)

    def G_R(self, q) -> np.ndarray:
        """G_R of eq. 11 for the cut point b_L carried through link 6 and the load.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (3, 3)
        """
        return self.call("G_R", q)

    def q_l(self, q) -> np.ndarray:
        """Load pose ``[x_l, y_l, th_l]`` implied by the left weld [m, m, rad].

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (3,)
        """
        return self.call("q_l", q)

    def X(self, q) -> np.ndarray:
        """Output ``[x0, y0, th0, x_l, y_l, th_l]`` of eq. 28.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (6,)
        """
        return self.call("X", q)

    def weld(self, q, ql) -> np.ndarray:
        """The six weld residuals for robot pose q and load pose ql (angles modulo 2 pi).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        ql : (3,) array
            Load pose ``[x_l, y_l, th_l]`` [m, m, rad].

        Returns
        -------
        ndarray, shape (6,)  [m, m, rad, m, m, rad]
        """
        return self.call("weld", q, ql)

    def points(self, q) -> np.ndarray:
        """Points for drawing: base centre, left joints and b_L, right joints and b_R, the
        six link centres, the load centre.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (2, 16)  [m]
        """
        return self.call("points", q)

    def closure(self, q) -> float:
        """Norm of the weld residual at q with the left-implied load pose.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates.

        Returns
        -------
        float  [m and rad mixed]
        """
        return float(np.linalg.norm(self.weld(q, self.q_l(q))))

    # --- closed chain (eq. 12-17) ---------------------------------------------------
    def U(self, q) -> np.ndarray:
        """U of eq. 12, so that ``qd = U.T @ qfd`` (eq. 14).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (6, 9)
        """
        return self.call("U", q)

    def U_dot(self, q, qfd) -> np.ndarray:
        """Exact time derivative of U.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qfd : (6,) array
            Independent rates ``[x0, y0, th0, th1, th2, th3]_dot`` [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6, 9)
        """
        return self.call("U_dot", q, qfd)

    def M_bar(self, q) -> np.ndarray:
        """Closed-chain mass matrix M_bar of eq. 17.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("M_bar", q)

    def qd_full(self, q, qfd) -> tuple[np.ndarray, np.ndarray]:
        """All nine robot rates (eq. 14) and the load rates (eq. 10) from qfd.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates.
        qfd : (6,) array
            Independent rates.

        Returns
        -------
        qd : ndarray, shape (9,)
        ql_dot : ndarray, shape (3,)
        """
        return self.call("qd_full", q, qfd)

    def H_bar(self, q, qfd) -> np.ndarray:
        """Closed-chain velocity matrix H_bar of eq. 17 (last factor J_L, model.md).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qfd : (6,) array
            Independent rates ``[x0, y0, th0, th1, th2, th3]_dot`` [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("H_bar", q, qfd)

    def fdyn(self, q, qfd, tau) -> np.ndarray:
        """Forward dynamics ``qf_ddot`` of eq. 17 driven by ``U tau``.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qfd : (6,) array
            Independent rates ``[x0, y0, th0, th1, th2, th3]_dot`` [m/s, rad/s].
        tau : (9,) array
            Inputs ``[F_x, F_y, T_B, tau1..tau6]`` [N, N, N m x 7].

        Returns
        -------
        ndarray, shape (6,)
        """
        return self.call("fdyn", q, qfd, tau)

    def impact(self, q, qd_pre, ql_dot_pre) -> np.ndarray:
        """Post-impact qfd of eq. 15 (plastic capture, both welds at once).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qd_pre : (9,) array
            Robot rates just before the capture.
        ql_dot_pre : (3,) array
            Load rates just before the capture [m/s, m/s, rad/s].

        Returns
        -------
        ndarray, shape (6,)
        """
        return self.call("impact", q, qd_pre, ql_dot_pre)

    def invariants(self, q, qfd) -> np.ndarray:
        """``[T, P_x, P_y, L_z]`` of robot + load: kinetic energy [J], linear momentum
        [kg m/s], angular momentum about the inertial origin [kg m^2/s].

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qfd : (6,) array
            Independent rates ``[x0, y0, th0, th1, th2, th3]_dot`` [m/s, rad/s].

        Returns
        -------
        ndarray, shape (4,)
        """
        return self.call("invariants", q, qfd)

    def open_invariants(self, q, qd, ql_dot) -> np.ndarray:
        """As :meth:`invariants` for free robot rates and load rates, the load at its
        left-implied pose (before an impact).

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qd : (9,) array
            Robot rates [m/s, rad/s].
        ql_dot : (3,) array
            Load rates [m/s, m/s, rad/s].

        Returns
        -------
        ndarray, shape (4,)
        """
        return self.call("open_invariants", q, qd, ql_dot)

    def project(self, q) -> np.ndarray:
        """q with the right joint angles corrected (Newton) so that the right weld closes.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (9,)
        """
        return self.call("project", q)

    def step(self, x, tau, h: float, d=None) -> np.ndarray:
        """One RK4 step of size h of ``x = [q; qfd]``, then projection onto the welds.

        Parameters
        ----------
        x : (15,) array
            State ``[q; qfd]``.
        tau : (9,) array
            Inputs held over the step.
        h : float
            Step [s].
        d : (16,) array, optional
            Plant-only disturbance (see :meth:`disturbance`); none by default.

        Returns
        -------
        ndarray, shape (15,)
        """
        return self.fn("step")(x, tau, self.p, [h], NO_DISTURBANCE if d is None else d)

    def disturbance(self, q, qfd, d) -> np.ndarray:
        """Plant-only generalized forces added to tau: base thruster bias ``d[0:3]``
        [N, N, N m] and joint friction ``-d[3:9] w - d[9:15] tanh(w / d[15])`` at the
        joint rates w [N m].

        Parameters
        ----------
        q : (9,) array
            Robot coordinates.
        qfd : (6,) array
            Independent rates.
        d : (16,) array
            ``[bias (3); viscous (6); Coulomb (6); Coulomb speed]``.

        Returns
        -------
        ndarray, shape (9,)
        """
        return self.fn("disturbance")(q, qfd, self.p, d)

    # --- task space (eq. 29-31) ------------------------------------------------------
    def J_0(self, q) -> np.ndarray:
        """J_0 of eq. 29, ``X_dot = J_0 @ qfd``.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("J_0", q)

    def J_0_dot(self, q, qfd) -> np.ndarray:
        """Exact time derivative of J_0.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qfd : (6,) array
            Independent rates ``[x0, y0, th0, th1, th2, th3]_dot`` [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("J_0_dot", q, qfd)

    def M_bar_X(self, q) -> np.ndarray:
        """``M_bar J_0^-1`` of eq. 31.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("M_bar_X", q)

    def H_bar_X(self, q, qfd) -> np.ndarray:
        """``H_bar J_0^-1 - M_bar J_0^-1 J_0_dot J_0^-1`` of eq. 31.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qfd : (6,) array
            Independent rates ``[x0, y0, th0, th1, th2, th3]_dot`` [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("H_bar_X", q, qfd)

    def Omega(self, q) -> np.ndarray:
        """Omega of eq. 26, ``Omega [tau_L; tau_R] = tau_bar_b``.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].

        Returns
        -------
        ndarray, shape (3, 6)
        """
        return self.call("Omega", q)

    @cached_property
    def guard_names(self) -> list[str]:
        """The matrices whose condition :meth:`guards` bounds, in order."""
        return self.library.manifest["guard_names"]

    def guards(self, q, qfd) -> np.ndarray:
        """Upper bounds of the condition numbers of G_R, J_lL, J_0, M_bar (inf if
        singular); cheap, and the exact value is computed only when a bound is large.

        Parameters
        ----------
        q : (9,) array
            Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, m, rad x 7].
        qfd : (6,) array
            Independent rates ``[x0, y0, th0, th1, th2, th3]_dot`` [m/s, rad/s].

        Returns
        -------
        ndarray, shape (4,)
        """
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


def load_model(params: Params | None = None, cache_dir: str | pathlib.Path | None = None, build: bool = True) -> Model:
    """Load the compiled model, building it first if no valid build exists.

    Parameters
    ----------
    params : Params, optional
        Physical parameters (default :meth:`Params.paper`). They are a runtime input:
        any values use the same build.
    cache_dir : path, optional
        Build cache (default: ``$CAPTURE_CTRL_CACHE``, else ``generated/`` of the source
        checkout, else ``~/.cache/capture_ctrl``).
    build : bool
        Generate and compile when the cache is not usable (default). With False, only a
        valid cached build is opened, and a :class:`CodegenError` says why it is not.

    Raises
    ------
    CodegenError
        The cached build is not usable and cannot be rebuilt (no C compiler, compiler
        error). A valid cached build is used without a compiler.
    """

    def say(msg: str) -> None:  # a build takes 10-40 s: say so before it starts, not only after
        (log.warning if msg.startswith("building") else log.info)(msg)

    if not build:
        from capture_ctrl_codegen import default_cache_dir, load
        from capture_ctrl_codegen.manifest import build_key

        return Model(load(cache_dir or default_cache_dir(), build_key().digest), params or Params.paper())
    result = ensure_built(cache_dir, log=say)
    return Model(result.library, params or Params.paper())
