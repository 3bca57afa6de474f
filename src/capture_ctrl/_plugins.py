"""The built-in kinds that register themselves in the package's registries.

``Robot.kinds`` and ``Model.kinds`` (by dimension), ``Robot.readers`` (``"urdf"``) and
``TaskSpaceLaw.implementations`` are filled by the modules below as they are imported. The
package imports its modules lazily (``capture_ctrl.__init__``), so a registry that misses a
key calls :func:`load_builtins` before it answers: the registries are complete however the
package was entered (``import capture_ctrl``, ``from capture_ctrl.robot import Robot``).
The modules are named, not imported, here, so the registry's module does not import the
modules that register in it (no import cycle).
"""

from __future__ import annotations

import importlib

__all__ = ["BUILTIN_MODULES", "load_builtins", "registered"]

#: The modules that register a built-in kind.
BUILTIN_MODULES = ("capture_ctrl.robot3d", "capture_ctrl.urdf", "capture_ctrl.model", "capture_ctrl.spatial",
                   "capture_ctrl.controller", "capture_ctrl.controller3d")  # fmt: skip

_loaded = False


def load_builtins() -> None:
    """Import every module of :data:`BUILTIN_MODULES` (once)."""
    global _loaded
    if not _loaded:
        _loaded = True
        for name in BUILTIN_MODULES:
            importlib.import_module(name)


def registered(registry: dict, key):
    """``registry[key]``, the built-in kinds loaded first when it is missing.

    Parameters
    ----------
    registry : dict
        One of the registries of the module docstring.
    key : object
        A dimension or a reader's name.
    """
    if key not in registry:
        load_builtins()
    return registry[key]
