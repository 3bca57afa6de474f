"""capture_ctrl: dynamics and control of a dual-arm space robot capturing a spinning target.

Implements Cheng & Chen, IEEE/CAA JAS 7(5) 2020, with the conventions of docs/model.md.

>>> import capture_ctrl as cc
>>> model = cc.load_model(cc.Params.paper())   # builds the compiled dynamics once
>>> model.M(q)                                   # (9, 9)
"""

from importlib.metadata import PackageNotFoundError, version

from .config import Config, PRESETS, load_config
from .errors import (
    CaptureCtrlError,
    CodegenError,
    ConfigError,
    DivergenceError,
    RiccatiError,
    SimulationError,
    SingularConfigurationError,
    UnreachablePoseError,
)
from .model import Model, load_model
from .params import Params

try:
    __version__ = version("capture_ctrl")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = [
    "CaptureCtrlError",
    "CodegenError",
    "Config",
    "ConfigError",
    "DivergenceError",
    "Model",
    "PRESETS",
    "Params",
    "RiccatiError",
    "SimulationError",
    "SingularConfigurationError",
    "UnreachablePoseError",
    "__version__",
    "load_config",
    "load_model",
]
