"""The exception family. Every message says what was expected and what was found."""

from __future__ import annotations

import difflib

from capture_ctrl_core.errors import CaptureCtrlError, CodegenError

__all__ = [
    "CampaignIncomplete",
    "CaptureCtrlError",
    "CaptureMissedError",
    "ClosureError",
    "CodegenError",
    "ConfigError",
    "DivergenceError",
    "Interrupted",
    "LimitError",
    "PlanError",
    "RiccatiError",
    "SimulationError",
    "SingularConfigurationError",
    "UnreachablePoseError",
    "suggest",
]


def suggest(word: str, known) -> str:
    """`` (did you mean 'x'?)`` for the closest known name (case-insensitive), or ''.

    Parameters
    ----------
    word : str
        What was given.
    known : iterable of str
        The valid names.
    """
    known = [str(k) for k in known]
    lower = {k.lower(): k for k in known}
    close = difflib.get_close_matches(str(word).lower(), list(lower), n=1, cutoff=0.5)
    return f" (did you mean {lower[close[0]]!r}?)" if close else ""


class ConfigError(CaptureCtrlError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""


class UnreachablePoseError(CaptureCtrlError, ValueError):
    """An arm cannot reach its touch point (out of reach, or exactly stretched)."""


class PlanError(CaptureCtrlError, RuntimeError):
    """A capture plan could not be found (IPOPT's status, and the bounds active at its end)."""


class RiccatiError(CaptureCtrlError, ValueError):
    """The H-infinity Riccati equation (paper eq. 39) has no positive definite solution."""


class SimulationError(CaptureCtrlError, RuntimeError):
    """A run stopped before its end (integrator failure, singularity, divergence).

    Parameters
    ----------
    message : str
        Why the run stopped, with the time.
    result : SimResult, optional
        The partial run.

    Attributes
    ----------
    result : SimResult or None
        The trajectory up to the stop, marked incomplete, when the run had started.
    """

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class CampaignIncomplete(CaptureCtrlError, RuntimeError):
    """Runs of a campaign were lost to the infrastructure (a scheduler or every worker
    gone, a cancelled or killed task). Nothing is stored for them, so a rerun computes them;
    what finished is kept."""


class Interrupted(KeyboardInterrupt):
    """A run was stopped by SIGINT or SIGTERM; ``result`` holds it up to that point.

    A ``KeyboardInterrupt``, so code that does not know it still stops.

    Parameters
    ----------
    signum : int
        The signal.
    result : SimResult, optional
        The partial run.

    Attributes
    ----------
    signum : int
        The signal (``signal.SIGINT`` or ``signal.SIGTERM``).
    result : SimResult or None
        The partial trajectory, marked incomplete.
    """

    def __init__(self, signum: int, result=None):
        super().__init__(f"interrupted by signal {signum}")
        self.signum = signum
        self.result = result


class SingularConfigurationError(SimulationError, ArithmeticError):
    """G_R, J_lL, J_0 or M_bar is singular or ill-conditioned at the current state."""


class DivergenceError(SimulationError):
    """The state became non-finite or left its configured bounds."""


class ClosureError(DivergenceError):
    """The weld residual exceeded ``simulation.max_closure``: the chain came apart."""


class CaptureMissedError(SimulationError):
    """A planned approach ended with a gripping hand farther from its grip than
    ``plan.capture_radius`` (``simulate --plan``)."""


class LimitError(SimulationError):
    """A joint crossed a limit of its description and ``simulation.limits = "stop"``."""
