"""The exception family. Every message says what was expected and what was found."""

from __future__ import annotations

from capture_ctrl_codegen import CodegenError

__all__ = [
    "CaptureCtrlError",
    "CodegenError",
    "ConfigError",
    "DivergenceError",
    "RiccatiError",
    "SimulationError",
    "SingularConfigurationError",
    "UnreachablePoseError",
]


class CaptureCtrlError(Exception):
    """Base of every error raised by capture_ctrl on purpose."""


class ConfigError(CaptureCtrlError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


class UnreachablePoseError(CaptureCtrlError, ValueError):
    """An arm cannot reach its touch point (out of reach, or exactly stretched)."""


class RiccatiError(CaptureCtrlError, ValueError):
    """The H-infinity Riccati equation (paper eq. 39) has no positive definite solution."""


class SimulationError(CaptureCtrlError, RuntimeError):
    """A run stopped before its end (integrator failure, singularity, divergence)."""


class SingularConfigurationError(SimulationError, ArithmeticError):
    """G_R, J_lL, J_0 or M_bar is singular or ill-conditioned at the current state."""


class DivergenceError(SimulationError):
    """The state became non-finite or left its configured bounds."""
