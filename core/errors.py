"""The root of the project's exception family (a leaf module: it imports nothing).

:class:`CaptureCtrlError` is the base of every error raised on purpose by the code
generator and the runtime; ``capture_ctrl.errors`` re-exports both classes and adds the
runtime's own.
"""

from __future__ import annotations

__all__ = ["CaptureCtrlError", "CodegenError"]


class CaptureCtrlError(Exception):
    """Base of every error raised by capture_ctrl on purpose."""


class CodegenError(CaptureCtrlError, RuntimeError):
    """Code generation or compilation failed, or the build cache is unusable."""
