"""capture_ctrl_codegen: the derivation and code generation of capture_ctrl's dynamics.

Stages: :func:`generate` (``derive``: SymPy primitives -> ``composites``: closed-chain
formulas -> ``emit``: CasADi SX -> C sources), :func:`build` (C compiler -> library and
``manifest.json``), :func:`load` (check and open, no compiler). :func:`ensure_built`
chains them, skipping what is valid. Run ``python -m capture_ctrl_codegen`` (or
``make generate``).
"""

from .errors import CaptureCtrlError, CodegenError
from .loader import Library, load
from .pipeline import BuildResult, build, default_cache_dir, ensure_built, generate

__all__ = ["BuildResult", "CaptureCtrlError", "CodegenError", "Library", "build", "default_cache_dir",
           "ensure_built", "generate", "load"]  # fmt: skip
