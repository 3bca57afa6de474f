"""capture_ctrl: dynamics and control of a dual-arm space robot capturing a spinning target.

Implements Cheng & Chen, IEEE/CAA JAS 7(5) 2020, with the conventions of docs/model.md.

>>> import capture_ctrl as cc
>>> model = cc.load_model(cc.Params.paper())   # builds the compiled dynamics once
>>> model.M(q)                                   # (9, 9)
>>> r = cc.simulate(cc.Config.preset("corrected"), check=False)
>>> r.status, r.message                          # "complete", or why it stopped
"""

from . import kinds, robot3d, urdf  # noqa: F401  # the spatial kind of Robot and the URDF reader register themselves
from ._version import __version__
from .config import PRESETS, Config, load_config
from .errors import (
    CampaignIncomplete,
    CaptureCtrlError,
    ClosureError,
    CodegenError,
    ConfigError,
    DivergenceError,
    Interrupted,
    LimitError,
    RiccatiError,
    SimulationError,
    SingularConfigurationError,
    UnreachablePoseError,
)
from .model import Model, load_model
from .params import Params
from .results import SimResult
from .robot import Arm, Grip, Link, Robot
from .simulate import simulate

__all__ = [
    "kinds",
    "CampaignIncomplete",
    "CaptureCtrlError",
    "ClosureError",
    "CodegenError",
    "Config",
    "ConfigError",
    "DivergenceError",
    "Interrupted",
    "LimitError",
    "Model",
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
    "UnreachablePoseError",
    "__version__",
    "load_config",
    "load_model",
    "simulate",
]
