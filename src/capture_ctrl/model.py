"""The compiled model: every term of section II as a fast function of the state.

Shapes and units, for a robot of n coordinates and n_f degrees of freedom (the paper's:
9 and 6). ``q`` (n,) = ``[x0, y0, th0, joint angles]`` [m, m, rad...], relative joint
angles (model.md). ``qd`` (n,) its rates. ``qfd`` (n_f,) the closed chain's independent
rates (``model.independent`` says which; the paper's ``[x0, y0, th0, th1, th2,
th3]_dot``). ``tau`` (n,) = ``[tau_B (Fx, Fy [N], torque [N m]); joint torques [N m]]``.
Functions that need the load pose use the one implied by the primary weld (``q_l(q)``),
so they are meaningful on the weld manifold, where every simulated state lies.
"""

from __future__ import annotations

import logging
import pathlib
from functools import cached_property

import numpy as np

from capture_ctrl_codegen import ensure_built
from capture_ctrl_core.structure import Structure

from ._ffi import CompiledFunction, Library
from .errors import CodegenError, SingularConfigurationError
from .interface import Model
from .names import BUILD_LOG
from .params import Params
from .robot import PlanarRobot, Robot

__all__ = ["Model", "PlanarModel", "load_model"]

log = logging.getLogger(__name__)


class PlanarModel(Model):
    """A planar robot's compiled dynamics at one parameter set: the :class:`Model`
    interface, and the paper's closed-chain symbols of eq. 12-17 and 29-31 in the robot's
    fixed partition (``U``, ``M_bar``, ``H_bar``, ``J_0``, ``Omega``, ``M_bar_X``, ...), its
    independent rates ``qfd`` and the guards of that partition.

    Create with :func:`load_model`; :meth:`with_params` gives the same library at other
    parameters without rebuilding (parameters are a runtime input).

    Parameters
    ----------
    library : Library
        A loaded, verified library (:func:`capture_ctrl_core.loader.load`) of the robot's
        structure.
    params : Robot or Params
        The robot (or the flat parameters of the paper's robot), passed to every generated
        function as ``p`` in the runtime's own order, which must be the library's.
    """

    def __init__(self, library: Library, params: Robot | Params):
        robot = Robot.of(params)
        if not isinstance(robot, PlanarRobot):
            raise CodegenError(
                f"a planar model of a {robot.dimension}-D robot ({robot.structure.slug}): use load_model"
            )
        st = robot.structure
        if library.manifest["structure"] != st.as_json():
            built = Structure.from_json(library.manifest["structure"]).slug
            raise CodegenError(
                f"the library in {library.directory} is for the structure {built}, the robot is {st.slug}"
            )
        if list(library.manifest["param_names"]) != list(st.param_names()):
            raise CodegenError(
                f"the library in {library.directory} takes its parameters in another order than this runtime "
                "(param_names); run `capture-ctrl generate --force`"
            )
        self.library = library
        self.robot = robot
        self.structure = st
        self.param_names: tuple[str, ...] = st.param_names()  # the runtime's own order, checked against the library's
        self.p = robot.vector(self.param_names)
        self.p.flags.writeable = False  # the compiled functions copy it once (capture_ctrl._ffi)
        self.n = st.n
        self.independent, self.dependent = st.independent, st.dependent
        #: The disturbance vector of a plant without bias or friction (Coulomb speed 1 keeps tanh(w / v) defined).
        self.no_disturbance = np.concatenate([np.zeros(st.n_dist - 1), [1.0]])
        self._fns: dict[str, CompiledFunction] = {}

    dimension = 2

    def __repr__(self) -> str:
        arms = ", ".join(f"{a.name} {len(a.links)}{'g' if a.grip else 'f'}" for a in self.robot.arms)
        return (f"PlanarModel({self.structure.slug}: n = {self.n} coordinates, n_f = {self.n_f} degrees of freedom; "
                f"arms {arms}; hash {self.hash[:12]}, library {self.library.path})")  # fmt: skip

    def with_params(self, params: Robot | Params) -> PlanarModel:
        """The same compiled library at other physical parameters (same structure).

        Parameters
        ----------
        params : Robot or Params

        Returns
        -------
        PlanarModel
        """
        return PlanarModel(self.library, params)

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
            if name not in self.library.manifest["functions"]:
                raise CodegenError(f"the library of structure {self.structure.slug} (n_f = {self.n_f} degrees of "
                                   f"freedom) has no function {name!r}")  # fmt: skip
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
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (n, n)
        """
        return self.call("M", q)

    def H(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal matrix H(q, qd) of eq. 1, Christoffel form: ``M_dot - 2H`` is
        skew and ``H @ qd`` is the velocity term.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qd : (n,) array
            Robot rates [m/s, rad/s].

        Returns
        -------
        ndarray, shape (n, n)
        """
        return self.call("H", q, qd)

    def bias(self, q, qd) -> np.ndarray:
        """The velocity terms ``H(q, qd) qd`` (n,) of eq. 1 (``M qdd + bias = tau``), as the
        spatial models' ``bias``.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.
        qd : (n,) array
            Robot rates.
        """
        return self.H(q, qd) @ np.asarray(qd, dtype=float)

    @property
    def nq(self) -> int:
        """Length of q (a planar robot's coordinates are its rates' integrals: ``nq = nv = n``)."""
        return self.n

    @property
    def nv(self) -> int:
        """Length of the rates (``n``)."""
        return self.n

    def J(self, q) -> np.ndarray:
        """Jacobian of ``[x, y, angle]`` of b_L and b_R (eq. 2; absolute angles).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (3 g, n)
        """
        return self.call("J", q)

    def J_l(self, q) -> np.ndarray:
        """Touch-point Jacobian of the load at its left-implied pose (eq. 4).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (3 g, 3)
        """
        return self.call("J_l", q)

    def J_lL(self, q) -> np.ndarray:
        """Left touch-point Jacobian, the first rows of J_l (eq. 10).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (3, 3)
        """
        return self.call("J_lL", q)

    def J_L(self, q) -> np.ndarray:
        """Jacobian of ``[b_L; phi3]`` in q_f (eq. 10).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (3, n_f)
        """
        return self.call("J_L", q)

    def G_L(self, q) -> np.ndarray:
        """G_f of eq. 11 (the paper's G_L): the other arms' weld equations differentiated in
        the independent joint angles, base axes, ``G_d dq_d = G_f dq_f``.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (c, n_f - 3)
        """
        return self.call("G_f", q)

    def G_R(self, q) -> np.ndarray:
        """G_d of eq. 11 (the paper's G_R): the same in the dependent coordinates, each arm's
        cut point being the primary grip point carried through the arm and the load.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (c, c)
        """
        return self.call("G_d", q)

    def q_l(self, q) -> np.ndarray:
        """Load pose ``[x_l, y_l, th_l]`` implied by the left weld [m, m, rad].

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (3,)
        """
        return self.call("q_l", q)

    def X(self, q) -> np.ndarray:
        """Output ``[x0, y0, th0, x_l, y_l, th_l]`` of eq. 28.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (6,)
        """
        return self.call("X", q)

    def weld(self, q, ql) -> np.ndarray:
        """The six weld residuals for robot pose q and load pose ql (angles modulo 2 pi).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        ql : (3,) array
            Load pose ``[x_l, y_l, th_l]`` [m, m, rad].

        Returns
        -------
        ndarray, shape (3 g,)  [m, m, rad, ...]
        """
        return self.call("weld", q, ql)

    def points(self, q) -> np.ndarray:
        """Points for drawing: base centre, left joints and b_L, right joints and b_R, the
        six link centres, the load centre.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (2, k)  [m]
        """
        return self.call("points", q)

    def closure(self, q) -> float:
        """Norm of the weld residual at q with the left-implied load pose.

        Parameters
        ----------
        q : (n,) array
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
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (n_f, n)
        """
        return self.call("U", q)

    def U_dot(self, q, qfd) -> np.ndarray:
        """Exact time derivative of U.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qfd : (n_f,) array
            Independent rates [m/s, rad/s].

        Returns
        -------
        ndarray, shape (n_f, n)
        """
        return self.call("U_dot", q, qfd)

    def M_bar(self, q) -> np.ndarray:
        """Closed-chain mass matrix M_bar of eq. 17.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (n_f, n_f)
        """
        return self.call("M_bar", q)

    def qd_full(self, q, qfd) -> tuple[np.ndarray, np.ndarray]:
        """All nine robot rates (eq. 14) and the load rates (eq. 10) from qfd.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.
        qfd : (n_f,) array
            Independent rates.

        Returns
        -------
        qd : ndarray, shape (n,)
        ql_dot : ndarray, shape (3,)
        """
        return self.call("qd_full", q, qfd)

    def H_bar(self, q, qfd) -> np.ndarray:
        """Closed-chain velocity matrix H_bar of eq. 17 (last factor J_L, model.md).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qfd : (n_f,) array
            Independent rates [m/s, rad/s].

        Returns
        -------
        ndarray, shape (n_f, n_f)
        """
        return self.call("H_bar", q, qfd)

    def fdyn(self, q, qfd, tau) -> np.ndarray:
        """Forward dynamics ``qf_ddot`` of eq. 17 driven by ``U tau``.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qfd : (n_f,) array
            Independent rates [m/s, rad/s].
        tau : (n,) array
            Inputs ``[F_x, F_y, T_B, joint torques]`` [N, N, N m...].

        Returns
        -------
        ndarray, shape (n_f,)
        """
        return self.call("fdyn", q, qfd, tau)

    def accel(self, q, qd, tau) -> np.ndarray:
        """Closed-chain acceleration of all n robot coordinates, the target welded (eq. 16-17).

        Solved without a partition (null-space method on the weld Jacobian, QR and
        Cholesky), so it is regular wherever the closed chain is, also where an arm is
        straight. ``qd`` must satisfy the welds (``A_w qd[3:] = 0``).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates on the weld manifold.
        qd : (n,) array
            Robot rates.
        tau : (n,) array
            Generalized forces on the robot coordinates.

        Returns
        -------
        ndarray, shape (n,)
        """
        return self.call("accel", q, qd, tau)

    def impact_full(self, q, qd_pre, ql_dot_pre) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 15 for all coordinates: the robot and load rates just after the capture.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates at contact (on the weld manifold).
        qd_pre : (n,) array
            Robot rates just before the capture.
        ql_dot_pre : (3,) array
            Load rates just before the capture [m/s, m/s, rad/s].

        Returns
        -------
        qd_post : ndarray, shape (n,)
        ql_dot_post : ndarray, shape (3,)
        """
        return self.call("impact_full", q, qd_pre, ql_dot_pre)

    def impact(self, q, qd_pre, ql_dot_pre) -> np.ndarray:
        """Post-impact qfd of eq. 15 (plastic capture, both welds at once).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qd_pre : (n,) array
            Robot rates just before the capture.
        ql_dot_pre : (3,) array
            Load rates just before the capture [m/s, m/s, rad/s].

        Returns
        -------
        ndarray, shape (n_f,)
        """
        return self.call("impact", q, qd_pre, ql_dot_pre)

    def invariants(self, q, v) -> np.ndarray:
        """``[T, P_x, P_y, L_z]`` of robot + load: kinetic energy [J], linear momentum
        [kg m/s], angular momentum about the inertial origin [kg m^2/s].

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        v : (n,) or (n_f,) array
            The robot's rates ``qd`` (the :class:`Model` interface; admissible), or the
            independent rates ``qfd`` of the fixed partition (eq. 14).

        Returns
        -------
        ndarray, shape (4,)
        """
        if np.shape(v) == (self.n,):
            return self.outputs(q, v)[3]
        return self.call("invariants", q, v)

    id_rows = ("P_x", "P_y", "L_z", "T")

    def id_regressor(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """``Y`` (4, 4), ``b`` (4,) of :meth:`Model.id_regressor`, ``theta = [m_l, m_l c_x,
        m_l c_y, I_l + m_l |c|^2]`` (SymPy's ``id_Y``, ``id_b``).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.
        v : (n,) or (k, n) array
            Rates; k of them give ``Y`` (k, 4, 4) and ``b`` (k, 4) at the one ``q``.
        """
        f, V = self.fn("id_regressor"), np.asarray(v, dtype=float)
        rows = [tuple(x.copy() for x in f.into(q, row, self.p)) for row in np.atleast_2d(V)]
        Y, b = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
        return (Y[0], b[0]) if V.ndim == 1 else (Y, b)

    def displaced(self, q, dq) -> np.ndarray:
        """``q + dq``.

        Parameters
        ----------
        q, dq : (n,) arrays
        """
        return np.asarray(q, dtype=float) + dq

    def momentum(self, q, v) -> np.ndarray:
        """``(P_x, P_y, L_z)`` of robot + load (:meth:`invariants` without the energy).

        Parameters
        ----------
        q, v : (n,) arrays
            Robot coordinates and admissible rates.
        """
        return self.invariants(q, v)[1:]

    def target_pose(self, q) -> np.ndarray:
        """``(x_l, y_l, th_l)`` of the load implied by the first gripping arm (eq. 1).

        Parameters
        ----------
        q : (n,) array
        """
        return self.q_l(q)

    def weld_residual(self, q) -> np.ndarray:
        """The other gripping arms' weld residuals (3 each) at the load pose of :meth:`target_pose`.

        Parameters
        ----------
        q : (n,) array
        """
        return self.weld(q, self.q_l(q))

    def open_invariants(self, q, qd, ql_dot) -> np.ndarray:
        """As :meth:`invariants` for free robot rates and load rates, the load at its
        left-implied pose (before an impact).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qd : (n,) array
            Robot rates [m/s, rad/s].
        ql_dot : (3,) array
            Load rates [m/s, m/s, rad/s].

        Returns
        -------
        ndarray, shape (4,)
        """
        return self.call("open_invariants", q, qd, ql_dot)

    def project(self, q) -> np.ndarray:
        """q with the joint angles corrected (Gauss-Newton, least-norm steps) so that the
        other welds close.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (n,)
        """
        return self.call("project", q)

    def step(self, x, tau, h: float, d=None) -> np.ndarray:
        """One RK4 step of size h of ``x = [q; qd]``, then projection onto the welds (the
        pose by Gauss-Newton, the rates in the kinetic metric).

        Parameters
        ----------
        x : (2 n,) array
            State ``[q; qd]``, all robot coordinates and rates.
        tau : (n,) array
            Inputs held over the step.
        h : float
            Step [s].
        d : (n_dist,) array, optional
            Plant-only disturbance (see :meth:`disturbance`); none by default.

        Returns
        -------
        ndarray, shape (2 n,)
        """
        return self.fn("step")(x, tau, self.p, [h], self.no_disturbance if d is None else d)

    def disturbance(self, qd, d) -> np.ndarray:
        """Plant-only generalized forces added to tau: base thruster bias ``d[0:3]``
        [N, N, N m] and joint friction ``-b w - F_c tanh(w / v_s)`` at the joint rates w [N m].

        Parameters
        ----------
        qd : (n,) array
            Robot rates.
        d : (n_dist,) array
            ``[bias (3); viscous, Coulomb (one per joint each); Coulomb speed]``.

        Returns
        -------
        ndarray, shape (n,)
        """
        return self.fn("disturbance")(qd, self.p, d)

    # --- the closed chain without a partition --------------------------------------
    def A_w(self, q) -> np.ndarray:
        """Weld Jacobian of the gripping arms after the primary one in the joint angles,
        base axes: admissible rates satisfy ``A_w qd[3:] = 0`` (eq. 11 before a partition).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.

        Returns
        -------
        ndarray, shape (c, n - 3)
        """
        if not self.structure.n_constraints:
            return np.zeros((0, self.n - 3))
        return self.call("A_w", q)

    def M_t(self, q) -> np.ndarray:
        """Inertia of robot + welded target in the robot coordinates, ``M + J_ql^T M_l J_ql``
        (``M_bar = U M_t U^T``, eq. 17).

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.

        Returns
        -------
        ndarray, shape (n, n)
        """
        return self.call("M_t", q)

    def null_basis(self, q) -> tuple[np.ndarray, np.ndarray]:
        """An orthonormal basis N (n, n_f) of the admissible rates and ``M_N = N^T M_t N``,
        the closed chain's mass matrix in those coordinates.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.

        Returns
        -------
        N : ndarray, shape (n, n_f)
        M_N : ndarray, shape (n_f, n_f)
        """
        return self.call("null_basis", q)

    def outputs(self, q, qd) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(X, X_dot, weld, invariants)`` at the state ``(q, qd)``: output (eq. 28-29), the
        weld residuals, and ``[T, P_x, P_y, L_z]`` of robot + load.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.
        qd : (n,) array
            Robot rates (admissible).

        Returns
        -------
        tuple of ndarray, shapes (6,), (6,), (3 g,), (4,)
        """
        return self.call("outputs", q, qd)

    def chain_guards(self, q) -> np.ndarray:
        """Upper bounds of the condition numbers of :attr:`chain_guard_names` (the weld
        Jacobian A_w and ``M_N``): the closed chain's own conditioning, whatever partition.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates.

        Returns
        -------
        ndarray
        """
        return self.call("chain_guards", q)

    def check_chain(self, t: float, q, max_condition: float) -> None:
        """Raise if the closed chain itself is singular or ill-conditioned at ``q``: the
        weld Jacobian ``A_w`` (the welds are not independent) or ``M_N``.

        Parameters
        ----------
        t : float
            Time [s], for the message.
        q : (n,) array
            Robot pose.
        max_condition : float
            The bound (``simulation.max_condition``).

        Raises
        ------
        SingularConfigurationError
            Naming the time, the matrix, its condition number and the arms whose own
            Jacobian is nearest to singular (straight or folded).
        """
        if self.structure.n_constraints:
            _refuse_ill(t, "the welds are not independent: the weld Jacobian A_w", self.A_w(q), max_condition,
                        f"; {self._arm_postures(q)}")  # fmt: skip
        _refuse_ill(t, "the closed chain's mass matrix N^T M_t N", self.null_basis(q)[1], max_condition,
                    " (the bodies' masses and inertias span too many orders of magnitude: one of them is "
                    "almost weightless, or almost immovable, against the others)")  # fmt: skip

    def arm_singular_values(self, q) -> dict[str, float]:
        """Smallest singular value of each gripping arm's hand Jacobian in its own joints
        (0 where the arm is straight or folded).

        Parameters
        ----------
        q : (n,) array
            Robot pose.

        Returns
        -------
        dict
            Arm name -> smallest singular value [m or rad per rad].
        """
        J, st = self.J(q), self.structure
        out = {}
        for row, k in enumerate(st.gripping):
            block = J[3 * row : 3 * row + 3][:, list(st.joints(k))]
            out[self.robot.arms[k].name] = float(np.linalg.svd(block, compute_uv=False)[-1])
        return out

    def _arm_postures(self, q) -> str:
        sv = sorted(self.arm_singular_values(q).items(), key=lambda kv: kv[1])
        return "nearest to singular: " + ", ".join(f"arm {name!r} (smallest singular value of its Jacobian "
                                                   f"{v:.3g})" for name, v in sv[:2])  # fmt: skip

    # --- task space (eq. 29-31) ------------------------------------------------------
    def J_0(self, q) -> np.ndarray:
        """J_0 of eq. 29, ``X_dot = J_0 @ qfd``.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (6, n_f)
        """
        return self.call("J_0", q)

    def J_0_dot(self, q, qfd) -> np.ndarray:
        """Exact time derivative of J_0.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qfd : (n_f,) array
            Independent rates [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6, n_f)
        """
        return self.call("J_0_dot", q, qfd)

    def M_bar_X(self, q) -> np.ndarray:
        """``M_bar J_0^-1`` of eq. 31.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("M_bar_X", q)

    def H_bar_X(self, q, qfd) -> np.ndarray:
        """``H_bar J_0^-1 - M_bar J_0^-1 J_0_dot J_0^-1`` of eq. 31.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qfd : (n_f,) array
            Independent rates [m/s, rad/s].

        Returns
        -------
        ndarray, shape (6, 6)
        """
        return self.call("H_bar_X", q, qfd)

    def Omega(self, q) -> np.ndarray:
        """Omega of eq. 26, ``Omega [tau_L; tau_R] = tau_bar_b``.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].

        Returns
        -------
        ndarray, shape (n_f - 3, n - 3)
        """
        return self.call("Omega", q)

    def robot_labels(self) -> list[tuple[str, str]]:
        """The robot coordinates with units, ``[("x0", "m"), ("y0", "m"), ("th0", "rad"), ...]``."""
        return [(n, "m" if i < 2 else "rad") for i, n in enumerate(self.robot.q_labels())]

    @cached_property
    def guard_names(self) -> list[str]:
        """The matrices whose condition :meth:`guards` bounds, in order."""
        return self.library.manifest["guard_names"]

    @cached_property
    def chain_guard_names(self) -> list[str]:
        """The matrices whose condition :meth:`chain_guards` bounds, in order."""
        return self.library.manifest["chain_guard_names"]

    @cached_property
    def default_partition(self) -> np.ndarray:
        """The permutation of the joints that puts :attr:`independent` first (the paper's
        partition for its robot): an input of :meth:`guards` and ``ctrl_model``."""
        return self.structure.partition()

    def best_partition(self, q) -> np.ndarray:
        """The partition whose dependent joints are best determined at ``q``: the first
        pivots of a column-pivoted QR of the weld Jacobian (coordinate partitioning).

        Parameters
        ----------
        q : (n,) array
            Robot pose.

        Returns
        -------
        ndarray, shape (n - 3, n - 3)
            As :meth:`Structure.partition`.
        """
        from scipy.linalg import qr

        c = self.structure.n_constraints
        if not c:
            return self.default_partition
        piv = qr(self.A_w(q), pivoting=True, mode="r")[1]
        return self.structure.partition(sorted(int(i) + 3 for i in piv[:c]))

    def guards(self, q, qfd, partition=None) -> np.ndarray:
        """Upper bounds of the condition numbers of :attr:`guard_names` (the partition's
        dependent block ``A_d``, the paper's G_R; J_0; M_bar; inf if singular); cheap, the
        exact value is computed only when a bound is large.

        Parameters
        ----------
        q : (n,) array
            Robot coordinates [m, m, rad...].
        qfd : (n_f,) array
            Independent rates [m/s, rad/s].
        partition : (n - 3, n - 3) array, optional
            The partition (:meth:`Structure.partition`); default :attr:`default_partition`.

        Returns
        -------
        ndarray, shape (len(guard_names),)
        """
        part = self.default_partition if partition is None else partition
        return self.fn("guards")(q, qfd, np.asarray(part, dtype=float).ravel(order="F"), self.p)

    def check_condition(self, t: float, q, max_condition: float, partition=None) -> None:
        """Raise if J_0 or M_bar of ``partition`` at ``q`` has condition number above
        ``max_condition`` (the controller's model; the closed chain's own conditioning is
        :meth:`check_chain`).

        Parameters
        ----------
        t : float
            Time [s], for the message.
        q : (n,) array
            Robot pose.
        max_condition : float
            The bound (``simulation.max_condition``).
        partition : (n - 3, n - 3) array, optional
            The partition; default :attr:`default_partition`.

        Raises
        ------
        SingularConfigurationError
            Naming the time, the matrix and its condition number.
        """
        self.check_chain(t, q, max_condition)
        part = self.default_partition if partition is None else np.asarray(partition, dtype=float)
        dep = self.structure.dependent_of(part)
        N, M_N = self.null_basis(q)
        T = N[list(self.structure.independent_of(dep))]  # qf_dot = T z for rates N z
        labels = self.robot.q_labels()
        _refuse_ill(t, f"the dependent joints {[labels[i] for i in dep]} do not follow from the others: their block", T,
                    max_condition, f"; {self._arm_postures(q)}")  # fmt: skip

        def right_inv(A):  # A T^-1, by a solve
            return np.linalg.solve(T.T, A.T).T

        _refuse_ill(t, "M_bar (singular or ill-conditioned)", right_inv(np.linalg.solve(T.T, M_N)), max_condition)
        if self.n_f >= 6:
            _refuse_ill(t, "J_0 (singular or ill-conditioned)", right_inv(self.call("J_X", q) @ N), max_condition)


def _refuse_ill(t: float, what: str, A: np.ndarray, max_condition: float, extra: str = "") -> None:
    """Raise :class:`SingularConfigurationError` if ``cond(A)`` exceeds ``max_condition``."""
    cond = float(np.linalg.cond(A))
    if not np.isfinite(cond) or cond > max_condition:
        raise SingularConfigurationError(f"t = {t:.4f} s: {what} has condition number {cond:.3g} > "
                                         f"simulation.max_condition = {max_condition:.3g}{extra}")  # fmt: skip


def load_model(params: Robot | Params | None = None, cache_dir: str | pathlib.Path | None = None,
               build: bool = True) -> Model:  # fmt: skip
    """Load the compiled model of a robot, building it first if no valid build exists.

    Parameters
    ----------
    params : Robot or Params, optional
        The robot (default: the paper's), or the flat parameters of the paper's robot.
        Numbers are a runtime input; the structure (arms, links, grips) selects the
        library, built once per structure and cached side by side.
    cache_dir : path, optional
        Build folder of this structure (default: ``$CAPTURE_CTRL_CACHE``, else
        ``generated/`` of the source checkout, else the user cache folder (``$XDG_CACHE_HOME/capture_ctrl``), then a
        folder per structure).
    build : bool
        Generate and compile when the cache is not usable (default). With False, only a
        valid cached build is opened, and a :class:`CodegenError` says why it is not.

    Raises
    ------
    CodegenError
        The cached build is not usable and cannot be rebuilt (no C compiler, compiler
        error). A valid cached build is used without a compiler.

    Examples
    --------
    >>> import capture_ctrl as cc
    >>> model = cc.load_model(cc.Robot.paper())
    >>> model.nq, model.nv, model.n_f
    (9, 9, 6)
    """
    robot = Robot.of(params)
    st = robot.structure

    def say(msg: str) -> None:  # a build takes 10-100 s: its stages and times are shown as it goes
        build_log = logging.getLogger(BUILD_LOG)
        (build_log.info if msg.startswith(("up to date", "built meanwhile")) else build_log.warning)(msg)

    if not build:
        from capture_ctrl_core import default_cache_dir
        from capture_ctrl_core.loader import load
        from capture_ctrl_core.manifest import build_key

        lib = load(cache_dir or default_cache_dir(st), build_key(structure=st).digest)
    else:
        lib = ensure_built(cache_dir, log=say, structure=st).library
    if st.spatial:
        from .spatial import SpatialModel

        return SpatialModel(lib, robot)  # type: ignore[return-value, arg-type]
    return PlanarModel(lib, robot)
