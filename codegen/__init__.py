"""capture_ctrl_codegen: the derivation and code generation of capture_ctrl's dynamics.

Stages: :func:`generate` (``derive``: SymPy primitives -> ``composites``: closed-chain
formulas -> ``emit``: CasADi SX -> C sources), :func:`build` (C compiler -> library and
``manifest.json``), ``capture_ctrl_core.loader.load`` (check and open, no compiler). :func:`ensure_built`
chains them, skipping what is valid. :func:`ensure_fastcall` builds the runtime's
fast-call extension for the running Python. Run ``python -m capture_ctrl_codegen`` (or
``make generate``).
"""

from .fastcall import ensure_fastcall
from .pipeline import BuildResult, build, ensure_built, find_compiler, generate

__all__ = ["BuildResult", "build", "ensure_built", "ensure_fastcall", "find_compiler", "free_floating", "generate"]


def free_floating(st, p):
    """The robot before the capture as CasADi functions (:func:`planning.free_floating` of
    a planar structure, :func:`planning.spatial_free_floating` of a spatial one; SymPy and
    CasADi imported on this call).

    Parameters
    ----------
    st : Structure
    p : (n_p,) array
        Its parameter vector.
    """
    from . import planning

    return (planning.spatial_free_floating if st.spatial else planning.free_floating)(st, p)
