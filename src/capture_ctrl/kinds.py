"""The registry of controllers: names to classes, built-in and user ones alike.

Every controller is a class called as ``cls(settings, model, reference, q_capture,
max_condition)`` whose instances have ``step(t, y)`` returning a
:class:`~capture_ctrl.controller.ControlOutput` (:class:`ControllerProtocol`). The built-in
ones are the :class:`TaskSpaceLaw` subclasses: each names the terms of eq. 34 it uses, and
:meth:`TaskSpaceLaw.terms` is the one place that turns them into the generated law's
switches, for planar and spatial robots. Every part that treats controllers differently
(the simulator, the export, plots and the report) reads a :class:`ControllerKind` from here
instead of testing names. A user adds a class of their own with :func:`register_controller`;
it is then a valid ``controller.name`` for ``simulate``, ``compare`` and ``sweep``, on any
robot (in the Python loop; a subclass of :class:`TaskSpaceLaw` has the compiled form too).
See docs/controller.md for an example.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

from ._plugins import registered
from .errors import ConfigError, suggest

__all__ = ["BUILTIN", "ComputedTorqueExact", "ControllerKind", "ControllerProtocol", "FrozenPD", "MuOnly",
           "NoCompensation", "RfnnHinf", "RfnnOnly", "TaskSpaceLaw", "controller_color", "controller_kind",
           "controller_names", "law_of", "make_controller", "register_controller", "unregister_controller",
           "user_kinds"]  # fmt: skip


class ControllerProtocol(Protocol):
    """What the simulator needs of a controller: the input for the next sample period.

    ``y`` is a :class:`~capture_ctrl.sensor.Measurement` (``q``, ``qd``, ``X``, ``X_dot``);
    the result a :class:`~capture_ctrl.controller.ControlOutput` (``tau`` of length n and
    the ``terms`` of eq. 34 for the record, zeros where they do not apply).
    """

    def step(self, t: float, y: Any) -> Any:
        """The input to hold over the next sample period.

        Parameters
        ----------
        t : float
            Sample time [s].
        y : Measurement
            The state ``(q, qd)`` and the measured output ``X``, ``X_dot``.

        Returns
        -------
        ControlOutput
        """
        ...


#: ``factory(settings, model, reference, q_capture, max_condition)`` -> a controller.
Factory = Callable[..., ControllerProtocol]


class TaskSpaceLaw:
    """A built-in controller class: eq. 34 with the terms the subclass names, on planar and
    spatial robots alike (solve_ivp's METHODS is the model: the registry maps names to
    classes, built-in and user ones alike).

    Calling the class builds the law for the model's dimension
    (:class:`capture_ctrl.controller.Controller` or
    :class:`capture_ctrl.controller3d.SpatialController`, which register themselves in
    :attr:`implementations`); both read the terms through :meth:`terms`, the one place that
    interprets them. The law is the generated ``control_law``, so every subclass has a
    compiled form (the compiled loop; ``export-controller`` where :attr:`exportable`). A
    subclass of your own, registered with :func:`register_controller`, is a new variant
    with a compiled form too.

    Parameters
    ----------
    settings : ControllerSettings
    model : Model
        The controller's own model (nominal numbers).
    reference : Reference
    q_capture : array
    max_condition : float
    """

    name: ClassVar[str] = ""
    label: ClassVar[str] = ""
    color: ClassVar[str] = "C8"
    network: ClassVar[bool] = False  # the RFNN of eq. 18-22, 40
    mu: ClassVar[bool] = False  # the H-infinity term of eq. 38
    model: ClassVar[str] = "nominal"  # "nominal" (model_scale x), "true" (the exact model) or "frozen" (pd)
    compiled: ClassVar[bool] = True  # runs in the compiled loop
    exportable: ClassVar[bool] = True  # export-controller writes it (planar; in 3D every law)
    #: The law by dimension (filled by the modules of the two implementations).
    implementations: ClassVar[dict[int, Callable[..., Any]]] = {}

    def __new__(cls, settings, model, reference, q_capture, max_condition: float = 1e8):  # type: ignore[misc]
        law = registered(TaskSpaceLaw.implementations, model.dimension)
        return law(settings, model, reference, q_capture, max_condition, law=cls)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.model not in ("nominal", "true", "frozen"):
            raise TypeError(f"{cls.__name__}.model = {cls.model!r}: a law's model is 'nominal', 'true' or 'frozen'")

    @classmethod
    def terms(cls, settings) -> tuple[bool, bool, float, bool]:
        """``(use_rfnn, use_mu, scale, frozen)`` of the generated law under ``settings``.

        Parameters
        ----------
        settings : ControllerSettings
        """
        scale = 1.0 if cls.model == "true" else float(settings.model_scale)
        return cls.network, cls.mu, scale, cls.model == "frozen"


class RfnnHinf(TaskSpaceLaw):
    """Eq. 34: computed torque on the nominal model + the RFNN + the H-infinity term."""

    name, label, color, network, mu = "rfnn-hinf", "RFNN + H-infinity (eq. 34)", "C0", True, True


class NoCompensation(TaskSpaceLaw):
    """Eq. 34 without W^T Phi and mu (the paper's Figs. 10-14)."""

    name, label, color = "no-compensation", "no compensation (Figs. 10-14)", "C1"


class FrozenPD(TaskSpaceLaw):
    """``tau_bar = M_X_hat(capture) (K_p e + K_v e_dot)``: the task matrices frozen at the capture pose."""

    name, label, color, model, exportable = "pd", "PD, frozen task matrices", "C2", "frozen", False


class ComputedTorqueExact(TaskSpaceLaw):
    """Eq. 34 on the true model, no RFNN, no mu (the ideal baseline)."""

    name, label, color, model = "computed-torque-exact", "computed torque, true model", "C3", "true"


class MuOnly(TaskSpaceLaw):
    """Eq. 34 without W^T Phi."""

    name, label, color, mu = "mu-only", "H-infinity term only", "C4", True


class RfnnOnly(TaskSpaceLaw):
    """Eq. 34 without mu."""

    name, label, color, network = "rfnn-only", "RFNN only", "C5", True


@dataclass(frozen=True)
class ControllerKind:
    """One entry of the registry: a name, its class (None: free motion) and how it is drawn."""

    name: str
    label: str  # for tables and figures
    color: str  # matplotlib colour of its curves
    cls: Callable[..., Any] | None = None  # the controller class (or factory); None for "none"
    builtin: bool = False  # one of the package's own (BUILTIN), which cannot be replaced or removed

    @property
    def acts(self) -> bool:
        """False for free motion (no input)."""
        return self.cls is not None

    @property
    def law(self) -> type[TaskSpaceLaw] | None:
        """The class if it is a law of eq. 34 (built-in or a user's subclass), else None."""
        return self.cls if isinstance(self.cls, type) and issubclass(self.cls, TaskSpaceLaw) else None

    @property
    def compiled(self) -> bool:
        """Whether it has a compiled form (the compiled loop); a user's class other than a
        :class:`TaskSpaceLaw` runs in the Python loop."""
        return self.law is not None and self.law.compiled

    @property
    def exportable(self) -> bool:
        """Whether ``export-controller`` writes it (its law is the generated ``control_law``)."""
        return self.law is not None and self.law.exportable

    @property
    def factory(self) -> Factory | None:
        """A user's class or factory (None for the built-in ones)."""
        return None if self.builtin else self.cls

    # what a law of eq. 34 uses (False for other controllers)
    network = property(lambda self: self.law is not None and self.law.network)
    mu = property(lambda self: self.law is not None and self.law.mu)
    exact_model = property(lambda self: self.law is not None and self.law.model == "true")
    frozen_gains = property(lambda self: self.law is not None and self.law.model == "frozen")


_BUILTIN_CLASSES = (RfnnHinf, NoCompensation, FrozenPD, ComputedTorqueExact, MuOnly, RfnnOnly)
#: The built-in controllers, in the order of tables and figures (section III and baselines).
BUILTIN: tuple[ControllerKind, ...] = (
    *(ControllerKind(c.name, c.label, c.color, c, builtin=True) for c in _BUILTIN_CLASSES),
    ControllerKind("none", "none (free motion)", "C7", builtin=True),
)

_REGISTRY: dict[str, ControllerKind] = {k.name: k for k in BUILTIN}


def controller_names() -> tuple[str, ...]:
    """Every valid ``controller.name``: the built-in ones, then those registered."""
    return tuple(_REGISTRY)


def controller_color(name: str) -> str:
    """The matplotlib colour of a controller's curves (its kind's; "C9" for an unknown name).

    Parameters
    ----------
    name : str
    """
    return _REGISTRY[name].color if name in _REGISTRY else "C9"


def controller_kind(name: str) -> ControllerKind:
    """The kind of controller ``name``.

    Parameters
    ----------
    name : str
        A ``controller.name``.

    Raises
    ------
    ConfigError
        Not a built-in or registered controller (the closest name suggested).
    """
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown controller {name!r}, known: {', '.join(_REGISTRY)}"
                          f"{suggest(str(name), _REGISTRY)}") from None  # fmt: skip


def register_controller(name: str, factory: Factory, *, label: str | None = None,
                        color: str = "C8") -> ControllerKind:  # fmt: skip
    """Add a controller of your own under ``name`` (then usable as ``controller.name``).

    Parameters
    ----------
    name : str
        A new name (letters, digits, ``-`` and ``_``); a built-in name cannot be replaced.
    factory : callable
        ``factory(settings, model, reference, q_capture, max_condition)``, called once per
        run when the control starts, returning an object with ``step(t, y) ->
        ControlOutput`` (:class:`ControllerProtocol`). ``settings`` is the ``[controller]``
        table, ``model`` the controller's compiled model (nominal parameters), ``reference``
        the desired output ``X_d(t)``.
    label, color : str, optional
        For tables and figures.

    Returns
    -------
    ControllerKind

    Raises
    ------
    ConfigError
        A bad or built-in name, or a factory that is not callable.
    """
    if not isinstance(name, str) or not name or not name.replace("-", "").replace("_", "").isalnum():
        raise ConfigError(f"a controller name is a word of letters, digits, - and _, got {name!r}")
    if name in _REGISTRY and _REGISTRY[name].builtin:
        raise ConfigError(f"controller {name!r} is built in; register yours under another name")
    if not callable(factory):
        raise ConfigError(f"the factory of controller {name!r} must be callable, got {type(factory).__name__}")
    own = vars(factory) if isinstance(factory, type) else {}  # a class's own label and colour, not inherited ones
    kind = ControllerKind(name, label or own.get("label") or name, own.get("color", color) if color == "C8" else color,
                          factory)  # fmt: skip
    _REGISTRY[name] = kind
    return kind


def law_of(name: str) -> type[TaskSpaceLaw]:
    """The :class:`TaskSpaceLaw` class of controller ``name`` (a built-in one or a user's subclass).

    Parameters
    ----------
    name : str

    Raises
    ------
    ConfigError
        An unknown name, or a controller that is not a law of eq. 34.
    """
    law = controller_kind(name).law
    if law is None:
        raise ConfigError(f"controller {name!r} is not a law of eq. 34 (a TaskSpaceLaw subclass)")
    return law


def make_controller(settings, model, reference, q_capture, max_condition: float = 1e8):
    """The controller named by ``settings.name`` on ``model`` (planar or spatial), or None
    for ``none``: its class called as every registered class is.

    Parameters
    ----------
    settings : ControllerSettings
        The ``[controller]`` table.
    model : Model
        The controller's own model.
    reference : Reference
        Desired output ``X_d(t)``.
    q_capture : array
        Capture pose.
    max_condition : float
        Largest accepted condition number.
    """
    kind = controller_kind(settings.name)
    return None if kind.cls is None else kind.cls(settings, model, reference, q_capture, max_condition)


def unregister_controller(name: str) -> None:
    """Remove a registered user controller (built-in ones stay).

    Parameters
    ----------
    name : str
    """
    if name in _REGISTRY and not _REGISTRY[name].builtin:
        del _REGISTRY[name]


def user_kinds() -> tuple[ControllerKind, ...]:
    """The registered user controllers (shipped with the runs of a sweep to its workers)."""
    return tuple(k for k in _REGISTRY.values() if not k.builtin)
