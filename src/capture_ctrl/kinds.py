"""The registry of controller kinds: what each built-in controller uses, and user controllers.

Every part that treats controllers differently (the simulator, the export, plots and the
report) reads a :class:`ControllerKind` from here instead of testing names. A user adds a
controller of their own with :func:`register_controller`; it is then a valid
``controller.name`` for ``simulate``, ``compare`` and ``sweep``. Its factory returns an
object with the :class:`Controller protocol <ControllerProtocol>`: ``step(t, y)`` returning a
:class:`~capture_ctrl.controller.ControlOutput`. See docs/controller.md for an example.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from .errors import ConfigError, suggest

__all__ = ["BUILTIN", "ControllerKind", "ControllerProtocol", "controller_color", "controller_kind", "controller_names",
           "register_controller", "unregister_controller", "user_kinds"]  # fmt: skip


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


@dataclass(frozen=True)
class ControllerKind:
    """One controller kind and what it uses."""

    name: str
    label: str  # for tables and figures
    color: str  # matplotlib colour of its curves
    acts: bool = True  # False: free motion (no input)
    network: bool = False  # the RFNN of eq. 18-22, 40
    mu: bool = False  # the H-infinity term of eq. 38
    exact_model: bool = False  # the true model instead of the nominal one
    frozen_gains: bool = False  # the model's matrices frozen at the capture pose (pd)
    exportable: bool = False  # its law is the generated control_law (export-controller)
    factory: Factory | None = None  # a user controller; None for the built-in law

    @property
    def builtin(self) -> bool:
        """Whether this is one of the package's own controllers."""
        return self.factory is None


#: The built-in controllers, in the order of tables and figures (section III and baselines).
BUILTIN: tuple[ControllerKind, ...] = (
    ControllerKind("rfnn-hinf", "RFNN + H-infinity (eq. 34)", "C0", network=True, mu=True, exportable=True),
    ControllerKind("no-compensation", "no compensation (Figs. 10-14)", "C1", exportable=True),
    ControllerKind("pd", "PD, frozen task matrices", "C2", frozen_gains=True),
    ControllerKind("computed-torque-exact", "computed torque, true model", "C3", exact_model=True, exportable=True),
    ControllerKind("mu-only", "H-infinity term only", "C4", mu=True, exportable=True),
    ControllerKind("rfnn-only", "RFNN only", "C5", network=True, exportable=True),
    ControllerKind("none", "none (free motion)", "C7", acts=False),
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
    kind = ControllerKind(name, label or name, color, factory=factory)
    _REGISTRY[name] = kind
    return kind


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
