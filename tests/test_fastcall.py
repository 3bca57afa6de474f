"""The two bridges to the compiled functions (capture_ctrl._ffi): the fast-call extension
gives bit for bit what ctypes gives, reads aliased, strided and list inputs correctly,
refuses bad inputs in one line, and a cached extension that was edited is rebuilt, not
imported."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

import capture_ctrl as cc
from capture_ctrl import _ffi

pytestmark = pytest.mark.skipif(_ffi.bridge() != "fast-call", reason="the fast-call extension is not built here")


def _inputs(model, f, rng) -> list[np.ndarray]:
    """The robot's own numbers, a 1 ms step, small random states."""
    special = {"p": model.p, "h": np.array([1e-3])}
    return [special.get(n, 0.1 * rng.normal(size=int(np.prod(s)))) for n, s in zip(f.in_names, f.in_shapes)]


@pytest.mark.parametrize("name", ["M", "H", "accel", "step", "impact_full", "outputs"])
def test_fast_call_equals_ctypes_bit_for_bit(model, name):
    rng = np.random.default_rng(1)
    f = model.fn(name)
    for _ in range(3):
        x = _inputs(model, f, rng)
        fast = [o.copy() for o in f.into(*x)]
        slow = [o.copy() for o in f._into_ctypes(*x)]
        for a, b in zip(fast, slow):
            assert np.array_equal(a, b, equal_nan=True)


def test_an_output_buffer_passed_back_as_input_is_read_before_it_is_written(model):
    """Generated code may write an output before it reads every input: an input that
    overlaps an output is copied first."""
    rng = np.random.default_rng(2)
    f = model.fn("step")
    x = _inputs(model, f, rng)
    start = f.into(*x)[0].copy()
    expected = f._into_ctypes(start, *x[1:])[0].copy()
    buffer = f.into(*x)[0]  # holds `start` again
    assert np.array_equal(f.into(buffer, *x[1:])[0], expected)


def test_strided_integer_and_list_inputs_are_converted(model):
    f = model.fn("M")
    q = np.arange(model.n, dtype=float) * 0.1
    expected = f.into(q, model.p)[0].copy()
    strided = np.zeros(2 * model.n)
    strided[::2] = q
    assert np.array_equal(f.into(strided[::2], model.p)[0], expected)
    assert np.array_equal(f.into(list(q), model.p)[0], expected)
    whole = np.arange(model.n)  # integers
    assert np.array_equal(f.into(whole, model.p)[0], f._into_ctypes(whole.astype(float), model.p)[0])


def test_bad_inputs_are_one_line_errors(model):
    """The same messages through both bridges."""
    f = model.fn("M")
    q = np.zeros(model.n)
    q[2] = np.inf
    for into, into_finite in ((f.into, f.into_finite), (f._into_ctypes, f._into_finite_ctypes)):
        with pytest.raises(ValueError, match=rf"^M: input q must have {model.n} entries, got 3$"):
            into(np.zeros(3), model.p)
        with pytest.raises(TypeError, match="takes 2 inputs, got 1"):
            into(np.zeros(model.n))
        with pytest.raises(ValueError, match=r"^M: input q must be finite \(entry 2 is inf\)$"):
            into_finite(q, model.p)
    f.into(q, model.p)  # into does not check: the hot path
    with pytest.raises(ValueError, match="could not convert"):
        f.into(["a"] * model.n, model.p)


def test_the_spatial_api_checks_through_the_call():
    m = cc.load_model(cc.load_config("spatial-dual").robot)
    q = np.zeros(m.nq)
    q[6] = 1.0
    q[9] = np.nan
    with pytest.raises(ValueError, match=r"^M: input q must be finite \(entry 9 is nan\)$"):
        m.M(q)
    with pytest.raises(ValueError, match=rf"^bias: input v must have {m.nv} entries, got 2$"):
        m.bias(np.r_[q[:9], 0.0, q[10:]], [0.0, 0.0])


def test_an_edited_extension_is_rebuilt_not_imported(tmp_path):
    """The cached module is checked against its .sha256 before it is imported."""
    env = {**os.environ, "CAPTURE_CTRL_CACHE": str(tmp_path)}
    code = ("from capture_ctrl_codegen import ensure_fastcall; m = ensure_fastcall(); "
            "print(m.__file__)")  # fmt: skip
    first = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    path = first.stdout.strip()
    with open(path, "r+b") as fh:  # corrupt it in place
        fh.seek(100)
        fh.write(b"\0" * 64)
    again = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    assert again.stdout.strip() == path
    from capture_ctrl_core import manifest as mf

    assert (tmp_path / "_fastcall" / (os.path.basename(path) + ".sha256")).read_text().strip() == mf.sha256_file(
        __import__("pathlib").Path(path)
    )


def test_without_the_extension_the_runtime_uses_ctypes_with_the_same_numbers(capture_q):
    code = ("import capture_ctrl as cc, numpy as np; from capture_ctrl import _ffi; "
            f"m = cc.load_model(cc.Params.paper()); q = np.array({capture_q.tolist()!r}); "
            "print(_ffi.bridge()); print(repr(m.M(q).tolist()))")  # fmt: skip
    env = {**os.environ, "CAPTURE_CTRL_FASTCALL": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    bridge, M = out.splitlines()
    assert bridge == "ctypes"
    m = cc.load_model(cc.Params.paper())
    assert np.array_equal(np.array(eval(M)), m.M(capture_q))
