"""Calls of the generated library's functions, with buffers allocated once.

Calling a CasADi function through its Python wrapper costs tens of microseconds. Here a
:class:`CompiledFunction` calls the C function through one of two bridges, with the same
results (tested):

- **fast-call** (the default): the CPython extension ``core/fastcall.c``, built once per
  Python (:func:`capture_ctrl_codegen.ensure_fastcall`). The C function reads the caller's
  arrays in place; a call costs about 0.3 us beyond its arithmetic.
- **ctypes**, where the extension cannot be built (no Python headers) or
  ``CAPTURE_CTRL_FASTCALL=0``: inputs are copied into buffers, about 1.3 us a call; the
  arguments are ctypes objects made once (no ``argtypes``), and an input passed as the
  same read-only array as in the previous call is not copied again (the models'
  parameter vectors are read-only for that reason).

Each instance owns its output buffers, so one must not be shared between threads
(processes are fine). Buffers are sized from the manifest, whose every port
:func:`capture_ctrl_core.loader.load` has checked against the library itself.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import math
import os
from collections.abc import Callable
from types import ModuleType

import numpy as np

from capture_ctrl_core.errors import CodegenError
from capture_ctrl_core.loader import Library

__all__ = ["CompiledFunction", "Library", "bridge"]

#: Inputs that hold a robot's numbers, not a state.
PARAMETER_INPUTS = ("p", "c")
_c_ll = ctypes.c_longlong
_ptr = ctypes.c_void_p


@functools.cache
def _fastcall() -> ModuleType | None:
    if os.environ.get("CAPTURE_CTRL_FASTCALL", "1") == "0":
        return None
    try:
        from capture_ctrl_codegen import ensure_fastcall

        return ensure_fastcall()
    except (CodegenError, ImportError, OSError) as exc:
        logging.getLogger("capture_ctrl.build").info("calling the compiled functions through ctypes: %s", exc)
        return None


def bridge() -> str:
    """``"fast-call"`` or ``"ctypes"``: how this process calls the compiled functions."""
    return "ctypes" if _fastcall() is None else "fast-call"


def _contiguous(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


class CompiledFunction:
    """One generated function.

    ``f(*inputs)`` returns fresh arrays (a tuple when it has several outputs);
    ``into(*inputs)`` returns the internal output buffers (no copy, overwritten by the next
    call) and ``into_finite(*inputs)`` does the same after checking that every input entry
    is finite (ValueError naming the input otherwise).

    Parameters
    ----------
    library : Library
        The loaded, verified library.
    name : str
        The function's name without the symbol prefix (a key of the manifest's
        ``functions``).
    """

    into: Callable[..., list[np.ndarray]]
    into_finite: Callable[..., list[np.ndarray]]

    def __init__(self, library: Library, name: str):
        spec = library.manifest["functions"][name]
        symbol = library.manifest["symbol_prefix"] + name
        self.name, self.function = symbol, name  # messages name the function as the manifest does
        self.in_names = [n for n, _ in spec["inputs"]]
        self.out_names = [n for n, _ in spec["outputs"]]
        self.in_shapes = [tuple(s) for _, s in spec["inputs"]]
        self.out_shapes = [tuple(s) for _, s in spec["outputs"]]
        self._fn = library.symbol(symbol)
        self._fn.restype = ctypes.c_int  # the arguments are ctypes objects already (see the module's docstring)
        work = library.symbol(symbol + "_work")
        sz = [_c_ll() for _ in range(4)]
        if work(*[ctypes.byref(s) for s in sz]) != 0:
            raise CodegenError(f"{symbol}_work failed")
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in sz)
        self._n_arg, self._n_res = max(n_arg, 1), max(n_res, 1)
        self._native: tuple | None = None
        self._in = [np.zeros(math.prod(s)) for s in self.in_shapes]
        self._out = [np.zeros(math.prod(s)) for s in self.out_shapes]
        in_at, out_at = [b.ctypes.data for b in self._in], [b.ctypes.data for b in self._out]  # read once (slow)
        # Column vectors come back 1-D; matrices column-major, as CasADi stores them.
        self.outputs = [b if s[1] == 1 else b.reshape(s, order="F") for b, s in zip(self._out, self.out_shapes)]
        self._iw = np.zeros(max(n_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(n_w, 1))
        arg = in_at + [None] * (n_arg - len(self._in))
        res = out_at + [None] * (n_res - len(self._out))
        self._arg = (_ptr * max(n_arg, 1))(*arg)
        self._res = (_ptr * max(n_res, 1))(*res)
        self._args = (self._arg, self._res, _ptr(self._iw.ctypes.data), _ptr(self._w.ctypes.data), ctypes.c_int(0))
        self._held: list = [None] * len(self._in)  # read-only inputs already in their buffers
        #: What into_finite checks: not the parameters (p, or c = prepare(p)), checked when the robot was read.
        self._checked = tuple(n not in PARAMETER_INPUTS for n in self.in_names)
        fast = _fastcall()
        if fast is None:
            self.into, self.into_finite = self._into_ctypes, self._into_finite_ctypes
        else:
            address = ctypes.cast(self._fn, _ptr).value
            self._fast = fast.Function(name, tuple(self.in_names), self._checked, address,
                                       tuple(b.size for b in self._in), tuple(in_at), max(n_arg, 1),
                                       tuple(b.size for b in self._out), tuple(out_at),
                                       max(n_res, 1), self._iw.ctypes.data, self._w.ctypes.data, self.outputs,
                                       _contiguous, (self._in, self._out, self._iw, self._w))  # fmt: skip
            self.into, self.into_finite = self._fast.into, self._fast.into_finite

    def _into_ctypes(self, *inputs) -> list[np.ndarray]:
        if len(inputs) != len(self._in):
            raise TypeError(f"{self.function} takes {len(self._in)} inputs, got {len(inputs)}")
        held = self._held
        for i, x in enumerate(inputs):
            if x is not held[i]:
                buf = self._in[i]
                a = np.asarray(x, dtype=float)
                if a.size != buf.size:
                    raise ValueError(
                        f"{self.function}: input {self.in_names[i]} must have {buf.size} entries, got {a.size}"
                    )
                buf[:] = a.ravel()
                held[i] = x if isinstance(x, np.ndarray) and not x.flags.writeable else None
        if self._fn(*self._args) != 0:
            raise ArithmeticError(f"generated function {self.function} reported an error")
        return self.outputs

    def _into_finite_ctypes(self, *inputs) -> list[np.ndarray]:
        for x, name, checked in zip(inputs, self.in_names, self._checked):
            if not checked:
                continue
            a = np.asarray(x, dtype=float)
            if not np.all(np.isfinite(a)):
                k = int(np.flatnonzero(~np.isfinite(a.ravel()))[0])
                raise ValueError(f"{self.function}: input {name} must be finite (entry {k} is {float(a.ravel()[k])!r})")
        return self._into_ctypes(*inputs)

    def native(self) -> tuple[int, int, int, int, int]:
        """For a caller in C (core/kernels/loop.c): the function's address, an array of
        its ``arg`` pointers (set by the caller), its ``res`` pointers (to this wrapper's
        output buffers) and its work buffers, as addresses. Made once; kept alive here."""
        if self._native is None:
            arg = (_ptr * self._n_arg)()
            res = (_ptr * self._n_res)(*[b.ctypes.data for b in self._out])
            address = ctypes.cast(self._fn, _ptr).value or 0
            self._native = (address, arg, res)
        address, arg, res = self._native
        return address, ctypes.addressof(arg), ctypes.addressof(res), self._iw.ctypes.data, self._w.ctypes.data

    def __call__(self, *inputs):
        out = [o.copy() for o in self.into(*inputs)]
        return out[0] if len(out) == 1 else tuple(out)
