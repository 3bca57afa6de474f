"""ctypes bindings of the generated library, with preallocated buffers.

Calling a CasADi function through its Python wrapper costs tens of microseconds; the
same C function through ctypes with buffers allocated once costs about one. Each
:class:`CompiledFunction` owns its buffers, so one instance must not be shared between
threads (processes are fine).
"""

from __future__ import annotations

import ctypes
import json
import pathlib
from dataclasses import dataclass

import numpy as np

from capture_ctrl_codegen.build import MANIFEST, CodegenError, sha256_file

_c_ll = ctypes.c_longlong
_ptr = ctypes.c_void_p


class CompiledFunction:
    """One generated function. ``f(*inputs)`` returns fresh arrays (a tuple when it has
    several outputs); :meth:`into` returns the internal output buffers (no copy)."""

    def __init__(self, lib: ctypes.CDLL, symbol: str, spec: dict):
        self.name = symbol
        self.in_names = [n for n, _ in spec["inputs"]]
        self.out_names = [n for n, _ in spec["outputs"]]
        self.in_shapes = [tuple(s) for _, s in spec["inputs"]]
        self.out_shapes = [tuple(s) for _, s in spec["outputs"]]
        self._fn = getattr(lib, symbol)
        self._fn.argtypes = [_ptr, _ptr, _ptr, _ptr, ctypes.c_int]
        self._fn.restype = ctypes.c_int
        work = getattr(lib, symbol + "_work")
        sz = [_c_ll() for _ in range(4)]
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise CodegenError(f"{symbol}_work failed")
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in sz)
        self._in = [np.zeros(int(np.prod(s))) for s in self.in_shapes]
        self._out = [np.zeros(int(np.prod(s))) for s in self.out_shapes]
        # Column vectors come back 1-D; matrices column-major, as CasADi stores them.
        self.outputs = [b if s[1] == 1 else b.reshape(s, order="F") for b, s in zip(self._out, self.out_shapes)]
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        arg = [b.ctypes.data for b in self._in] + [None] * (n_arg - len(self._in))
        res = [b.ctypes.data for b in self._out] + [None] * (n_res - len(self._out))
        self._arg = (_ptr * max(n_arg, 1))(*arg)
        self._res = (_ptr * max(n_res, 1))(*res)
        self._args = (self._arg, self._res, self._iw.ctypes.data, self._w.ctypes.data, 0)

    def into(self, *inputs) -> list[np.ndarray]:
        """Evaluate; the returned arrays are overwritten by the next call."""
        for buf, x in zip(self._in, inputs):
            buf[:] = x
        if self._fn(*self._args) != 0:
            raise ArithmeticError(f"generated function {self.name} reported an error")
        return self.outputs

    def __call__(self, *inputs):
        if len(inputs) != len(self._in):
            raise TypeError(f"{self.name} takes {len(self._in)} inputs ({', '.join(self.in_names)}), got {len(inputs)}")
        for x, name, shape in zip(inputs, self.in_names, self.in_shapes):
            a = np.asarray(x, dtype=float)
            if a.size != int(np.prod(shape)):
                raise ValueError(
                    f"{self.name}: input {name} must have {int(np.prod(shape))} entries, got shape {a.shape}"
                )
        out = [o.copy() for o in self.into(*[np.ravel(x) for x in inputs])]
        return out[0] if len(out) == 1 else tuple(out)


@dataclass(frozen=True)
class Library:
    """A loaded, verified build: its manifest and its C handle."""

    directory: pathlib.Path
    manifest: dict
    handle: ctypes.CDLL

    @property
    def hash(self) -> str:
        return self.manifest["hash"]

    def function(self, name: str) -> CompiledFunction:
        spec = self.manifest["functions"][name]
        return CompiledFunction(self.handle, self.manifest["symbol_prefix"] + name, spec)

    def raw(self, symbol: str):
        return getattr(self.handle, symbol)


_LOADED: dict[tuple[str, str], Library] = {}


def open_library(directory: pathlib.Path, digest: str) -> Library:
    """Load the build in ``directory`` after checking its manifest and SHA-256."""
    key = (str(directory), digest)
    if key in _LOADED:
        return _LOADED[key]
    try:
        manifest = json.loads((directory / MANIFEST).read_text())
    except (OSError, ValueError) as exc:
        raise CodegenError(f"{directory / MANIFEST} is unreadable ({exc}); run `make generate`") from None
    lib_path = (directory / manifest["library"]).resolve()
    if lib_path.parent != directory.resolve():
        raise CodegenError(f"manifest points outside the build cache: {lib_path}")
    if manifest.get("hash") != digest or sha256_file(lib_path) != manifest.get("library_sha256"):
        raise CodegenError(f"{lib_path} does not match its manifest; run `make generate`")
    lib = Library(directory=directory, manifest=manifest, handle=ctypes.CDLL(str(lib_path)))
    _LOADED[key] = lib
    return lib
