"""ctypes bindings of the generated library, with preallocated buffers.

Calling a CasADi function through its Python wrapper costs tens of microseconds; the
same C function through ctypes with buffers allocated once costs about one. Each
:class:`CompiledFunction` owns its buffers, so one instance must not be shared between
threads (processes are fine). Buffers are sized from the manifest, whose every port
:func:`capture_ctrl_core.loader.load` has checked against the library itself.
"""

from __future__ import annotations

import ctypes

import numpy as np

from capture_ctrl_core.errors import CodegenError
from capture_ctrl_core.loader import Library

__all__ = ["CompiledFunction", "Library"]

_c_ll = ctypes.c_longlong
_ptr = ctypes.c_void_p


class CompiledFunction:
    """One generated function.

    ``f(*inputs)`` returns fresh arrays (a tuple when it has several outputs);
    :meth:`into` returns the internal output buffers (no copy).

    Parameters
    ----------
    library : Library
        The loaded, verified library.
    name : str
        The function's name without the symbol prefix (a key of the manifest's
        ``functions``).
    """

    def __init__(self, library: Library, name: str):
        spec = library.manifest["functions"][name]
        symbol = library.manifest["symbol_prefix"] + name
        self.name = symbol
        self.in_names = [n for n, _ in spec["inputs"]]
        self.out_names = [n for n, _ in spec["outputs"]]
        self.in_shapes = [tuple(s) for _, s in spec["inputs"]]
        self.out_shapes = [tuple(s) for _, s in spec["outputs"]]
        self._fn = library.symbol(symbol)
        self._fn.argtypes = [_ptr, _ptr, _ptr, _ptr, ctypes.c_int]
        self._fn.restype = ctypes.c_int
        work = library.symbol(symbol + "_work")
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
