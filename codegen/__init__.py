"""capture_ctrl_codegen: the derivation and code generation of capture_ctrl's dynamics.

``derive`` (SymPy primitives) -> ``composites`` (closed-chain formulas, CasADi or NumPy)
-> ``emit`` (CasADi SX -> C) -> ``build`` (cache, compile, manifest).
Run ``python -m capture_ctrl_codegen`` (or ``make generate``) to build.
"""

from .build import CodegenError, default_cache_dir, ensure_built

__all__ = ["CodegenError", "default_cache_dir", "ensure_built"]
