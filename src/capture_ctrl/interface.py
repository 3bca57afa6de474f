"""The one model interface (``cc.Model``) of planar and spatial robots.

``cc.load_model(robot)`` returns a :class:`Model` of either kind: the planar one
(:class:`capture_ctrl.model.PlanarModel`, whose library SymPy derives, and which also holds
the paper's symbols ``U``, ``M_bar``, ``H_bar``, ``J_0`` and the fixed partition of eq. 12-17)
or the spatial one (:class:`capture_ctrl.spatial.SpatialModel`, built by CasADi's tree
algorithms). Both evaluate the generated functions of one library, described by its
manifest, at the robot's numbers; what a caller may use of either is what this class names.
Rates are the full rates ``v`` of the plant's state ``[q; v]`` (a planar robot's ``qd``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ._plugins import registered

__all__ = ["Model"]


class Model:
    """The compiled dynamics of a robot at one parameter set (module docstring).

    Attributes
    ----------
    robot : Robot
        The description whose numbers the functions take.
    structure : Structure
        What selected the library (arms, links, grips, dimension).
    library : Library
        The loaded, verified shared library.

    Examples
    --------
    >>> import numpy as np
    >>> import capture_ctrl as cc
    >>> model = cc.load_model(cc.Robot.paper())
    >>> isinstance(model, cc.Model), model.dimension
    (True, 2)
    >>> M = model.M(np.zeros(model.nq))
    >>> bool(np.allclose(M, M.T)) and bool(np.linalg.eigvalsh(M).min() > 0)
    True
    """

    dimension: ClassVar[int]
    #: The kinds by dimension, filled as each kind's class is made.
    kinds: ClassVar[dict[int, type[Model]]] = {}

    robot: Any
    structure: Any
    library: Any

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        Model.kinds[cls.dimension] = cls

    def __new__(cls, *args: Any, **kwargs: Any):
        if cls is Model:  # ``Model(library, params)`` as in 0.5: the planar kind
            return registered(Model.kinds, 2)(*args, **kwargs)
        return super().__new__(cls)

    @property
    def hash(self) -> str:
        """Build key of the library (derivation source, settings, tool versions)."""
        return self.library.hash

    @property
    def nq(self) -> int:
        """Length of ``q``."""
        return self.structure.nq

    @property
    def nv(self) -> int:
        """Length of ``v``."""
        return self.structure.nv

    @property
    def n_f(self) -> int:
        """Degrees of freedom of the closed chain."""
        return self.structure.n_f

    @property
    def joint_names(self) -> list[str]:
        """The joints in ``q`` order."""
        return list(self.robot.joint_names)

    def with_params(self, robot) -> Model:
        """The same compiled library at another robot's numbers (the same structure).

        Parameters
        ----------
        robot : Robot
        """
        raise NotImplementedError

    def M(self, q) -> np.ndarray:
        """The robot's mass matrix (nv, nv), the target not included.

        Parameters
        ----------
        q : (nq,) array
        """
        raise NotImplementedError

    def bias(self, q, v) -> np.ndarray:
        """The robot's Coriolis and centrifugal forces (nv,), ``M v_dot + bias = tau``.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        raise NotImplementedError

    def accel(self, q, v, tau) -> np.ndarray:
        """The closed chain's acceleration (nv,), the target welded, under ``tau``.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
            Rates that satisfy the welds.
        tau : (nv,) array
        """
        raise NotImplementedError

    def impact_full(self, q, v_minus, target_minus) -> tuple[np.ndarray, np.ndarray]:
        """The plastic capture (eq. 15): the robot's rates and the target's velocity after it.

        Parameters
        ----------
        q : (nq,) array
            The pose at contact.
        v_minus : (nv,) array
            The robot's rates before the impact.
        target_minus : array
            The target's velocity before it (planar: ``(x_l_dot, y_l_dot, th_l_dot)``;
            spatial: its twist in the target frame).
        """
        raise NotImplementedError

    def momentum(self, q, v) -> np.ndarray:
        """Linear and angular momentum of robot + welded target about the world origin
        (planar: ``(P_x, P_y, L_z)``; spatial: ``(P (3), L (3))``).

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        raise NotImplementedError

    def invariants(self, q, v) -> np.ndarray:
        """Kinetic energy [J] then :meth:`momentum` of robot + welded target.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) array
        """
        raise NotImplementedError

    def target_pose(self, q) -> np.ndarray:
        """The welded target's pose implied by the first gripping arm (planar:
        ``(x_l, y_l, th_l)``; spatial: position and quaternion ``(x, y, z, w)``).

        Parameters
        ----------
        q : (nq,) array
        """
        raise NotImplementedError

    def weld_residual(self, q) -> np.ndarray:
        """The other gripping arms' weld residuals (zero on the closed chain).

        Parameters
        ----------
        q : (nq,) array
        """
        raise NotImplementedError

    #: The rows of :meth:`id_regressor`: the momenta's components, then the kinetic energy.
    id_rows: ClassVar[tuple[str, ...]]

    def id_regressor(self, q, v) -> tuple[np.ndarray, np.ndarray]:
        """``Y``, ``b`` with :meth:`momentum` and the kinetic energy of robot + welded target
        equal to ``Y theta + b`` (rows :attr:`id_rows`), ``theta = [m, m c, I_g]``: the
        target's mass, mass centre ``c`` from the primary grip point and inertia ``I_g``
        about that point (planar: ``I_zz``; spatial: ``[Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``),
        in the target's axes (docs/identification.md). ``Y`` and ``b`` do not depend on
        the target's numbers.

        Parameters
        ----------
        q : (nq,) array
        v : (nv,) or (k, nv) array
            Rates; k of them give ``Y`` and ``b`` with a leading axis k, at the one ``q``.
        """
        raise NotImplementedError

    def displaced(self, q, dq) -> np.ndarray:
        """``q`` moved by the tangent vector ``dq`` (nv,) (planar: ``q + dq``).

        Parameters
        ----------
        q : (nq,) array
        dq : (nv,) array
        """
        raise NotImplementedError
