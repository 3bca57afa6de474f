"""Build and load the fast-call extension (``core/fastcall.c``) for the running Python.

It is compiled once per source, Python ABI and compiler into ``<cache root>/_fastcall/``
(:func:`capture_ctrl_core.cache_root`), as ``capture_ctrl_fastcall.<key><EXT_SUFFIX>`` with
a ``.sha256`` beside it; a file whose hash does not match (edited, truncated) is rebuilt,
never imported. Needs the Python headers (``Python.h``) besides the C compiler; the
runtime falls back to ctypes where either is missing (:mod:`capture_ctrl._ffi`).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import sysconfig
import tempfile
from pathlib import Path
from types import ModuleType

from capture_ctrl_core import FASTCALL_SOURCE, cache_root
from capture_ctrl_core import manifest as mf
from capture_ctrl_core.errors import CodegenError
from capture_ctrl_core.fsutil import atomic_write

MODULE = "capture_ctrl_fastcall"
CFLAGS = ("-O2", "-fPIC", "-shared", "-std=c99", "-pipe")


def _key(source: bytes, cc: str, include: str) -> str:
    parts = [source, repr(CFLAGS).encode(), cc.encode(), include.encode(), sys.version.encode(),
             str(sysconfig.get_config_var("EXT_SUFFIX")).encode()]  # fmt: skip
    return hashlib.sha256(b"\0".join(parts)).hexdigest()[:16]


def _import(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(MODULE, path)
    if spec is None or spec.loader is None:
        raise CodegenError(f"{path} is not an extension module")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _intact(path: Path) -> bool:
    sidecar = path.with_name(path.name + ".sha256")
    try:
        return sidecar.read_text().strip() == mf.sha256_file(path)
    except OSError:
        return False


def ensure_fastcall() -> ModuleType:
    """The fast-call module for this Python, built if missing or not intact.

    Returns
    -------
    module
        With the type ``Function`` (see core/fastcall.c).

    Raises
    ------
    CodegenError
        No compiler, no Python headers, or a compiler error.
    """
    from .pipeline import _run, find_compiler

    source = FASTCALL_SOURCE.read_bytes()
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise CodegenError(f"no Python headers (Python.h) in {include}")
    cc = find_compiler()
    directory = cache_root() / "_fastcall"
    path = directory / f"{MODULE}.{_key(source, cc, include)}{sysconfig.get_config_var('EXT_SUFFIX')}"
    if path.is_file() and _intact(path):
        return _import(path)
    from filelock import FileLock  # a build only (20 ms to import)

    directory.mkdir(parents=True, exist_ok=True)
    with FileLock(str(directory / ".build.lock")):
        if not (path.is_file() and _intact(path)):
            fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{MODULE}.", suffix=".so.tmp")
            os.close(fd)
            try:
                _run([cc, *CFLAGS, f"-I{include}", str(FASTCALL_SOURCE), "-o", tmp])
                atomic_write(path.with_name(path.name + ".sha256"), mf.sha256_file(Path(tmp)) + "\n")
                os.replace(tmp, path)
            finally:
                Path(tmp).unlink(missing_ok=True)
    return _import(path)
