"""capture_ctrl: dynamics and control of a dual-arm space robot capturing a spinning target.

Implements Cheng & Chen, IEEE/CAA JAS 7(5) 2020, with the conventions of docs/model.md.

>>> import capture_ctrl as cc
>>> model = cc.load_model(cc.Params.paper())   # builds the compiled dynamics once
>>> model.M(q)                                   # (9, 9)
>>> r = cc.simulate(cc.Config.preset("corrected"), check=False)
>>> r.status, r.message                          # "complete", or why it stopped

The package imports its modules when a name is first used (PEP 562), so the command line's
``--help`` and ``--version`` start without NumPy; :mod:`capture_ctrl._plugins` loads the
built-in kinds (spatial robots, the URDF reader, both controllers) with the first of them.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING, Any

from ._version import __version__
from .errors import (
    CampaignIncomplete,
    CaptureCtrlError,
    CaptureMissedError,
    ClosureError,
    CodegenError,
    ConfigError,
    DivergenceError,
    Interrupted,
    LimitError,
    PlanError,
    RiccatiError,
    SimulationError,
    SingularConfigurationError,
    UnreachablePoseError,
)

if TYPE_CHECKING:
    from . import kinds
    from .config import PRESETS, Config, load_config
    from .model import Model, load_model
    from .params import Params
    from .plan import CapturePlan, plan_capture
    from .predict import TargetMotion, predict_target
    from .results import SimResult
    from .robot import Arm, Grip, Link, Robot
    from .simulate import simulate

#: Each lazily imported name and its module.
_LAZY = {"kinds": "", "PRESETS": "config", "Config": "config", "load_config": "config", "Model": "model",
         "load_model": "model", "Params": "params", "plan_capture": "plan",
         "CapturePlan": "plan", "predict_target": "predict",
         "TargetMotion": "predict", "SimResult": "results", "Arm": "robot", "Grip": "robot",
         "Link": "robot", "Robot": "robot", "simulate": "simulate"}  # fmt: skip

__all__ = [
    "kinds",
    "CampaignIncomplete",
    "CaptureCtrlError",
    "CaptureMissedError",
    "CapturePlan",
    "ClosureError",
    "CodegenError",
    "Config",
    "ConfigError",
    "DivergenceError",
    "Interrupted",
    "LimitError",
    "Model",
    "PlanError",
    "PRESETS",
    "Arm",
    "Grip",
    "Link",
    "Params",
    "Robot",
    "RiccatiError",
    "SimResult",
    "SimulationError",
    "SingularConfigurationError",
    "TargetMotion",
    "UnreachablePoseError",
    "__version__",
    "load_config",
    "load_model",
    "plan_capture",
    "predict_target",
    "simulate",
]


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module 'capture_ctrl' has no attribute {name!r}")
    from ._plugins import load_builtins

    load_builtins()
    where = _LAZY[name]
    value = importlib.import_module(f"{__name__}.{where or name}")
    if where:
        value = getattr(value, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package's module: ``cc.simulate`` stays the function when its module
    ``capture_ctrl.simulate`` is imported (the import system binds a submodule to the
    package's attribute of its name)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "simulate" and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
