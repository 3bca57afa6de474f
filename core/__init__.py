"""capture_ctrl_core: what the code generator and the runtime share.

The robot's :mod:`~capture_ctrl_core.structure` (arms, links, grips: what selects a
library), the packed-vector :mod:`~capture_ctrl_core.layout`, the error family
(:mod:`~capture_ctrl_core.errors`), atomic file writes (:mod:`~capture_ctrl_core.fsutil`),
the build :mod:`~capture_ctrl_core.manifest` and key, the :mod:`~capture_ctrl_core.loader`
that checks and opens a built library, the cache location (:func:`default_cache_dir`),
the hand-written C kernels (:data:`KERNELS`) and the fast-call extension's source
(:data:`FASTCALL_SOURCE`). It imports neither SymPy nor CasADi: the
pipeline (``capture_ctrl_codegen``) writes what this package reads, and the runtime
(``capture_ctrl``) reads it without the pipeline's internals.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import CaptureCtrlError, CodegenError

if TYPE_CHECKING:  # the structure (hashlib, json) is imported where it is used
    from .structure import Structure

__all__ = ["FASTCALL_SOURCE", "KERNELS", "CaptureCtrlError", "CodegenError", "cache_root", "default_cache_dir"]

HERE = Path(__file__).resolve().parent
#: The hand-written C kernels: compiled into every model library, copied by the export.
KERNELS = HERE / "kernels"
#: The CPython extension that calls a generated function on arrays in place (capture_ctrl._ffi).
FASTCALL_SOURCE = HERE / "fastcall.c"


def cache_root() -> Path:
    """The folder of every build: ``$CAPTURE_CTRL_CACHE`` if set; else ``generated/`` of a
    source checkout; else the platform's user cache folder (platformdirs:
    ``$XDG_CACHE_HOME/capture_ctrl``, by default ``~/.cache/capture_ctrl`` on Linux)."""
    env = os.environ.get("CAPTURE_CTRL_CACHE")
    checkout = HERE.parent / "generated"
    if env:
        return Path(env).expanduser().resolve()
    if checkout.is_dir() and os.access(checkout, os.W_OK):
        return checkout
    from platformdirs import user_cache_dir

    return Path(user_cache_dir("capture_ctrl", appauthor=False))


def default_cache_dir(structure: Structure | None = None) -> Path:
    """Where the library of ``structure`` is built and looked for: ``<root>/<slug>``
    (:func:`cache_root`). Each structure has a folder of its own (``3g-3g`` for the paper's
    robot), so that libraries of several robots are cached side by side.

    Parameters
    ----------
    structure : Structure
        The robot's structure (default: the paper's).
    """
    if structure is None:
        from .structure import PAPER

        structure = PAPER
    return cache_root() / structure.slug
